"""The standalone trainer: one agent on one gymnasium env with classic resets (paper Table 1).

    run = TrainConfig(env_id="Pendulum-v1", steps=15_000, seed=0)
    summary = train(run, agent_config("sac", "small"), Path("runs/sac"))
    summary = train(run.model_copy(update={"steps": 30_000}), cfg, Path("runs/sac"), resume=True)

Per environment step: warm-up (uniform random) or the agent's stochastic action in [−1, 1]^A,
rescaled linearly to the env's bounds (the buffer keeps the agent's action); after warm-up, `utd`
updates on fresh replay batches. `done` is `terminated`, never `truncated`. A resumed run is the
uninterrupted run exactly: the checkpoint holds every RNG, the buffer and the envs' states
(as plain data: `Recorder`, no pickle), in the format of shared/storage/checkpoint.py.
"""

from __future__ import annotations

import copy
import dataclasses
import logging
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from pydantic import BaseModel

from ..config import files
from ..rl.agents import make_agent
from ..rl.config import SACConfig, TrainConfig
from ..rl.envs import Recorder, flat, make_env, run_episodes, space_dims, success_examples
from ..rl.learning import add_stats, mean_stats, update_once
from ..rl.perf import tune_allocator
from ..rl.replay import ExampleBuffer, ReplayBuffer
from ..storage import checkpoint
from ..storage.metrics import MetricsWriter, eval_records
from ..storage.run_folder import RunFolder

log = logging.getLogger(__name__)

CAUSES = ("collision", "out_of_bounds")  # the charging bay's violations, always reported
DELTAS = ("delta_x", "delta_y", "delta_theta", "delta_v")  # the charging bay's final deviations


@dataclasses.dataclass
class Progress:
    """Counters and accumulators of the loop: all of it goes into the checkpoint."""

    obs: np.ndarray
    step: int = 0
    episodes: int = 0
    # Training episodes ended by a violation (paper Table 1): every termination, as the public
    # code counts them; by cause, since the charging bay ends on a collision or out of bounds.
    violations: int = 0
    violations_by_cause: dict[str, int] = dataclasses.field(default_factory=dict)
    episode_return: float = 0.0
    episode_length: int = 0
    recent_returns: list[float] = dataclasses.field(default_factory=list)
    stat_sums: dict[str, float] = dataclasses.field(default_factory=dict)
    stat_count: int = 0
    last_eval: dict[str, Any] | None = None


def violation_cause(terminated: bool, info: dict[str, Any]) -> str | None:
    """Why a training episode ended in a violation: "collision" or "out_of_bounds" (the charging
    bay's two), "termination" for any other env's (the public code counts every termination),
    None when it did not terminate."""
    if not terminated:
        return None
    if info.get("collision"):
        return "collision"
    return "out_of_bounds" if info.get("out_of_bounds") else "termination"


class Trainer:
    """The loop's state (envs, agent, replay, warm-up RNG, progress) and its steps; no files:
    `train` owns the run folder."""

    def __init__(self, run: TrainConfig, agent_cfg: SACConfig):
        self.run, self.cfg = run, agent_cfg
        # Independent seeds: env, eval env, replay, examples, warm-up actions.
        self.seeds = [
            int(c.generate_state(1)[0]) for c in np.random.SeedSequence(run.seed).spawn(5)
        ]
        self.env, self.eval_env = (Recorder(make_env(run.env_id, run.env_kwargs)) for _ in range(2))
        obs_dim, self.act_dim, self.amap = space_dims(self.env)
        self.agent = make_agent(agent_cfg, obs_dim, self.act_dim, run.seed)
        self.buffer = ReplayBuffer(agent_cfg.replay_size, obs_dim, self.act_dim, self.seeds[2])
        self.rng = np.random.default_rng(self.seeds[4])
        self.examples: ExampleBuffer | None = None
        self.p = Progress(obs=np.zeros(obs_dim, np.float32))

    def start(self) -> None:
        """A fresh run: seed both envs (evaluations continue the eval env's stream), draw S*."""
        obs, _ = self.env.reset(seed=self.seeds[0])
        self.eval_env.reset(seed=self.seeds[1])
        if self.cfg.agent == "ebsac":
            s_star = success_examples(self.env, self.cfg.n_examples, self.buffer.obs_dim)
            self.examples = ExampleBuffer(s_star, self.seeds[3])
        self.p = Progress(obs=flat(obs))

    def state_dict(self) -> dict[str, Any]:
        return {
            "config": files.standalone_config_dict(self.run, self.cfg),
            "agent": self.agent.state_dict(),
            "buffer": self.buffer.state_dict(),
            "examples": None if self.examples is None else self.examples.state_dict(),
            "rng": self.rng.bit_generator.state,
            "progress": dataclasses.asdict(self.p),
            "envs": {"train": self.env.state(), "eval": self.eval_env.state()},
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        check_resumable(state["config"], self.run, self.cfg)
        self.env.restore(state["envs"]["train"])
        self.eval_env.restore(state["envs"]["eval"])
        self.agent.load_state_dict(state["agent"])
        self.buffer.load_state_dict(state["buffer"])
        self.rng.bit_generator.state = state["rng"]
        if state["examples"] is not None:
            self.examples = ExampleBuffer(state["examples"]["observations"])
            self.examples.load_state_dict(state["examples"])
        self.p = Progress(**state["progress"])

    def step(self) -> dict[str, Any] | None:
        """One env step and, after warm-up, its `utd` updates; the finished episode, if any."""
        p, cfg, t = self.p, self.cfg, self.p.step
        if t < cfg.warmup_steps:
            a = self.rng.uniform(-1.0, 1.0, self.act_dim).astype(np.float32)
        else:
            a = self.agent.act(p.obs)
        next_obs, reward, terminated, truncated, info = self.env.step(self.amap(a))
        next_obs, reward = flat(next_obs), float(reward)
        cost = float(info.get("cost", 0.0))  # WCSAC's signal; 0 for envs without one
        self.buffer.add(p.obs, a, reward, next_obs, float(terminated), cost)  # d = terminated
        p.episode_return += reward
        p.episode_length += 1
        p.step += 1
        episode = None
        if terminated or truncated:
            episode = {"return": p.episode_return, "length": p.episode_length}
            cause = violation_cause(terminated, info)
            episode["violation"] = cause is not None
            if cause is not None:
                episode["violation_cause"] = cause
                p.violations += 1
                p.violations_by_cause[cause] = p.violations_by_cause.get(cause, 0) + 1
            p.episodes += 1
            p.recent_returns = [*p.recent_returns[-4:], p.episode_return]
            p.episode_return, p.episode_length = 0.0, 0
            next_obs = flat(self.env.reset()[0])
        p.obs = next_obs
        if t >= cfg.warmup_steps:
            for _ in range(cfg.utd):
                self.learn()
        return episode

    def learn(self) -> None:
        """One gradient update on a fresh replay batch (EBSAC: plus as many examples of S*)."""
        add_stats(self.p.stat_sums, update_once(self.agent, self.buffer, self.examples))
        self.p.stat_count += 1

    def evaluate(self, env: gym.Env) -> dict[str, Any]:
        """Deterministic episodes (a = tanh(mean)); for envs whose info has `collision` (the
        charging bay) also Table 1's count of training collisions, the eval collisions and the
        mean final deviations."""
        returns, finals = run_episodes(self.agent, env, self.amap, self.run.eval_episodes)
        out: dict[str, Any] = {"return_mean": float(np.mean(returns))}
        out.update(return_std=float(np.std(returns)), episodes=len(returns), returns=returns)
        if all("collision" in i for i in finals):
            p = self.p
            out = {
                "violations": p.violations,
                **{f"violations_{c}": p.violations_by_cause.get(c, 0) for c in CAUSES},
                "hard_resets": p.episodes,  # classic resets: every training episode end is one
                **out,
            }
            out["eval_violations"] = sum(bool(i["collision"]) for i in finals)
            means = {k: float(np.mean([i[k] for i in finals])) for k in DELTAS if k in finals[0]}
            out.update(means)
        return out

    def summary(self, started: float) -> dict[str, Any]:
        p, wall_s = self.p, time.perf_counter() - started
        out = {"step": p.step, "episodes": p.episodes, "updates": self.agent.updates}
        return {**out, "violations": p.violations, "eval": p.last_eval, "wall_s": wall_s}

    def take_stats(self) -> dict[str, float]:
        """Mean agent stats since the last call."""
        p = self.p
        means = mean_stats(p.stat_sums, p.stat_count)
        p.stat_sums, p.stat_count = {}, 0
        return means


def final_eval(out_dir: Path, step: int) -> dict[str, Any] | None:
    """The eval line a finished run wrote at `step` (one off the eval grid follows the last
    checkpoint, so the checkpoint's `last_eval` is the one before it)."""
    try:
        at = [rec for _, rec in eval_records(RunFolder(out_dir).metrics) if rec.get("step") == step]
    except OSError:
        return None
    return {k: v for k, v in at[-1].items() if k not in ("kind", "step")} if at else None


def train(run: TrainConfig, agent_cfg: SACConfig, out_dir: Path, resume: bool = False) -> dict:
    """Train (or resume) one agent; writes out_dir (see files) and returns a final summary."""
    out_dir, started = Path(out_dir), time.perf_counter()
    tune_allocator()  # large tensors reuse heap pages instead of fresh mmaps (perf.py)
    tr = Trainer(run, agent_cfg)
    if resume:
        ckpt, path = checkpoint.load_trainer(out_dir)
        tr.load_state_dict(ckpt)
        if tr.p.step >= run.steps:
            log.info("%s is at step %d already (asked for %d)", out_dir, tr.p.step, run.steps)
            tr.p.last_eval = final_eval(out_dir, tr.p.step) or tr.p.last_eval
            return tr.summary(started)
        metrics = MetricsWriter(out_dir, tr.p.step, tr.agent.updates, ckpt["metrics_offset"])
        log.info(
            "resumed %s at step %d (%d updates) from %s",
            out_dir,
            tr.p.step,
            tr.agent.updates,
            path.name,
        )
    else:
        if RunFolder(out_dir).holds_run():
            raise ValueError(f"{out_dir} already holds a run: resume it or pick another --out")
        tr.start()
        out_dir.mkdir(parents=True, exist_ok=True)
        metrics = MetricsWriter(out_dir)
    files.write_config(out_dir, files.standalone_config_dict(run, agent_cfg))
    log.info("training %s on %s: %d steps into %s", agent_cfg.agent, run.env_id, run.steps, out_dir)
    p = tr.p

    def write_eval(env: gym.Env) -> None:
        p.last_eval = tr.evaluate(env)
        metrics.write("eval", p.step, **p.last_eval)
        log.info("eval at step %d: return_mean %.2f", p.step, p.last_eval["return_mean"])

    def write_checkpoint() -> None:
        state = {**tr.state_dict(), "metrics_offset": metrics.offset()}
        checkpoint.save_trainer(out_dir, p.step, state)

    try:
        while p.step < run.steps:
            episode = tr.step()
            if episode is not None:
                metrics.write("episode", p.step, **episode)
            if p.step % run.log_every == 0:
                stats = tr.take_stats()
                metrics.progress(p.step, run.steps, tr.agent.updates, p.recent_returns, stats)
            reached = False
            if p.step % run.eval_every == 0:
                write_eval(tr.eval_env)
                bar = run.stop_at_return
                reached = bar is not None and p.last_eval["return_mean"] >= bar
            if p.step % run.checkpoint_every == 0:
                write_checkpoint()
            if reached:
                log.info("eval return reached the bar %.2f at step %d: stopping", bar, p.step)
                break
        if p.step % run.checkpoint_every != 0:
            write_checkpoint()
        if p.step % run.eval_every != 0:
            # Off the eval grid: evaluate a copy, after the checkpoint, so a run resumed from here
            # draws the same eval episodes as one that never stopped (and drops this line).
            write_eval(copy.deepcopy(tr.eval_env))
    finally:
        metrics.close()
    return tr.summary(started)


def check_resumable(saved: dict[str, Any], run: BaseModel, agent: SACConfig) -> None:
    """A resume may extend `steps`, change the reporting cadence or the device, nothing else."""
    for key in ("env_id", "env_kwargs", "seed"):
        if saved["run"][key] != run.model_dump(mode="json")[key]:
            raise ValueError(
                f"cannot resume: the checkpoint has {key}={saved['run'][key]!r}, "
                f"this run {getattr(run, key)!r}"
            )
    mine = agent.model_dump(mode="json")
    differ = [k for k in mine if k != "device" and saved["agent"].get(k) != mine[k]]
    if differ:
        raise ValueError(f"cannot resume: agent config differs from the checkpoint in {differ}")
