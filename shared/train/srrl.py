"""The in-process SRRL trainer (paper §4.3, Fig. 1): a forward and a reset agent on one env,
driven by the pure state machine; hard resets are acknowledged automatically (simulation).

    run = SRRLRunConfig(steps=50_000, seed=0)
    train_srrl(run, agent_config("dredq", "small"), agent_config("ebsac", "small"), Path("runs/x"))

Baselines are configurations: framework "external" (SAC with a hard reset after every forward
episode, no reset agent), reset agent "lnt" (SAC on the reset reward), "ebsac" (the paper's).
The same files as the standalone trainer: config.yaml, metrics.jsonl, tb/, checkpoints/, plus
trajectories.json (the last forward and reset trajectories, for `srrl plot trajectories`).
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from ..rl.agents import make_agent
from ..rl.config import SACConfig
from ..rl.envs import SRRL_STEP_LIMIT, Recorder, flat, make_env, space_dims, success_examples
from ..rl.learning import add_stats, learn_step, mean_stats
from ..rl.replay import ExampleBuffer, ReplayBuffer
from ..srrl.config import SRRLRunConfig
from ..srrl.events import Role, Transition
from ..srrl.loop import SRRLLoop
from ..srrl.wiring import abort_score, run_seeds

log = logging.getLogger(__name__)


class SRRLTrainer:
    """Envs, both agents, both buffers and the shared `SRRLLoop`; the loop's `Backend` in-process:
    the env is the robot, the agents act and learn in this process, hard resets are acked at once.
    `step` executes at most one env step."""

    def __init__(self, run: SRRLRunConfig, forward_cfg: SACConfig, reset_cfg: SACConfig | None):
        if run.framework == "srrl" and reset_cfg is None:
            raise ValueError("framework srrl needs a reset agent (ebsac or lnt)")
        if reset_cfg is not None and reset_cfg.agent not in ("ebsac", "lnt"):
            raise ValueError(f"reset agent must be ebsac or lnt, got {reset_cfg.agent!r}")
        self.run, self.forward_cfg = run, forward_cfg
        self.reset_cfg = reset_cfg if run.framework == "srrl" else None
        self.seeds = seeds = run_seeds(run.seed)
        # The machine counts phase steps; the env must not truncate on its own.
        self.env = Recorder(
            make_env(run.env_id, {**run.env_kwargs, "step_limit": None}, SRRL_STEP_LIMIT)
        )
        self.eval_env = Recorder(make_env(run.env_id, run.env_kwargs))
        obs_dim, self.act_dim, self.amap = space_dims(self.env)
        self.agents = {Role.FORWARD: make_agent(forward_cfg, obs_dim, self.act_dim, run.seed)}
        self.buffers = {
            Role.FORWARD: ReplayBuffer(forward_cfg.replay_size, obs_dim, self.act_dim, seeds[2])
        }
        if self.reset_cfg is not None:
            self.agents[Role.RESET] = make_agent(
                self.reset_cfg, obs_dim, self.act_dim, run.seed + 1
            )
            self.buffers[Role.RESET] = ReplayBuffer(
                self.reset_cfg.replay_size, obs_dim, self.act_dim, seeds[3]
            )
        self.examples: ExampleBuffer | None = None
        lnt = self.reset_cfg is not None and self.reset_cfg.agent == "lnt"
        self.loop = SRRLLoop(run, self.act_dim, forward_cfg.warmup_steps, lnt, self)
        # Each role's update stats since the last `update` line of metrics.jsonl (take_stats).
        self.stat_sums: dict[str, dict[str, float]] = {r.value: {} for r in self.agents}
        self.stat_counts: dict[str, int] = {r.value: 0 for r in self.agents}

    @property
    def machine(self):
        return self.loop.machine

    @property
    def trajectories(self):
        return self.loop.trajectories

    @property
    def steps(self) -> int:
        return self.loop.steps

    # --- lifecycle -------------------------------------------------------------------------------
    def start(self) -> None:
        obs, info = self.env.reset(seed=self.seeds[0])
        self.eval_env.reset(seed=self.seeds[1])
        if self.reset_cfg is not None and self.reset_cfg.agent == "ebsac":
            obs_dim = self.buffers[Role.FORWARD].obs_dim
            s_star = success_examples(self.env, self.reset_cfg.n_examples, obs_dim)
            self.examples = ExampleBuffer(s_star, self.seeds[5])
        self.loop.start(flat(obs), info)

    def step(self) -> None:
        self.loop.step()

    def state_dict(self) -> dict[str, Any]:
        """Everything to continue exactly, as plain data: agents, buffers, the loop (machine,
        counters, generator, phase in progress, trajectories) and the envs' states."""
        return {
            "agents": {r.value: a.state_dict() for r, a in self.agents.items()},
            "buffers": {r.value: b.state_dict() for r, b in self.buffers.items()},
            "examples": None if self.examples is None else self.examples.state_dict(),
            "loop": self.loop.state_dict(),
            "envs": {"train": self.env.state(), "eval": self.eval_env.state()},
            "stats": {
                "sums": {r: dict(v) for r, v in self.stat_sums.items()},
                "counts": dict(self.stat_counts),
            },
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for role, agent in self.agents.items():
            agent.load_state_dict(state["agents"][role.value])
        for role, buffer in self.buffers.items():
            buffer.load_state_dict(state["buffers"][role.value])
        if state["examples"] is not None:
            self.examples = ExampleBuffer(state["examples"]["observations"])
            self.examples.load_state_dict(state["examples"])
        self.loop.load_state_dict(state["loop"])
        self.env.restore(state["envs"]["train"])
        self.eval_env.restore(state["envs"]["eval"])
        if "stats" in state:  # (checkpoints before 2026-12-24 have none: the sums start anew)
            self.stat_sums = {r: dict(v) for r, v in state["stats"]["sums"].items()}
            self.stat_counts = dict(state["stats"]["counts"])

    def take_stats(self) -> dict[str, float]:
        """Each role's mean update stats since the last call, as `<role>/<stat>`; then anew."""
        out = {}
        for role, sums in self.stat_sums.items():
            means = mean_stats(sums, self.stat_counts[role])
            out.update({f"{role}/{k}": v for k, v in means.items()})
            self.stat_sums[role], self.stat_counts[role] = {}, 0
        return out

    # --- the Backend of the loop -----------------------------------------------------------------
    def reset_robot(self) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset()  # simulation: the "operator" resets at once
        return flat(obs), info

    def step_robot(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, dict[str, Any]]:
        next_obs, reward, terminated, _, info = self.env.step(self.amap(action))
        return flat(next_obs), float(reward), bool(terminated), info

    def act(self, role: Role, obs: np.ndarray) -> np.ndarray:
        return self.agents[role].act(obs)

    def score(self, obs: np.ndarray, action: np.ndarray) -> float:
        return abort_score(self.agents[Role.RESET], obs, action, self.run.lnt_max_return)

    def store(self, t: Transition, cost: float) -> None:
        self.buffers[Role(t.role)].add(t.obs, t.action, t.reward, t.next_obs, float(t.done), cost)

    def learn(self, role: Role, role_steps: int) -> None:
        def add(stats: dict[str, float]) -> None:
            add_stats(self.stat_sums[role.value], stats)
            self.stat_counts[role.value] += 1

        learn_step(self.agents[role], self.buffers[role], role_steps, self.examples, add)

    def flush(self) -> None:
        pass
