"""A run's records besides its checkpoints: metrics.jsonl and TensorBoard events, written
together (both trainers and the supervisor: one JSON object per line, `kind` ∈ episode, update,
eval, counters, hard_reset, …), and an SRRL run's trajectories.json (Fig. 5)."""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from .run_folder import RunFolder, write_json_atomic

log = logging.getLogger(__name__)


def eval_records(path: Path) -> Iterator[tuple[str, dict[str, Any]]]:
    """Each `eval` line of a metrics.jsonl as (its text, its parsed value); a torn or foreign
    line is skipped."""
    for text in path.read_text().splitlines() if path.is_file() else []:
        try:
            line = json.loads(text)
        except ValueError:
            continue
        if isinstance(line, dict) and line.get("kind") == "eval":
            yield text, line


class Scalars:
    """TensorBoard scalars through the `tensorboard` package's own event writer: the events
    torch's `SummaryWriter.add_scalar` writes (the same protobufs and file name), without
    importing torch (~1.7 s of CPU at every start of the supervisor, which has no tensor to log).
    `purge_step`: a resumed run's first step (TensorBoard drops the older files' events after
    it)."""

    def __init__(self, log_dir: Path | str, purge_step: int | None = None):
        # tensorboard's protobufs (~0.15 s): imported where a run is written, not by every reader
        from tensorboard.compat.proto.event_pb2 import Event, SessionLog
        from tensorboard.compat.proto.summary_pb2 import Summary
        from tensorboard.summary.writer.event_file_writer import EventFileWriter

        self._event, self._summary = Event, Summary
        # (queue and flush interval: SummaryWriter's defaults)
        self._writer = EventFileWriter(str(log_dir), max_queue_size=10, flush_secs=120)
        if purge_step is not None:
            now, start = time.time(), SessionLog(status=SessionLog.START)
            self._writer.add_event(
                Event(step=purge_step, wall_time=now, file_version="brain.Event:2")
            )
            self._writer.add_event(Event(step=purge_step, wall_time=now, session_log=start))

    def add_scalar(self, tag: str, value: float, step: int) -> None:
        scalar = self._summary.Value(tag=tag, simple_value=float(value))
        event = self._event(summary=self._summary(value=[scalar]), step=int(step))
        event.wall_time = time.time()
        self._writer.add_event(event)

    def flush(self) -> None:
        self._writer.flush()

    def close(self) -> None:
        self._writer.close()


class MetricsWriter:
    """metrics.jsonl and TensorBoard, written together. Everything in the JSON lines is a function
    of the seed alone (no wall-clock values), so a resumed run writes the very same file; speeds go
    to TensorBoard and the log only."""

    def __init__(
        self, out_dir: Path, step: int = 0, updates: int = 0, resume_offset: int | None = None
    ):
        """A fresh file, or with `resume_offset` the file of a run resumed at `step`."""
        folder = RunFolder(out_dir)
        self.path = folder.metrics
        # TensorBoard first: where it cannot be written (its package missing) no metrics.jsonl
        # is begun, which would make the folder look like a run. purge_step drops the events
        # after the checkpoint, as the truncation below drops the lines.
        purge_step = None if resume_offset is None else step + 1
        self._tb = Scalars(folder.tensorboard, purge_step)
        if resume_offset is not None:
            # Drop whatever the stopped run wrote after its last checkpoint: the resumed run
            # writes those lines again, identically.
            with self.path.open("r+b") as f:
                f.truncate(resume_offset)
        self._file = self.path.open("a", encoding="utf-8")
        self._clock = (time.perf_counter(), step, updates)  # for the speeds in `progress`

    def write(self, kind: str, step: int, **values: Any) -> None:
        """One JSON line `{"kind", "step", **values}`; numeric values also as TensorBoard scalars
        `<kind>/<name>`."""
        self._file.write(json.dumps({"kind": kind, "step": step, **values}) + "\n")
        for name, value in values.items():
            if isinstance(value, int | float):  # bool too: a violation is a 0/1 scalar
                self._tb.add_scalar(f"{kind}/{name}", float(value), step)

    def progress(
        self, step: int, steps: int, updates: int, recent_returns: list[float], stats: dict
    ) -> None:
        """The periodic progress: an `update` line of mean agent stats (when there were updates),
        the speeds since the last call to TensorBoard only, and one log line."""
        now = time.perf_counter()
        dt = max(now - self._clock[0], 1e-9)
        sps, ups = (step - self._clock[1]) / dt, (updates - self._clock[2]) / dt
        self._clock = (now, step, updates)
        if stats:
            self.write("update", step, updates=updates, **stats)
        self._tb.add_scalar("perf/steps_per_s", sps, step)
        self._tb.add_scalar("perf/updates_per_s", ups, step)
        # (an SRRL run's `<role>/<stat>` means go to the file and TensorBoard, not the log line)
        losses = " ".join(f"{k}={v:.4g}" for k, v in stats.items() if "/" not in k)
        recent = ", ".join(f"{r:.1f}" for r in recent_returns)
        log.info(
            "step %d/%d  %.0f steps/s  %.1f updates/s  last returns [%s]  %s",
            *(step, steps, sps, ups, recent, losses),
        )

    def offset(self) -> int:
        """Bytes written so far, everything flushed: where a resume truncates the file to."""
        self._file.flush()
        self._tb.flush()
        return self._file.tell()

    def close(self) -> None:
        self._file.close()
        self._tb.close()


class StepLines:
    """The `episode` and `counters` lines of metrics.jsonl after each executed step of an SRRL
    run (`run`: its SRRLRunConfig; `counters`: the machine's Counters), written alike by the
    in-process trainer and the supervisor, so that their files can be compared line for line."""

    def __init__(self, metrics: MetricsWriter, run: Any, counters: Any):
        self.metrics, self.run, self.c = metrics, run, counters
        self.seen = counters.forward_episodes

    def after_step(
        self,
        steps: int,
        updates: int,
        total: int | None = None,
        agent_stats: Callable[[], dict[str, float]] | None = None,
    ) -> None:
        """`agent_stats`: the agents' mean update stats since the last `update` line (the
        in-process trainer's; the supervisor has none: its learners are other processes)."""
        c = self.c
        while self.seen < c.forward_episodes:  # one line per finished forward episode
            ret = c.forward_returns[self.seen]
            self.metrics.write("episode", steps, role="forward", **{"return": ret})
            self.seen += 1
        if steps % self.run.log_every == 0:
            recent, stats = c.forward_returns[-5:], {"hard_resets": float(c.hard_resets)}
            stats.update(agent_stats() if agent_stats is not None else {})
            self.metrics.progress(steps, total or self.run.steps, updates, recent, stats)
            self.metrics.write("counters", steps, **c.snapshot())


def write_trajectories(folder: Path, trajectories: dict[str, Any]) -> None:
    """RUN/trajectories.json: the kept forward and reset phases (`SRRLLoop.trajectories`)."""
    data = {"walls_relative_to": "bay_x", **{r: list(d) for r, d in trajectories.items()}}
    write_json_atomic(RunFolder(folder).trajectories, data)
