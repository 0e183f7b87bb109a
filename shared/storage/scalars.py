"""TensorBoard scalars, written with the `tensorboard` package's own event writer: the events
torch's `SummaryWriter` writes for `add_scalar` (the same protobufs, the same file name), without
importing torch (~1.7 s of CPU at every start of the supervisor, which has no tensor to log).

    tb = Scalars(run_dir / "tb", purge_step=None)  # purge_step: a resumed run's first step
    tb.add_scalar("eval/return_mean", 3.2, step)
    tb.flush(); tb.close()
"""

from __future__ import annotations

import time
from pathlib import Path

from tensorboard.compat.proto.event_pb2 import Event, SessionLog
from tensorboard.compat.proto.summary_pb2 import Summary
from tensorboard.summary.writer.event_file_writer import EventFileWriter


class Scalars:
    def __init__(self, log_dir: Path | str, purge_step: int | None = None):
        # (queue and flush interval: SummaryWriter's defaults)
        self._writer = EventFileWriter(str(log_dir), max_queue_size=10, flush_secs=120)
        if purge_step is not None:  # TensorBoard drops the events after it from older files
            now, start = time.time(), SessionLog(status=SessionLog.START)
            self._writer.add_event(
                Event(step=purge_step, wall_time=now, file_version="brain.Event:2")
            )
            self._writer.add_event(Event(step=purge_step, wall_time=now, session_log=start))

    def add_scalar(self, tag: str, value: float, step: int) -> None:
        summary = Summary(value=[Summary.Value(tag=tag, simple_value=float(value))])
        self._writer.add_event(Event(summary=summary, step=int(step), wall_time=time.time()))

    def flush(self) -> None:
        self._writer.flush()

    def close(self) -> None:
        self._writer.close()
