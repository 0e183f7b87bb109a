"""An SRRL run's folder and loop: config.yaml, metrics.jsonl (+ TensorBoard), checkpoints,
`--resume`, and trajectories.json — the standalone trainer's files, for two agents."""

from __future__ import annotations

import copy
import json
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..rl import run_files as files
from ..rl.config import SACConfig
from ..rl.perf import tune_allocator
from ..rl.trainer import DELTAS, run_episodes
from .machine import Role
from .trainer import SRRLRunConfig, SRRLTrainer

log = logging.getLogger(__name__)

TRAJECTORIES_FILE = "trajectories.json"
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


def config_dict(run: SRRLRunConfig, forward: SACConfig, reset: SACConfig | None) -> dict:
    return {
        "run": run.model_dump(mode="json"),
        "forward": forward.model_dump(mode="json"),
        "reset": None if reset is None else reset.model_dump(mode="json"),
    }


def read_srrl_config(path: Path) -> tuple[dict[str, Any], SACConfig, SACConfig | None]:
    data = yaml.safe_load(path.read_text())
    if not isinstance(data, dict) or "forward" not in data:
        raise ValueError(f"{path}: not an SRRL run configuration (no 'forward' section)")
    reset = None if data.get("reset") is None else files.agent_from_dict(data["reset"])
    return dict(data["run"]), files.agent_from_dict(data["forward"]), reset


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


def write_trajectories(out_dir: Path, tr: SRRLTrainer) -> None:
    data = {"walls_relative_to": "bay_x", **{r: list(d) for r, d in tr.trajectories.items()}}
    tmp = out_dir / (TRAJECTORIES_FILE + ".tmp")
    tmp.write_text(json.dumps(data))
    tmp.replace(out_dir / TRAJECTORIES_FILE)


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
        state = files.load_checkpoint(out_dir)
        saved = state["config"]
        mine = config_dict(run, forward, tr.reset_cfg)
        for key in ("framework", "env_id", "env_kwargs", "seed"):
            if saved["run"][key] != mine["run"][key]:
                raise ValueError(f"cannot resume: checkpoint has {key}={saved['run'][key]!r}")
        tr.load_state_dict(state["trainer"])
        metrics = files.MetricsWriter(out_dir, tr.steps, _updates(tr), state["metrics_offset"])
        log.info("resumed %s at step %d", out_dir, tr.steps)
    else:
        if (out_dir / "checkpoints").exists() or (out_dir / files.METRICS_FILE).exists():
            raise ValueError(f"{out_dir} already holds a run: resume it or pick another --out")
        out_dir.mkdir(parents=True, exist_ok=True)
        tr.start()
        metrics = files.MetricsWriter(out_dir)
    (out_dir / files.CONFIG_FILE).write_text(
        yaml.safe_dump(config_dict(run, forward, tr.reset_cfg), sort_keys=False)
    )

    def checkpoint() -> None:
        trainer_state = tr.state_dict()
        state = {
            "config": config_dict(run, forward, tr.reset_cfg),
            "trainer": trainer_state,
            "agent": trainer_state["agents"],
            "metrics_offset": metrics.offset(),
        }
        files.save_checkpoint(out_dir, tr.steps, state)
        write_trajectories(out_dir, tr)

    def report(kind: str, env) -> None:
        values = evaluate(tr, env)
        metrics.write(kind, tr.steps, **values)
        log.info(
            "eval at %d: forward return %.2f, hard resets %d, soft share %s",
            tr.steps,
            values["forward_return_mean"],
            values["hard_resets"],
            values["soft_reset_share_last100"],
        )

    c = tr.machine.counters
    lines = StepLines(metrics, run, c)
    try:
        while tr.steps < run.steps:
            before = tr.steps
            tr.step()
            if tr.steps == before:
                continue  # a hard reset or an abort: no executed step
            lines.after_step(tr.steps, _updates(tr))
            if tr.steps % run.eval_every == 0:
                report("eval", tr.eval_env)
            if tr.steps % run.checkpoint_every == 0:
                checkpoint()
        if tr.steps % run.checkpoint_every != 0:
            checkpoint()
        if tr.steps % run.eval_every != 0:
            report("eval", copy.deepcopy(tr.eval_env))
    finally:
        metrics.close()
    return {"step": tr.steps, "wall_s": time.perf_counter() - started, **c.snapshot()}


class StepLines:
    """The `episode` and `counters` lines of metrics.jsonl after each executed step: written by
    the in-process trainer and by the supervisor service alike, so their files can be compared."""

    def __init__(self, metrics: files.MetricsWriter, run: SRRLRunConfig, counters: Any):
        self.metrics, self.run, self.c = metrics, run, counters
        self.seen = counters.forward_episodes

    def after_step(self, steps: int, updates: int, total: int | None = None) -> None:
        c = self.c
        while self.seen < c.forward_episodes:  # one line per finished forward episode
            ret = c.forward_returns[self.seen]
            self.metrics.write("episode", steps, role="forward", **{"return": ret})
            self.seen += 1
        if steps % self.run.log_every == 0:
            recent, hard = c.forward_returns[-5:], {"hard_resets": float(c.hard_resets)}
            self.metrics.progress(steps, total or self.run.steps, updates, recent, hard)
            self.metrics.write("counters", steps, **c.snapshot())


def _updates(tr: SRRLTrainer) -> int:
    return sum(a.updates for a in tr.agents.values())
