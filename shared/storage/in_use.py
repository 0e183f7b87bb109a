"""One `srrl up` per run folder and side: a second one on a folder that is live (`--resume` as
the first one's refusal suggests, or the same command in another terminal) would start a second
supervisor commanding the same robot, writing the same logs and outbox. Each side takes an
exclusive lock (flock) on a file in the folder for its whole life; the kernel drops it when the
process ends, however it ends (SIGKILL too), so a crashed run is never locked out."""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

SIDES = {"all": ("robot", "learner"), "robot": ("robot",), "learner": ("learner",)}
_held: dict[Path, int] = {}  # each lock file's descriptor: held until this process exits


def check(folder: Path, side: str) -> None:
    """ValueError naming who holds `folder` for `side` now, if another process does (the run's
    checks: nothing is held by them)."""
    if folder.is_dir():
        claim(folder, side, hold=False)


def claim(folder: Path, side: str, hold: bool = True) -> None:
    """Hold `folder` for `side` (all: both sides) or raise ValueError naming who has it (this
    process holding it already is fine)."""
    folder.mkdir(parents=True, exist_ok=True)
    taken: dict[Path, int] = {}
    for part in SIDES[side]:
        path = (folder / f".srrl-up-{part}.lock").resolve()
        if path in _held:
            continue
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            owner = os.read(fd, 64).decode(errors="replace").strip() or "?"
            os.close(fd)
            for other in taken.values():
                os.close(other)
            raise ValueError(
                f"{folder} is in use: srrl up (pid {owner}) runs its {part} side now; stop it "
                f"first (Ctrl-C there), then go on with --resume"
            ) from None
        taken[path] = fd
    if not hold:
        for fd in taken.values():
            os.close(fd)  # (closing lets go of its lock)
        return
    for fd in taken.values():
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    _held.update(taken)
