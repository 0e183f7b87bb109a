"""The supervisor's checkpoint: the SRRL machine and loop, the command and message numbering, and
where metrics.jsonl stood — so that a supervisor killed mid-run resumes by itself.

    snaps = Snapshots(run_dir, robot)
    state = snaps.load()                    # None for a new run; CheckpointError for a bad file
    snaps.save(capture(loop, backend, …))   # periodic: written by a background thread
    snaps.save_now(capture(…))              # before a hard reset is requested, and at the end

What is not in it, because it is kept elsewhere and more often: the transitions (the outbox,
appended before each is sent: `srrl inspect` counts executed steps from it), the hard resets,
acks, stops and resumes (the audit log, fsync'ed before each is confirmed: the operator's state is
rebuilt from it, so a hard reset pending before a crash is still pending after it). A crash
between two snapshots loses the bookkeeping of the steps since the last one (counters, metrics
lines; at most `--checkpoint-every` steps), never their experience.
"""

from __future__ import annotations

import copy
import dataclasses
import logging
import threading
from pathlib import Path
from typing import Any

import numpy as np

from shared import checkpoint
from shared.srrl.loop import Phase, SRRLLoop

log = logging.getLogger("srrl.supervisor")
KIND = "supervisor"


def snapshot_path(run_dir: Path, robot: str) -> Path:
    return Path(run_dir) / "checkpoints" / f"supervisor-{robot}.ckpt"


class Snapshots:
    def __init__(self, run_dir: Path, robot: str):
        self.path = snapshot_path(run_dir, robot)
        self.saved_step = -1
        self.failures = 0  # writes that failed (a full disk): counted, logged, the run goes on
        self._due: dict[str, Any] | None = None
        self._cond = threading.Condition()
        self._file_lock = threading.Lock()  # the writer thread and save_now share one tmp file
        self._closed = False
        self._packed: dict[int, tuple[dict, dict]] = {}  # finished phases, packed once
        self._writer = threading.Thread(target=self._write_loop, name="snapshots", daemon=True)
        self._writer.start()

    def load(self) -> dict[str, Any] | None:
        if not self.path.exists():
            return None
        return checkpoint.load(self.path, KIND)

    # --- capturing (the control loop's thread) --------------------------------------------------
    def capture(self, loop: SRRLLoop, backend: Any, extra: dict[str, Any]) -> dict[str, Any]:
        """The loop's state as plain data, copied: the loop goes on while it is written."""
        phase = loop.phase
        return {
            "steps": loop.steps,
            "machine": loop.machine.state_dict(),  # fresh containers; items never change
            "rng": loop.rng.bit_generator.state,
            "obs": np.array(loop.obs),
            "info": copy.deepcopy(loop.info),
            "phase": None if phase is None else _pack_phase(dataclasses.asdict(phase)),
            "trajectories": {r: self._pack_kept(d) for r, d in loop.trajectories.items()},
            "backend": backend.state_dict(),
            **extra,
        }

    def _pack_kept(self, phases: Any) -> list[dict]:
        out, keep = [], {}
        for p in phases:  # finished phases never change: each is packed once
            hit = self._packed.get(id(p))
            packed = hit[1] if hit is not None and hit[0] is p else _pack_phase(p)
            keep[id(p)] = (p, packed)
            out.append(packed)
        self._packed.update(keep)
        if len(self._packed) > 4 * len(keep) + 16:
            self._packed = keep
        return out

    def bind(self, loop: SRRLLoop, backend: Any, extra: Any, every: int) -> None:
        """What `tick` and `now` capture: the loop, the backend and `extra()` (metrics offset…)."""
        self._loop, self._backend, self._extra, self.every = loop, backend, extra, int(every)
        self._asked_step = loop.steps

    def tick(self) -> None:
        """After each decision: a snapshot every `every` executed steps (written meanwhile)."""
        steps = self._loop.steps
        if self.every > 0 and steps - self._asked_step >= self.every:
            self._asked_step = steps
            self.save(self.capture(self._loop, self._backend, self._extra()))

    def now(self) -> bool:
        return self.save_now(self.capture(self._loop, self._backend, self._extra()))

    # --- writing --------------------------------------------------------------------------------
    def save(self, state: dict[str, Any]) -> None:
        """Hand `state` to the writer thread (the newest wins if it is still busy)."""
        with self._cond:
            self._due = state
            self._cond.notify()

    def save_now(self, state: dict[str, Any]) -> bool:
        """Write `state` before returning (a hard reset is about to be requested; the end)."""
        with self._cond:
            self._due = None
        return self._write(state)

    def _write(self, state: dict[str, Any]) -> bool:
        with self._file_lock:
            if state["steps"] < self.saved_step:
                return True  # an older one that waited behind save_now: never overwrite newer
            try:
                checkpoint.save(self.path, KIND, state)
            except OSError as err:
                self.failures += 1
                log.error("supervisor checkpoint at step %d failed: %s", state["steps"], err)
                return False
            self.saved_step = state["steps"]
            return True

    def _write_loop(self) -> None:
        while True:
            with self._cond:
                while self._due is None and not self._closed:
                    self._cond.wait()
                if self._due is None:
                    return
                state, self._due = self._due, None
            self._write(state)

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify()
        self._writer.join(30.0)


def restore(loop: SRRLLoop, state: dict[str, Any]) -> None:
    """Put a captured state back into a freshly built loop (same run configuration)."""
    loop.machine.load_state_dict(state["machine"])
    loop.rng.bit_generator.state = state["rng"]
    loop.obs, loop.info = np.array(state["obs"], np.float32), dict(state["info"])
    loop.phase = None if state["phase"] is None else _unpack_phase(state["phase"])
    for role, phases in state["trajectories"].items():
        loop.trajectories[role].clear()
        loop.trajectories[role].extend(dataclasses.asdict(_unpack_phase(p)) for p in phases)


def _pack_phase(p: dict[str, Any]) -> dict[str, Any]:
    return {**p, "poses": np.array(p["poses"], np.float64).reshape(-1, 2)}


def _unpack_phase(p: dict[str, Any]) -> Phase:
    poses = [[float(x), float(y)] for x, y in np.asarray(p["poses"]).reshape(-1, 2)]
    return Phase(p["role"], float(p["bay_x"]), poses, p["end"])
