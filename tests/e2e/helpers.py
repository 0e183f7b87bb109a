"""Starting the system the way a user does (console scripts in the venv), with bounded waits."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

from shared.runtime.net import fetch_json as get_json
from shared.runtime.net import free_port

__all__ = [
    "CHROMIUM", "SRRL", "chromium", "free_port", "get_json", "kill_group", "lines", "start", "stop",
    "wait_for",
]  # fmt: skip

BIN = Path(sys.executable).parent
SRRL = str(BIN / "srrl")
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"  # Debian's: Playwright downloads none


def chromium(pw):
    """A headless Debian chromium driven by Playwright (`pw`: a sync_playwright() context)."""
    return pw.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])


def start(args: list[str], log: Path) -> subprocess.Popen:
    """A child in its own session (so a signal reaches it alone), output to `log`."""
    out = open(log, "wb")  # noqa: SIM115  closed by the child's exit; kept for the test's life
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        args,
        stdout=out,
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
        start_new_session=True,
        env=env,
    )


def stop(proc: subprocess.Popen, timeout: float = 15.0) -> int:
    """SIGTERM and wait; a process still there after `timeout` is killed (and the test fails)."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(5)
        raise AssertionError(
            f"{proc.args[:3]} did not stop within {timeout} s of SIGTERM"
        ) from None


def kill_group(proc: subprocess.Popen) -> None:
    """Cleanup for `finally`: SIGTERM first (`srrl up` then stops its own children, which live in
    sessions of their own), SIGKILL for whatever is left of the child's group."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(signal.SIGTERM)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=12)
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGKILL)


def lines(path: Path, *kinds: str) -> list[dict]:
    out = []
    for text in path.read_text().splitlines():
        row = json.loads(text)
        if row["kind"] in kinds:
            out.append(row)
    return out


def wait_for(predicate, timeout: float, what: str, interval: float = 0.2):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")
