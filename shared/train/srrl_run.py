"""An SRRL run's folder and loop: config.yaml, metrics.jsonl (+ TensorBoard), checkpoints,
`--resume`, and trajectories.json — the standalone trainer's files, for two agents."""

from __future__ import annotations

import copy
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..config import files
from ..rl.config import SACConfig
from ..rl.envs import run_episodes
from ..rl.perf import tune_allocator
from ..srrl.config import SRRLRunConfig
from ..srrl.events import Role
from ..storage import checkpoint
from ..storage.metrics import MetricsWriter, StepLines, write_trajectories
from ..storage.run_folder import RunFolder
from .srrl import SRRLTrainer
from .standalone import DELTAS

log = logging.getLogger(__name__)

_EVAL_COUNTERS = (
    "hard_resets",
    "soft_reset_share_last100",
    "forward_violations",
    "reset_violations",
    "reset_violations_after_takeover",
    "rejected_actions",
    "resets_requested",
    "soft_reset_successes",
    "forward_episodes",
    "steps_per_hard_reset",
)


def evaluate(tr: SRRLTrainer, env) -> dict[str, Any]:
    """Deterministic forward episodes from ρ0 on the eval env, and the counters so far."""
    returns, finals = run_episodes(
        tr.agents[Role.FORWARD], env, tr.amap, tr.run.eval_episodes, tr.run.forward_step_limit
    )
    snap = tr.machine.counters.snapshot()
    out: dict[str, Any] = {
        k: v for k, v in snap.items() if k in _EVAL_COUNTERS or k.startswith("hard_resets_")
    }
    out.update(
        forward_return_mean=float(np.mean(returns)),
        forward_return_std=float(np.std(returns)),
        episodes=len(returns),
        eval_violations=sum(bool(i.get("collision", False)) for i in finals),
    )
    for k in DELTAS:
        if all(k in i for i in finals):
            out[f"forward_{k}"] = float(np.mean([i[k] for i in finals]))
    return out


def train_srrl(
    run: SRRLRunConfig,
    forward: SACConfig,
    reset: SACConfig | None,
    out_dir: Path,
    resume: bool = False,
) -> dict[str, Any]:
    """Train (or resume) an SRRL pairing; writes out_dir and returns the final counters."""
    out_dir, started = Path(out_dir), time.perf_counter()
    tune_allocator()  # large tensors reuse heap pages instead of fresh mmaps (rl/perf.py)
    tr = SRRLTrainer(run, forward, reset)
    if resume:
        state, path = checkpoint.load_trainer(out_dir)
        saved = state["config"]
        mine = files.srrl_config_dict(run, forward, tr.reset_cfg)
        for key in ("framework", "env_id", "env_kwargs", "seed"):
            if saved["run"][key] != mine["run"][key]:
                raise ValueError(f"cannot resume: checkpoint has {key}={saved['run'][key]!r}")
        tr.load_state_dict(state["trainer"])
        metrics = MetricsWriter(out_dir, tr.steps, _updates(tr), state["metrics_offset"])
        log.info("resumed %s at step %d from %s", out_dir, tr.steps, path.name)
    else:
        if RunFolder(out_dir).holds_run():
            raise ValueError(f"{out_dir} already holds a run: resume it or pick another --out")
        out_dir.mkdir(parents=True, exist_ok=True)
        tr.start()
        metrics = MetricsWriter(out_dir)
    files.write_config(out_dir, files.srrl_config_dict(run, forward, tr.reset_cfg))

    def write_checkpoint() -> None:
        trainer_state = tr.state_dict()
        state = {
            "config": files.srrl_config_dict(run, forward, tr.reset_cfg),
            "trainer": trainer_state,
            "agent": trainer_state["agents"],
            "metrics_offset": metrics.offset(),
        }
        checkpoint.save_trainer(out_dir, tr.steps, state)
        write_trajectories(out_dir, tr.trajectories)

    def report(kind: str, env) -> dict:
        values = evaluate(tr, env)
        metrics.write(kind, tr.steps, **values)
        log.info(
            "eval at %d: forward return %.2f, hard resets %d, soft share %s",
            tr.steps,
            values["forward_return_mean"],
            values["hard_resets"],
            values["soft_reset_share_last100"],
        )
        return values

    c = tr.machine.counters
    lines = StepLines(metrics, run, c)
    try:
        while tr.steps < run.steps:
            before = tr.steps
            tr.step()
            if tr.steps == before:
                continue  # a hard reset or an abort: no executed step
            lines.after_step(tr.steps, _updates(tr), agent_stats=tr.take_stats)
            reached, bar = False, run.stop_at_return
            if tr.steps % run.eval_every == 0:
                values = report("eval", tr.eval_env)
                reached = bar is not None and values["forward_return_mean"] >= bar
            if tr.steps % run.checkpoint_every == 0:
                write_checkpoint()
            if reached:  # (as the standalone trainer: the forward agent's eval return)
                log.info("forward eval return reached the bar %.2f at %d: stopping", bar, tr.steps)
                break
        if tr.steps % run.checkpoint_every != 0:
            write_checkpoint()
        if tr.steps % run.eval_every != 0:
            report("eval", copy.deepcopy(tr.eval_env))
    finally:
        metrics.close()
    return {"step": tr.steps, "wall_s": time.perf_counter() - started, **c.snapshot()}


def _updates(tr: SRRLTrainer) -> int:
    return sum(a.updates for a in tr.agents.values())
