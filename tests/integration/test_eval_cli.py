"""`srrl eval`'s two processes as its CLI runs them (shared/cli/robot_eval.py `run_evaluator`),
with stand-ins for the driver and the evaluator: a driver that dies is restarted, and a stop
(SIGTERM, a terminal's Ctrl-C) gives the evaluator the time to write its report."""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from pathlib import Path

import pytest

from shared.cli import robot_eval
from shared.cli.children import Children

pytestmark = pytest.mark.timeout(60)

# an evaluator: its stop on SIGINT/SIGTERM, 0.5 s to "hold the robot and write its report"
EVALUATOR = """
import signal, sys, time
from pathlib import Path
stop = []
for sig in (signal.SIGINT, signal.SIGTERM):
    signal.signal(sig, lambda *_: stop.append(1))
Path(sys.argv[1]).write_text("started")
while not stop and not Path(sys.argv[2]).exists():
    time.sleep(0.02)
time.sleep(0.5)
Path(sys.argv[1]).write_text("report")
"""
DRIVER = "import time; time.sleep(60)"


def until(condition, seconds: float = 20.0) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.05)


def evaluator(tmp_path: Path) -> list[str]:
    return [sys.executable, "-c", EVALUATOR, str(tmp_path / "report"), str(tmp_path / "done")]


def test_a_dead_driver_is_restarted_and_the_evaluators_exit_is_the_code(tmp_path, monkeypatch):
    monkeypatch.setattr("shared.cli.children.BACKOFF_S", 0.1)
    children = Children(tmp_path / "logs")
    children.start("sim-r0", [sys.executable, "-c", DRIVER])
    first, seen = children.procs["sim-r0"].pid, []

    def kill_then_end() -> None:  # the driver SIGKILLed mid-evaluation, which then ends
        until(lambda: (tmp_path / "report").exists())
        os.kill(first, signal.SIGKILL)
        until(lambda: children.procs["sim-r0"].pid != first)
        seen.append(children.restarts["sim-r0"])
        (tmp_path / "done").touch()

    helper = threading.Thread(target=kill_then_end)
    try:
        helper.start()
        code = robot_eval.run_evaluator(evaluator(tmp_path), children)
        helper.join(20)
        assert code == 0 and seen == [1] and (tmp_path / "report").read_text() == "report"
    finally:
        children.stop()


def test_a_stop_lets_the_evaluator_write_its_report(tmp_path):
    """A SIGTERM to `srrl eval` (or a terminal's Ctrl-C, which reaches the evaluator as well):
    the evaluator had been killed 0.25 s after a Ctrl-C (subprocess.call), its report unwritten."""
    children = Children(tmp_path / "logs")
    children.start("sim-r0", [sys.executable, "-c", DRIVER])
    handlers = {s: signal.getsignal(s) for s in robot_eval.STOPS}
    try:
        threading.Timer(1.5, lambda: os.kill(os.getpid(), signal.SIGTERM)).start()
        code = robot_eval.run_evaluator(evaluator(tmp_path), children)
        assert code == 130 and (tmp_path / "report").read_text() == "report"
        assert {s: signal.getsignal(s) for s in robot_eval.STOPS} == handlers  # put back
    finally:
        children.stop()
