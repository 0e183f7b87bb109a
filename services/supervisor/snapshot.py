"""The supervisor's checkpoint: the SRRL machine and loop, the command and message numbering, and
where metrics.jsonl stood — so that a supervisor killed mid-run resumes by itself.

    snaps = Snapshots(run_dir, robot)
    state = snaps.load()                    # None for a new run; CheckpointError for a bad file
    snaps.bind(loop, backend, extra, every) # what is captured: `SRRLLoop.state_dict()` and more
    snaps.tick()                            # after each decision: every `every` steps, by a thread
    snaps.now()                             # before a hard reset is requested, and at the end
    loop.load_state_dict(state)             # a restarted supervisor

What is not in it, because it is kept elsewhere and more often: the transitions (the outbox,
appended before each is sent: `srrl inspect` counts executed steps from it), the hard resets,
acks, stops and resumes (the audit log, fsync'ed before each is confirmed: the operator's state is
rebuilt from it, so a hard reset pending before a crash is still pending after it). A crash
between two snapshots loses the bookkeeping of the steps since the last one (counters, metrics
lines; at most `--checkpoint-every` steps), never their experience.
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path
from typing import Any

from shared.srrl.loop import SRRLLoop
from shared.storage import checkpoint
from shared.storage.run_folder import RunFolder

log = logging.getLogger("srrl.supervisor")
KIND = "supervisor"


class Snapshots:
    def __init__(self, run_dir: Path, robot: str):
        self.path = RunFolder(run_dir).supervisor_checkpoint(robot)
        self.saved_step = -1
        self.failures = 0  # writes that failed (a full disk): counted, logged, the run goes on
        self._due: dict[str, Any] | None = None
        self._cond = threading.Condition()
        self._file_lock = threading.Lock()  # the writer thread and save_now share one tmp file
        self._closed = False
        self._writer = threading.Thread(target=self._write_loop, name="snapshots", daemon=True)
        self._writer.start()

    def load(self) -> dict[str, Any] | None:
        if not self.path.exists():
            return None
        return checkpoint.load(self.path, KIND)

    # --- capturing (the control loop's thread) --------------------------------------------------
    def capture(self, loop: SRRLLoop, backend: Any, extra: dict[str, Any]) -> dict[str, Any]:
        """The loop's state as plain data, copied: the loop goes on while it is written."""
        return {
            "steps": loop.steps,
            **loop.state_dict(),
            "backend": backend.state_dict(),
            **extra,
        }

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
            except (OSError, TypeError) as err:  # TypeError: a value no checkpoint holds (a bug)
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
            try:
                self._write(state)
            except Exception:  # a bug: logged and counted; the next snapshot is tried all the same
                self.failures += 1
                log.exception("supervisor checkpoint at step %s failed", state.get("steps"))

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify()
        self._writer.join(30.0)
