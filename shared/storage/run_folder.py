"""Every path of a run folder, named here and nowhere else.

RUN/config.yaml                      the resolved configuration (shared/config/files.py)
RUN/metrics.jsonl, RUN/tb/           metrics lines and TensorBoard (storage/metrics.py)
RUN/checkpoints/latest.pt            trainers: everything `srrl train --resume` needs
RUN/checkpoints/step_<N>.pt          trainers: the same at step N (the newest stay whole,
                                     older ones keep the agent alone, for evaluation)
RUN/checkpoints/learner-<role>.ckpt  services: a learner's state (replay, agent, seqs)
RUN/checkpoints/supervisor-<robot>.ckpt  services: the supervisor's (machine, numbering)
RUN/outbox/<role>.bin, .idx          services: transitions sent, and their index
RUN/audit.jsonl                      services: hard resets, acks, stops, resumes
RUN/trajectories.json                SRRL: the last forward and reset trajectories (Fig. 5)
RUN/summary.json                     services: the supervisor's final counters
RUN/learner-<role>.json, RUN/sim-<robot>.json   services: what each process ended with
RUN/logs/<process>.log               `srrl up`: each child's output
RUN/robots/<robot>/                  `srrl up --robots N`: each robot's own run folder (its
                                     supervisor's and sim's files above); the learners' stay
                                     in RUN/ (RUN/checkpoints/learner-<role>.ckpt)
RUN/done.json, RUN/train.log         `srrl experiment`: a finished run; its output
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import Any

CHECKPOINTS = "checkpoints"
LATEST = "latest.pt"


def learner_checkpoint_in(folder: Path, role: str) -> Path:
    """A learner's checkpoint in `folder` (its `--checkpoint-dir`; RUN/checkpoints by default)."""
    return Path(folder) / f"learner-{role}.ckpt"


@dataclasses.dataclass(frozen=True)
class RunFolder:
    root: Path

    def __post_init__(self) -> None:
        object.__setattr__(self, "root", Path(self.root))

    # --- every run ------------------------------------------------------------------------------
    @property
    def config(self) -> Path:
        return self.root / "config.yaml"

    @property
    def metrics(self) -> Path:
        return self.root / "metrics.jsonl"

    @property
    def tensorboard(self) -> Path:
        return self.root / "tb"

    @property
    def checkpoints(self) -> Path:
        return self.root / CHECKPOINTS

    def holds_run(self) -> bool:
        """Something ran here already (a new run must not write into it)."""
        return self.checkpoints.exists() or self.metrics.exists()

    # --- the in-process trainers ----------------------------------------------------------------
    @property
    def latest(self) -> Path:
        return self.checkpoints / LATEST

    def step_checkpoint(self, step: int) -> Path:
        return self.checkpoints / f"step_{step}.pt"

    def step_checkpoints(self) -> list[tuple[int, Path]]:
        """(step, path) of every step_<N>.pt, newest first."""
        found = []
        for path in self.checkpoints.glob("step_*.pt"):
            number = path.stem.removeprefix("step_")
            if number.isdigit():
                found.append((int(number), path))
        return sorted(found, reverse=True)

    @property
    def trajectories(self) -> Path:
        return self.root / "trajectories.json"

    # --- the services ---------------------------------------------------------------------------
    def learner_checkpoint(self, role: str) -> Path:
        return learner_checkpoint_in(self.checkpoints, role)

    def supervisor_checkpoint(self, robot: str) -> Path:
        return self.checkpoints / f"supervisor-{robot}.ckpt"

    @property
    def outbox(self) -> Path:
        return self.root / "outbox"

    def outbox_index(self, role: str) -> Path:
        return self.outbox / f"{role}.idx"

    @property
    def audit(self) -> Path:
        return self.root / "audit.jsonl"

    @property
    def summary(self) -> Path:
        return self.root / "summary.json"

    def process_summary(self, name: str) -> Path:
        """What a process ended with: `learner-forward.json`, `sim-r0.json`."""
        return self.root / f"{name}.json"

    @property
    def logs(self) -> Path:
        return self.root / "logs"

    def log(self, process: str) -> Path:
        return self.logs / f"{process}.log"

    # --- a fleet (`srrl up --robots N`) ---------------------------------------------------------
    def robot(self, robot: str) -> RunFolder:
        """Robot `robot`'s own folder in a fleet's run."""
        return RunFolder(self.root / "robots" / robot)

    def ran_to(self, max_steps: int) -> bool:
        """The supervisor's summary says its robot executed all `max_steps` (its run is over;
        a summary written after a SIGTERM has fewer)."""
        try:
            summary = json.loads(self.summary.read_text())
        except (OSError, ValueError):
            return False
        return isinstance(summary, dict) and int(summary.get("steps", 0)) >= max_steps

    def trained(self) -> tuple[Path, Path, str | None]:
        """Where an `srrl up` run keeps (its config.yaml, its learners' checkpoint folder, the
        robot to evaluate by default): this folder's own for one robot. A fleet's learners are
        the fleet's: for FLEET, its first robot's config.yaml (every robot's gives the same task)
        and FLEET/checkpoints; for FLEET/robots/<id>, that robot's config.yaml and the same."""
        robots = self.robots()
        if robots:
            return self.robot(robots[0]).config, self.checkpoints, robots[0]
        fleet, own = self.fleet_of(), self.learner_checkpoint("forward").exists()
        if not own and fleet is not None and fleet.checkpoints.is_dir():
            return self.config, fleet.checkpoints, self.root.resolve().name
        return self.config, self.checkpoints, None

    def fleet_of(self) -> RunFolder | None:
        """The fleet's run whose robot's folder this is (FLEET/robots/<id>, one of its robots),
        else None."""
        here = self.root.resolve()
        if here.parent.name != "robots":
            return None
        fleet = RunFolder(here.parent.parent)
        return fleet if here.name in fleet.robots() else None

    def robots(self) -> list[str]:
        """The robots of a fleet's run (none: a run of one robot, all in RUN/)."""
        folder = self.root / "robots"
        return sorted(p.name for p in folder.iterdir() if p.is_dir()) if folder.is_dir() else []

    # --- `srrl experiment` ----------------------------------------------------------------------
    @property
    def done(self) -> Path:
        return self.root / "done.json"

    @property
    def train_log(self) -> Path:
        return self.root / "train.log"


def write_json_atomic(path: Path, data: Any, indent: int | None = None) -> None:
    """Write JSON to a temporary file and rename it: a reader never sees half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=indent))
    os.replace(tmp, path)
