"""The supervisor's outbox: every transitions message it sends, kept until the learner holds it
in a checkpoint, so that a learner restarted from that checkpoint gets the rest again.

    box = Outbox(run_dir / "outbox", "forward")
    box.append(seq, raw, rows=1, bridges=0)   # before the message goes out
    box.since(last_seq)                       # [(seq, raw), …] to resend, in order
    box.confirm(checkpoint_seq)               # the learner's checkpoint holds up to here

On disk, per role: `<role>.bin`, the messages not yet confirmed (records: u32 length, u64 seq,
u16 rows, u16 bridges, bytes), appended, and rewritten by the sync thread without the confirmed
ones once they are most of the file; and
`<role>.idx`, one line "seq rows bridges" per message sent, never shortened: what `srrl inspect`
(shared/storage/integrity.py) counts the run's executed steps and bridging rows from. A restarted
supervisor opens both again (`Outbox(folder, role)` on an existing folder): a record or line torn
by the crash is cut off, and a message in `.bin` whose index line was not written yet gets it.
fsync policy: every append is flushed to the operating system at once (a crash or `kill -9`
of the supervisor loses nothing); a background thread fsyncs the files once a second (never the
control loop: an fsync can take tens of ms) and `close` does at the end, so a power loss can
lose the last second.
"""

from __future__ import annotations

import os
import struct
import threading
from collections import OrderedDict
from pathlib import Path

_HEAD = struct.Struct("<IQHH")
FSYNC_EVERY_S = 1.0


class Outbox:
    def __init__(self, folder: Path, role: str):
        self.folder, self.role = Path(folder), role
        self.folder.mkdir(parents=True, exist_ok=True)
        self.pending: OrderedDict[int, bytes] = OrderedDict()
        self._counts: dict[int, tuple[int, int]] = {}  # seq → (rows, bridges) of the pending
        self.confirmed = 0
        self.executed = 0  # executed steps in the messages sent (rows − bridges), this run
        self.last = self._reopen()
        self._bin = open(self.folder / f"{role}.bin", "ab")  # noqa: SIM115  closed in close()
        self._idx = open(self.folder / f"{role}.idx", "a")  # noqa: SIM115
        self._dropped_bytes = 0
        self._size = self._bin.tell()
        self._lock = threading.Lock()  # the files and `pending` against the sync thread
        self._compact_due = False
        self._closing = threading.Event()
        self._syncer = threading.Thread(target=self._sync_loop, name=f"outbox-{role}", daemon=True)
        self._syncer.start()

    def _reopen(self) -> int:
        """Read what an earlier supervisor of this run left; the newest seq sent (0: none)."""
        bin_path, idx_path = self.folder / f"{self.role}.bin", self.folder / f"{self.role}.idx"
        records, good = [], 0
        if bin_path.exists():
            data = bin_path.read_bytes()
            while good + _HEAD.size <= len(data):
                length, seq, rows, bridges = _HEAD.unpack_from(data, good)
                end = good + _HEAD.size + length
                if end > len(data):
                    break  # torn by the crash: never sent (it is appended before sending)
                records.append((seq, rows, bridges, data[good + _HEAD.size : end]))
                good = end
            if good < len(data):
                os.truncate(bin_path, good)
        last = 0
        if idx_path.exists():
            text = idx_path.read_text()
            if text and not text.endswith("\n"):  # a torn last line
                text = text[: text.rfind("\n") + 1]
                idx_path.write_text(text)
            for line in text.splitlines():
                seq, rows, bridges = (int(v) for v in line.split())
                last, self.executed = max(last, seq), self.executed + rows - bridges
        lines = [f"{seq} {rows} {bridges}\n" for seq, rows, bridges, _ in records if seq > last]
        self.executed += sum(rows - bridges for seq, rows, bridges, _ in records if seq > last)
        if lines:
            with open(idx_path, "a") as f:
                f.writelines(lines)
        for seq, rows, bridges, raw in records:
            self.pending[seq], self._counts[seq] = raw, (rows, bridges)
        return max([last, *(seq for seq, *_ in records)])

    def append(self, seq: int, raw: bytes, rows: int, bridges: int) -> None:
        """Record a message before it is sent: held for a resend, and its index line."""
        if seq <= self.last:
            raise ValueError(f"outbox {self.role}: seq {seq} after {self.last}")
        self.last, self.executed = seq, self.executed + rows - bridges
        with self._lock:
            self.pending[seq], self._counts[seq] = raw, (rows, bridges)
            self._bin.write(_HEAD.pack(len(raw), seq, rows, bridges) + raw)
            self._bin.flush()
            self._size += _HEAD.size + len(raw)
            self._idx.write(f"{seq} {rows} {bridges}\n")
            self._idx.flush()

    def get(self, seq: int) -> bytes:
        """The message `seq` (LookupError when it was confirmed and forgotten, or never sent)."""
        raw = self.pending.get(seq)
        if raw is None:
            raise LookupError(f"outbox {self.role}: seq {seq} not held (≤ {self.confirmed} gone)")
        return raw

    def since(self, last_seq: int) -> list[tuple[int, bytes]]:
        """Every message after `last_seq`, in order (what a restarted learner lacks)."""
        if last_seq < self.confirmed:
            raise LookupError(
                f"outbox {self.role}: the learner is back at seq {last_seq}, but seqs up to "
                f"{self.confirmed} were confirmed as checkpointed and are gone from the outbox"
            )
        return [(s, raw) for s, raw in self.pending.items() if s > last_seq]

    def confirm(self, checkpoint_seq: int) -> None:
        """The learner's newest checkpoint holds every seq ≤ `checkpoint_seq`: forget them
        (the file is rewritten without them later, by the sync thread)."""
        with self._lock:
            while self.pending and next(iter(self.pending)) <= checkpoint_seq:
                seq, raw = self.pending.popitem(last=False)
                self._counts.pop(seq, None)
                self._dropped_bytes += _HEAD.size + len(raw)
            self.confirmed = max(self.confirmed, checkpoint_seq)
            if self._dropped_bytes > 1 << 20 and self._dropped_bytes > self._size // 2:
                self._compact_due = True

    def _compact(self) -> None:
        """Rewrite `<role>.bin` with the pending messages only (tmp, fsync, rename). The bulk
        is written outside the lock; only what was appended meanwhile is written under it."""
        with self._lock:
            items = [(seq, raw, *self._counts[seq]) for seq, raw in self.pending.items()]
            self._compact_due = False
        path = self.folder / f"{self.role}.bin"
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "wb") as f:
            for seq, raw, rows, bridges in items:
                f.write(_HEAD.pack(len(raw), seq, rows, bridges) + raw)
            f.flush()
            os.fsync(f.fileno())
        newest = items[-1][0] if items else 0
        with self._lock:
            if self._bin.closed:
                tmp.unlink(missing_ok=True)
                return
            with open(tmp, "ab") as f:
                for seq, raw in self.pending.items():
                    if seq > newest:
                        f.write(_HEAD.pack(len(raw), seq, *self._counts[seq]) + raw)
            self._bin.close()
            os.replace(tmp, path)
            self._bin = open(path, "ab")  # noqa: SIM115
            self._size = self._bin.tell()
            self._dropped_bytes = sum(
                _HEAD.size + len(raw) for seq, raw, *_ in items if seq not in self.pending
            )

    def sync(self) -> None:
        with self._lock:
            if self._bin.closed:
                return
            fds = [os.dup(f.fileno()) for f in (self._bin, self._idx)]
        for fd in fds:  # outside the lock: the control loop goes on appending meanwhile
            try:
                os.fsync(fd)
            finally:
                os.close(fd)

    def _sync_loop(self) -> None:
        while not self._closing.wait(FSYNC_EVERY_S):
            if self._compact_due:
                self._compact()
            self.sync()

    def close(self) -> None:
        if self._closing.is_set():
            return
        self._closing.set()
        self._syncer.join(5.0)
        self.sync()
        with self._lock:
            self._bin.close()
            self._idx.close()


def read_index(path: Path) -> list[tuple[int, int, int]]:
    """(seq, rows, bridges) per line; a torn last line (a crash mid-write) is skipped."""
    out = []
    if not path.exists():
        return out
    for line in path.read_text().splitlines():
        parts = line.split()
        if len(parts) == 3 and all(p.isdigit() for p in parts):
            out.append((int(parts[0]), int(parts[1]), int(parts[2])))
    return out
