"""A trained run's evaluation on a robot, without a bus and without a clock: the two policies
from the run's learner checkpoints (deterministic actions, a = tanh(mean)), and the episodes'
figures as Table 3 of the paper reports them — the final deviations Δx, Δy, Δθ, Δv of each
forward episode, its return, and the safety violations (a collision or leaving the corridor)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from shared.config.files import read_srrl_config
from shared.rl.agents import make_agent
from shared.storage import checkpoint
from shared.storage.run_folder import RunFolder, learner_checkpoint_in

DEVIATIONS = ("delta_x", "delta_y", "delta_theta", "delta_v")


@dataclasses.dataclass
class Policies:
    forward: Any
    reset: Any | None
    forward_steps: int  # the run's episode lengths
    reset_steps: int


def load_policies(run_dir: Path, obs_dim: int, act_dim: int) -> Policies:
    """The run's forward and reset agents from its learners' checkpoints (ValueError: no such
    run, or a checkpoint that does not fit)."""
    config, checkpoints, _ = RunFolder(Path(run_dir)).trained()  # (a fleet's: its learners')
    if not config.exists():
        raise ValueError(f"--run {run_dir}: no config.yaml (not a run folder of srrl up)")
    run, fwd_cfg, reset_cfg = read_srrl_config(config)
    agents = []
    for role, cfg in (("forward", fwd_cfg), ("reset", reset_cfg)):
        if cfg is None:
            agents.append(None)
            continue
        path = learner_checkpoint_in(checkpoints, role)
        state = checkpoint.load(path, "learner")  # CheckpointError (a ValueError) names it
        agent = make_agent(cfg.model_copy(update={"device": "cpu"}), obs_dim, act_dim)
        try:
            agent.load_state_dict(state["agent"])
        except (KeyError, RuntimeError) as err:
            raise ValueError(f"{path}: does not fit this run's {role} agent: {err}") from None
        agents.append(agent)
    return Policies(agents[0], agents[1], int(run.get("forward_step_limit", 300)),
                    int(run.get("reset_step_limit", 300)))  # fmt: skip


@dataclasses.dataclass
class Tally:
    """Every episode's figures; `report()` their means, spreads and counts."""

    episodes: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    hard_resets: int = 0
    reset_failures: int = 0  # the reset agent did not reach T within its steps
    reset_violations: int = 0
    interrupted: int = 0  # episodes abandoned: the robot's driver needed a new start
    stopped: int = 0  # episodes abandoned: an operator pressed Stop on the page
    under_way: bool = False  # a forward episode's steps are being driven

    def forward_done(self, ret: float, steps: int, info: dict[str, Any], violated: bool) -> None:
        row = {k: float(info[k]) for k in DEVIATIONS if k in info}
        self.episodes.append({**row, "return": float(ret), "steps": steps,
                              "violation": bool(violated)})  # fmt: skip

    def report(self) -> dict[str, Any]:
        out: dict[str, Any] = {"episodes": len(self.episodes)}
        for key in (*DEVIATIONS, "return"):
            values = np.array([e[key] for e in self.episodes if key in e], np.float64)
            if values.size:
                out[key] = {"mean": float(values.mean()), "std": float(values.std()),
                            "median": float(np.median(values))}  # fmt: skip
        out["violations"] = sum(e["violation"] for e in self.episodes)
        out["hard_resets"] = self.hard_resets
        out["reset_failures"] = self.reset_failures
        out["reset_violations"] = self.reset_violations
        out["interrupted"] = self.interrupted
        out["stopped"] = self.stopped
        out["per_episode"] = self.episodes
        return out


def table(report: dict[str, Any]) -> str:
    lines = [f"{report['episodes']} forward episodes (deterministic); mean ± std (median)"]
    for key, name in (("delta_x", "Δx [m]"), ("delta_y", "Δy [m]"), ("delta_theta", "Δθ [rad]"),
                      ("delta_v", "Δv [m/s]"), ("return", "return")):  # fmt: skip
        s = report.get(key)
        if s:
            lines.append(f"  {name:<10} {s['mean']:8.3f} ± {s['std']:.3f}  ({s['median']:.3f})")
    lines.append(f"  violations {report['violations']}, hard resets {report['hard_resets']} "
                 f"(reset agent: {report['reset_failures']} timeouts, "
                 f"{report['reset_violations']} violations)")  # fmt: skip
    if report.get("interrupted"):
        lines.append(f"  {_episodes(report['interrupted'])} abandoned and begun again (the "
                     f"robot's driver needed a new start: restarted, readings lost, a pose "
                     f"jump)")  # fmt: skip
    if report.get("stopped"):
        lines.append(f"  {_episodes(report['stopped'])} abandoned at a Stop on the page and begun "
                     f"again")  # fmt: skip
    return "\n".join(lines)


def _episodes(n: int) -> str:
    return f"{n} episode{'' if n == 1 else 's'}"
