"""The children of `srrl up`: each its own process and session, logging to its file, restarted
with a backoff when it dies (as compose's `restart:`), stopped supervisor first."""

from __future__ import annotations

import contextlib
import logging
import re
import signal
import subprocess
import time
from pathlib import Path

from shared.runtime.process import TRY_AGAIN  # (a child exits so when its router is not up yet)

log = logging.getLogger("srrl.up")
_STAMP = re.compile(r"^\d{4}-\d\d-\d\d \d\d:\d\d:\d\d[,.]\d+ ")

STOP_WAIT_S = 8.0
BACKOFF_S = 1.0  # the first restart's wait; doubled with each (as compose's), at most 30 s
HEALTHY_S = 60.0  # a child up this long before it dies starts a new series of restarts
REFUSED = 2  # the exit status of a usage or configuration error: a restart won't help
EARLY_S = 10.0  # a child that fails this soon after its start,
SAME_EARLY = 3  # this many times in a row with the same last error, will fail again: given up


class Children:
    def __init__(self, log_dir: Path):
        self.log_dir = log_dir
        self.procs: dict[str, subprocess.Popen] = {}
        self.commands: dict[str, list[str]] = {}
        self.restarts: dict[str, int] = {}  # per child: how often it was restarted
        self.due: dict[str, float] = {}  # dead children: when they are started again
        self.started_at: dict[str, float] = {}
        self.log_from: dict[str, int] = {}  # where this incarnation's output begins in its log
        self.retired: set[str] = set()  # finished for good (a fleet's robot done): not restarted
        self.early: dict[str, tuple[int, str]] = {}  # per child: (early failures in a row, why)

    def start(self, name: str, command: list[str]) -> None:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.commands[name] = command  # what a restart runs again
        with open(self.log_dir / f"{name}.log", "ab") as out:
            self.log_from[name] = out.tell()
            self.procs[name] = subprocess.Popen(
                command,
                stdout=out,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                start_new_session=True,  # our signals reach them in the order we choose
            )
        self.started_at[name] = time.monotonic()
        log.info("started %s (pid %d)", name, self.procs[name].pid)

    def dead(self) -> list[tuple[str, int]]:
        return [
            (n, p.returncode)
            for n, p in self.procs.items()
            if p.poll() is not None and n not in self.due and n not in self.retired
        ]

    def retire(self, name: str) -> None:
        """`name` finished its work (exit 0): never restarted, no longer reported dead."""
        self.retired.add(name)

    def restart_or_give_up(self, dead: list[tuple[str, int]], max_restarts: int) -> bool:
        """Restart each dead child after its backoff (as compose's `restart:`); False when
        one has died more than `max_restarts` times. Called every 0.2 s by `srrl up`."""
        now = time.monotonic()
        for name, rc in dead:
            if now - self.started_at.get(name, now) > HEALTHY_S:
                self.restarts[name] = 0  # it ran well for a while: a new series of restarts
            n = self.restarts.get(name, 0)
            log_file = self.log_dir / f"{name}.log"
            if rc == REFUSED:  # a usage or configuration error (a bad checkpoint)
                log.error("%s refused to start (exit 2, see %s): not restarted", name, log_file)
                self.say_why(name)
                return False
            if n >= max_restarts:
                log.error("%s exited with %d, %d restarts already: giving up", name, rc, n)
                self.say_why(name)
                return False
            if self.fails_alike(name, rc, now):
                log.error(
                    "%s failed %d times in a row within %.0f s of its start, the same way each "
                    "time (exit %d): not restarted",
                    *(name, SAME_EARLY, EARLY_S, rc),
                )
                self.say_why(name)
                return False
            wait = min(30.0, BACKOFF_S * 2.0**n)
            log.warning(
                "%s exited with %d (see %s): restart #%d in %.0f s", name, rc, log_file, n + 1, wait
            )
            self.say_why(name, logging.WARNING)
            self.due[name] = now + wait
        for name, at in list(self.due.items()):
            if now >= at:
                del self.due[name]
                self.restarts[name] = self.restarts.get(name, 0) + 1
                self.start(name, self.commands[name])
        return True

    def fails_alike(self, name: str, rc: int, now: float) -> bool:
        """Has `name` now failed early (an error exit within EARLY_S of its start, not a signal)
        SAME_EARLY times in a row with the same last error line? (A crash at start that a
        restart repeats: a bad setting the parent could not check.)"""
        early = rc > 0 and rc != TRY_AGAIN and now - self.started_at.get(name, now) < EARLY_S
        why = (last_errors(self.log_dir / f"{name}.log", self.log_from.get(name, 0)) or [""])[-1]
        why = _STAMP.sub("", why)  # (a logged error line begins with its time)
        count, before = self.early.get(name, (0, ""))
        count = (count + 1 if why == before else 1) if early else 0
        self.early[name] = (count, why)
        return count >= SAME_EARLY

    def stop(self) -> None:
        """SIGTERM the supervisor first (it holds the robot), then the rest, the router once they
        have exited; at the deadline, every straggler gets SIGUSR1 (its stacks into its log) and
        SIGKILL, all together."""
        order = sorted(self.procs, key=lambda n: (not n.startswith("supervisor"), n == "router"))
        deadline = time.monotonic() + STOP_WAIT_S
        for name in order:
            proc = self.procs[name]
            if name == "router":  # last: a client whose router is gone hangs in its close
                for other in order[:-1]:
                    _wait(self.procs[other], deadline - time.monotonic())
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                if name.startswith("supervisor"):
                    _wait(proc, min(4.0, deadline - time.monotonic()))
        for name in order:
            _wait(self.procs[name], deadline - time.monotonic())
        stragglers = [n for n in order if self.procs[n].poll() is None]
        for name in stragglers:
            log.warning("%s did not stop in time: killed (its stacks: its log)", name)
            with contextlib.suppress(OSError):
                self.procs[name].send_signal(signal.SIGUSR1)  # faulthandler → its log
        if stragglers:
            time.sleep(0.3)
        for name in stragglers:
            with contextlib.suppress(OSError):
                self.procs[name].kill()
        for name in stragglers:
            _wait(self.procs[name], 1.0)

    def say_why(self, name: str, level: int = logging.ERROR) -> None:
        """The child's last error lines (its traceback, or its ERROR lines) from its log."""
        for line in last_errors(self.log_dir / f"{name}.log", self.log_from.get(name, 0)):
            log.log(level, "%s| %s", name, line)


def _wait(proc: subprocess.Popen, seconds: float) -> bool:
    try:
        proc.wait(timeout=max(0.05, seconds))
        return True
    except subprocess.TimeoutExpired:
        return False


def last_errors(log_file: Path, start: int = 0, most: int = 12) -> list[str]:
    """What a child said last about why it failed (its output from byte `start` on): its last
    traceback, else its last ERROR (or CRITICAL) lines, at most `most` lines."""
    try:
        with open(log_file, "rb") as f:
            f.seek(0, 2)
            f.seek(max(start, f.tell() - 65536))
            lines = f.read().decode(errors="replace").splitlines()
    except OSError:
        return []
    starts = [i for i, line in enumerate(lines) if line.startswith("Traceback (most recent")]
    if starts:
        tail = lines[starts[-1] :]
        return tail if len(tail) <= most else [*tail[:2], "…", *tail[-(most - 3) :]]
    errors = [line for line in lines if " ERROR " in line or " CRITICAL " in line]
    return errors[-most:]
