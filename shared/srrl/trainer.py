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
from typing import Any, Literal

import numpy as np
import torch
from pydantic import Field

from ..rl.agents import make_agent
from ..rl.config import SACConfig
from ..rl.replay import ExampleBuffer, ReplayBuffer
from ..rl.trainer import TrainConfig, _success_examples, flat, make_env, space_dims
from .lnt import DenseTarget, ResetReward
from .loop import SRRLLoop, abort_score, run_seeds
from .machine import MachineConfig, Role, Transition

log = logging.getLogger(__name__)


class SRRLRunConfig(TrainConfig):
    """One SRRL run: the standalone run's fields (env, length, seed, cadence) and SPEC §3's."""

    framework: Literal["srrl", "external"] = Field("srrl", description="srrl or external resets")
    env_id: str = Field("srrl/ChargingBay-v0", description="gymnasium id (needs info['pose'])")
    steps: int = Field(ge=1, description="executed environment steps in total")
    forward_step_limit: int = Field(300, ge=1, description="forward episode length")
    reset_step_limit: int = Field(300, ge=1, description="reset episode length")
    early_abort: bool = Field(True, description="the reset agent may abort forward actions")
    abort_min_reset_steps: int = Field(5000, ge=0, description="reset experience before aborts")
    abort_min_forward_steps: int = Field(15, ge=0, description="forward steps before aborts")
    q_min: float = Field(0.1, description="Q_min of Eq. 8 on the score R ∈ [0, 1]")
    abort_noise_std: float = Field(0.1, ge=0, description="σ of the single noisy retry")
    lnt_reset_reward: float = Field(
        0.05, description="LNT: reset reward inside T (sparse), h of the dense one"
    )
    reset_reward: ResetReward = Field(
        "sparse", description="LNT's reset reward: sparse (public default) or dense (§6.2)"
    )
    dense_target: DenseTarget = Field(
        "reset_set",
        description="dense LNT's target: reset_set, the centre of this episode's T (g + 18.5, "
        "0, 0; public code: valid_reset_interval_center), or spawn_area, `reset_target` (the "
        "paper's §6.2 wording: the centre of ρ0's spawn area)",
    )
    reset_target: tuple[float, float, float] = Field(
        (8.5, 0.0, 0.0), description="dense LNT with dense_target=spawn_area: the target pose"
    )
    lnt_max_return: float = Field(
        15.0,
        gt=0,
        description="LNT abort score (Q̄ + 1)/(K + 1): K, the largest reset return "
        "(public code: 300 steps × 0.05)",
    )
    takeover_window: int = Field(
        50, ge=0, description="reset violations this soon after taking over are counted apart"
    )
    trajectories_kept: int = Field(100, ge=1, description="trajectories per role for the plot")

    def machine_config(self) -> MachineConfig:
        return MachineConfig(
            forward_step_limit=self.forward_step_limit,
            reset_step_limit=self.reset_step_limit,
            early_abort=self.early_abort,
            abort_min_reset_steps=self.abort_min_reset_steps,
            abort_min_forward_steps=self.abort_min_forward_steps,
            q_min=self.q_min,
            abort_noise_std=self.abort_noise_std,
            mode=self.framework,
            takeover_window=self.takeover_window,
        )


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
        self.env = make_env(run.env_id, {**run.env_kwargs, "step_limit": None})
        self.eval_env = make_env(run.env_id, run.env_kwargs)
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
            s_star = _success_examples(self.env, self.reset_cfg, self.buffers[Role.FORWARD].obs_dim)
            self.examples = ExampleBuffer(s_star, self.seeds[5])
        self.loop.start(flat(obs), info)

    def step(self) -> None:
        self.loop.step()

    def state_dict(self) -> dict[str, Any]:
        """Everything to continue exactly: agents, buffers, RNG, the machine and its counters,
        the phase in progress and the env objects themselves (pickled; trusted local files)."""
        return {
            "agents": {r.value: a.state_dict() for r, a in self.agents.items()},
            "buffers": {r.value: b.state_dict() for r, b in self.buffers.items()},
            "examples": None if self.examples is None else self.examples.state_dict(),
            **self.loop.state_dict(),  # rng, machine (plain Python objects), loop
            "envs": (self.env, self.eval_env),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for role, agent in self.agents.items():
            agent.load_state_dict(state["agents"][role.value])
        for role, buffer in self.buffers.items():
            buffer.load_state_dict(state["buffers"][role.value])
        if state["examples"] is not None:
            self.examples = ExampleBuffer(state["examples"]["observations"])
            self.examples.load_state_dict(state["examples"])
        self.loop.load_state_dict(state)
        self.env, self.eval_env = state["envs"]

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
        learn_step(self.agents[role], self.buffers[role], role_steps, self.examples)

    def flush(self) -> None:
        pass


def learn_step(agent, buffer: ReplayBuffer, role_steps: int, examples: ExampleBuffer | None) -> int:
    """One executed step's learning for its role (SPEC §3): L updates once past the warm-up and
    with a full batch stored; EBSAC also samples S*. Returns the updates done. The learner service
    does the same with the same two parts (`ready_to_learn` grants L, `update_once` spends each),
    so that a shutdown can cut the L short and its checkpoint keep the rest."""
    if not ready_to_learn(agent, buffer, role_steps):
        return 0
    for _ in range(agent.config.utd):
        update_once(agent, buffer, examples)
    return agent.config.utd


def ready_to_learn(agent, buffer: ReplayBuffer, role_steps: int) -> bool:
    """Past the role's warm-up, with a full batch stored."""
    cfg = agent.config
    return role_steps >= cfg.warmup_steps and len(buffer) >= cfg.batch_size


def update_once(agent, buffer: ReplayBuffer, examples: ExampleBuffer | None) -> dict[str, float]:
    """One gradient update on a fresh replay batch (and, for EBSAC, a batch of S*)."""
    cfg, kwargs = agent.config, {}
    if examples is not None and cfg.agent == "ebsac":
        ex = examples.sample(cfg.batch_size)
        kwargs["examples"] = torch.from_numpy(ex).to(agent.device)
    return agent.update(buffer.sample(cfg.batch_size).to_torch(agent.device), **kwargs)
