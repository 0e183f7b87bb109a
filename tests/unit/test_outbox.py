"""The supervisor's outbox (shared/storage/outbox.py) and `srrl inspect`."""

from __future__ import annotations

import json
import struct
import time

import msgpack
import pytest
from wire_helpers import paper_transitions

from services.supervisor.learner_feed import LearnerFeed
from services.supervisor.wiring import Wiring
from shared.cli import main
from shared.storage import checkpoint
from shared.storage.integrity import inspect_run
from shared.storage.outbox import Outbox, read_index
from shared.transport.keys import Keys
from shared.transport.messages import SCHEMA_VERSION, Decoder, encode


def test_outbox_keeps_until_confirmed_and_resends_in_order(tmp_path):
    box = Outbox(tmp_path, "forward")
    for seq in range(1, 6):
        box.append(seq, f"m{seq}".encode(), rows=1 + (seq == 3), bridges=int(seq == 3))
    assert [s for s, _ in box.since(2)] == [3, 4, 5]
    box.confirm(3)
    assert [s for s, _ in box.since(3)] == [4, 5]
    with pytest.raises(LookupError, match="confirmed"):
        box.since(1)  # the learner lost what its checkpoint was said to hold
    with pytest.raises(ValueError):
        box.append(5, b"again", 1, 0)
    box.close()
    assert read_index(tmp_path / "forward.idx") == [
        (1, 1, 0), (2, 1, 0), (3, 2, 1), (4, 1, 0), (5, 1, 0)
    ]  # fmt: skip


def test_outbox_file_is_compacted_without_losing_pending(tmp_path):
    box = Outbox(tmp_path, "reset")
    big = b"x" * 200_000
    for seq in range(1, 21):
        box.append(seq, big + bytes([seq]), 1, 0)
    box.confirm(15)  # the sync thread rewrites the file (within a second or two)
    deadline = time.monotonic() + 10
    while (tmp_path / "reset.bin").stat().st_size > 6 * 200_100 and time.monotonic() < deadline:
        time.sleep(0.05)
    box.append(21, big + bytes([21]), 1, 0)
    assert (tmp_path / "reset.bin").stat().st_size < 7 * 200_100
    assert [r[-1] for _, r in box.since(15)] == [16, 17, 18, 19, 20, 21]
    box.close()
    data = (tmp_path / "reset.bin").read_bytes()
    assert data.count(big) == 6  # what the file holds: the pending ones, once each


def test_index_skips_a_torn_last_line(tmp_path):
    (tmp_path / "forward.idx").write_text("1 1 0\n2 2 1\n3 1")
    assert read_index(tmp_path / "forward.idx") == [(1, 1, 0), (2, 2, 1)]


def fake_run(tmp_path, sent: int, held: int, stored_rows: int, skipped: int = 0):
    (tmp_path / "outbox").mkdir()
    (tmp_path / "outbox" / "forward.idx").write_text(
        "".join(f"{s} 1 0\n" for s in range(1, sent + 1))
    )
    state = {
        "last_seq": {"r0": held},
        "counts": {"received": stored_rows, "duplicates": 2, "missing": skipped, "gaps": 0},
        "buffer": {"size": stored_rows},
        "agent": {"updates": 40},
    }
    checkpoint.save(tmp_path / "checkpoints" / "learner-forward.ckpt", "learner", state)


def test_inspect_a_whole_run(tmp_path, capsys):
    fake_run(tmp_path, sent=10, held=10, stored_rows=10)
    r = inspect_run(tmp_path)["roles"]["forward"]
    assert (r["executed"], r["bridges"], r["replay_rows"]) == (10, 0, 10)
    assert (r["missing"], r["duplicates"], r["weights_version"]) == (0, 0, 40)
    assert main(["inspect", str(tmp_path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["ok"] and out["roles"]["forward"]["replay_rows"] == 10


@pytest.mark.parametrize(
    "held, stored, skipped, missing, dups",
    [(8, 8, 0, 2, 0), (10, 12, 0, 0, 2), (10, 7, 3, 3, 0)],
)
def test_inspect_finds_lost_and_doubled_rows(tmp_path, held, stored, skipped, missing, dups):
    fake_run(tmp_path, sent=10, held=held, stored_rows=stored, skipped=skipped)
    r = inspect_run(tmp_path)["roles"]["forward"]
    assert (r["missing"], r["duplicates"]) == (missing, dups)
    assert main(["inspect", str(tmp_path)]) == 1


def test_inspect_refuses_an_empty_folder_and_a_broken_checkpoint(tmp_path):
    assert main(["inspect", str(tmp_path)]) == 2
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "learner-forward.ckpt").write_bytes(b"broken")
    assert main(["inspect", str(tmp_path)]) == 2


def test_a_restarted_supervisor_reopens_its_outbox(tmp_path):
    box = Outbox(tmp_path, "forward")
    for seq in range(1, 5):
        box.append(seq, f"m{seq}".encode(), rows=1 + (seq == 2), bridges=int(seq == 2))
    box.confirm(1)
    box.close()
    # The crash: message 5 reached .bin but not its index line; message 6 is torn in .bin.
    with open(tmp_path / "forward.bin", "ab") as f:
        f.write(struct.pack("<IQHH", 2, 5, 1, 0) + b"m5")
        f.write(struct.pack("<IQHH", 9, 6, 1, 0) + b"m6")
    with open(tmp_path / "forward.idx", "a") as f:
        f.write("5 1")  # torn: its line will be written again, whole
    again = Outbox(tmp_path, "forward")
    assert (again.last, again.executed) == (5, 5)  # seq 2: 2 rows, 1 a bridge
    assert [(s, r) for s, r in again.since(1)] == [(2, b"m2"), (3, b"m3"), (4, b"m4"), (5, b"m5")]
    again.append(6, b"m6", 1, 0)
    again.close()
    assert read_index(tmp_path / "forward.idx") == [
        (1, 1, 0), (2, 2, 1), (3, 1, 0), (4, 1, 0), (5, 1, 0), (6, 1, 0)
    ]  # fmt: skip
    third = Outbox(tmp_path, "forward")
    assert [s for s, _ in third.since(0)] == [1, 2, 3, 4, 5, 6]  # nothing confirmed was cut
    third.close()


class _NoBus:
    def publisher(self, key, kind):
        return None


def test_a_run_whose_outbox_holds_another_wire_schema_is_refused(tmp_path):
    """An srrl of another wire schema cannot resend what a learner still lacks: it says so at
    start instead of sending messages every learner would drop."""
    msg = paper_transitions(rows=1)
    box = Outbox(tmp_path, "forward")
    box.append(1, encode(msg), 1, 0)
    box.close()
    args = (Wiring(_NoBus(), Keys("r0"), None, Decoder(), None, False), tmp_path)
    LearnerFeed(*args).close()  # the same schema: resumed
    old = msgpack.packb({**msgpack.unpackb(encode(msg)), "v": SCHEMA_VERSION - 1})
    box = Outbox(tmp_path, "reset")
    box.append(1, old, 1, 0)
    box.close()
    with pytest.raises(ValueError, match=f"reset transitions of wire schema {SCHEMA_VERSION - 1}"):
        LearnerFeed(*args)
