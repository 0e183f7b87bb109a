"""metrics.py's Scalars writes the events torch's SummaryWriter writes for `add_scalar` (compared
event for event, the wall time aside), with and without a resumed run's purge_step, and
TensorBoard's own reader reads them."""

from __future__ import annotations

from pathlib import Path

import pytest
from tensorboard.backend.event_processing.event_file_loader import RawEventFileLoader
from tensorboard.compat.proto.event_pb2 import Event
from torch.utils.tensorboard import SummaryWriter

from shared.storage.metrics import Scalars


def events(folder: Path) -> list[Event]:
    (path,) = folder.glob("events.out.tfevents.*")
    out = [Event.FromString(raw) for raw in RawEventFileLoader(str(path)).Load()]
    for e in out:
        assert e.wall_time > 0
        e.wall_time = 0.0
    return out


@pytest.mark.parametrize("purge_step", [None, 7])
def test_the_events_of_torch_s_summary_writer(tmp_path, purge_step):
    ours, theirs = (
        Scalars(tmp_path / "ours", purge_step),
        SummaryWriter(str(tmp_path / "torch"), purge_step=purge_step),
    )
    for writer in (ours, theirs):
        for step in range(5):
            writer.add_scalar("eval/return_mean", step * 0.5, step)
            writer.add_scalar("episode/violation", True, step)
        writer.flush()
        writer.close()
    got, want = events(tmp_path / "ours"), events(tmp_path / "torch")
    assert [e.SerializeToString() for e in got] == [e.SerializeToString() for e in want]
    assert len(got) == 1 + 10 + (2 if purge_step is not None else 0)  # + the file version
    assert got[-1].summary.value[0].tag == "episode/violation" and got[-1].step == 4
