"""Faults injected into a real `srrl up` (issue 9): a learner killed with SIGKILL mid-run is
restarted by `srrl up`, resumes from its checkpoint and is caught up from the supervisor's
outbox: over the whole run nothing is lost and nothing stored twice (`srrl inspect`), and in
lockstep its replay and weights end exactly as in the same run without the kill."""

from __future__ import annotations

import json
import os
import signal
import subprocess
from pathlib import Path

import pytest

from .helpers import SRRL, free_port, get_json, kill_group, start, wait_for

STEPS = 400
RUN = ["--profile", "small", "--seed", "2", "--auto-ack", "--pacing", "lockstep"]


def argvs() -> list[tuple[int, list[bytes]]]:
    out = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            out.append((int(cmdline.parent.name), cmdline.read_bytes().split(b"\0")))
        except OSError:
            continue
    return out


def pid_of(out: Path, role: str) -> int | None:
    """The pid of the learner of `role` that `srrl up` started for the run folder `out`."""
    for pid, argv in argvs():
        if b"services.learner" in argv and role.encode() in argv and str(out).encode() in argv:
            return pid
    return None


def up(tmp_path: Path, name: str, kill_at: int | None) -> Path:
    out, port = tmp_path / name, free_port()
    cmd = [SRRL, "up", "--max-steps", str(STEPS), *RUN, "--checkpoint-every", "0.5"]
    proc = start([*cmd, "--out", str(out), "--http-port", str(port)], tmp_path / f"{name}.log")
    try:
        if kill_at is not None:
            url = f"http://127.0.0.1:{port}/api/status"
            wait_for(
                lambda: (get_json(url) or {}).get("steps", 0) >= kill_at,
                150,
                f"step {kill_at}",
                interval=0.05,
            )
            victim = pid_of(out, "forward")
            assert victim is not None
            os.kill(victim, signal.SIGKILL)
            wait_for(
                lambda: (p := pid_of(out, "forward")) is not None and p != victim,
                30,
                "the restarted learner",
            )
        assert proc.wait(timeout=240) == 0, (tmp_path / f"{name}.log").read_text()[-3000:]
    finally:
        kill_group(proc)
    return out


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_sigkill_of_the_forward_learner_loses_and_doubles_nothing(tmp_path):
    killed = up(tmp_path, "killed", kill_at=200)
    log = (tmp_path / "killed.log").read_text()
    assert "learner-forward exited with -9" in log and "restart #1" in log
    learner_log = (killed / "logs" / "learner-forward.log").read_text()
    assert "resumed from" in learner_log, learner_log[-2000:]

    report = subprocess.run(
        [SRRL, "inspect", str(killed), "--json"], capture_output=True, text=True, timeout=60
    )
    assert report.returncode == 0, report.stdout + report.stderr
    roles = json.loads(report.stdout)["roles"]
    summary = json.loads((killed / "summary.json").read_text())
    fwd = roles["forward"]
    assert fwd["missing"] == 0 and fwd["duplicates"] == 0
    assert fwd["executed"] == summary["forward_steps"]
    assert fwd["replay_rows"] == fwd["executed"] + fwd["bridges"]
    assert roles["reset"]["missing"] == 0 and roles["reset"]["duplicates"] == 0

    clean = up(tmp_path, "clean", kill_at=None)
    for role in ("forward", "reset"):
        a = json.loads((killed / f"learner-{role}.json").read_text())
        b = json.loads((clean / f"learner-{role}.json").read_text())
        assert a["replay_digest"] == b["replay_digest"], role
        assert a["weights_digest"] == b["weights_digest"], role
        assert a["updates"] == b["updates"], role


def actor_pid(out: Path, role: str) -> int | None:
    """Actors get no --out: found by the supervisor's endpoint (pinned per run), which they
    --connect to."""
    sup = [a for _, a in argvs() if b"services.supervisor" in a and str(out).encode() in a]
    if not sup:
        return None
    endpoint = sup[0][sup[0].index(b"--listen") + 1]
    for pid, argv in argvs():
        if b"services.actor" in argv and role.encode() in argv and endpoint in argv:
            return pid
    return None


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_sigkill_of_the_active_actor_holds_the_robot_until_it_is_back(tmp_path):
    """Realtime: the robot is held from the first unanswered request (within 2 control periods)
    until `srrl up` has restarted the actor; then the run goes on by itself to its end."""
    out, port = tmp_path / "run", free_port()
    cmd = [SRRL, "up", "--max-steps", "500", "--profile", "small", "--auto-ack"]
    cmd += ["--pacing", "realtime", "--out", str(out), "--http-port", str(port)]
    proc = start(cmd, tmp_path / "up.log")
    url = f"http://127.0.0.1:{port}/api/status"
    try:
        status = wait_for(
            lambda: (s := get_json(url)) and s.get("steps", 0) >= 150 and s["mode"] != "hold" and s,
            150,
            "step 150",
            interval=0.05,
        )
        role = status["mode"]
        victim = actor_pid(out, role)
        assert victim is not None
        os.kill(victim, signal.SIGKILL)
        assert proc.wait(timeout=200) == 0, (tmp_path / "up.log").read_text()[-3000:]
    finally:
        kill_group(proc)
    up_log = (tmp_path / "up.log").read_text()
    assert f"actor-{role}-r0 exited with -9" in up_log and "restart #1" in up_log
    sup = (out / "logs" / "supervisor-r0.log").read_text()
    assert f"holding the robot until actor-{role}-r0" in sup, sup[-3000:]
    assert "every process is back" in sup
    assert json.loads((out / "summary.json").read_text())["steps"] == 500


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_realtime_learner_sigkill_the_robot_goes_on_and_nothing_is_lost(tmp_path):
    """Realtime: the robot does not wait for the learner; its transitions wait in the outbox
    and the restarted learner is sent again, in order, what its checkpoint lacks."""
    out, port = tmp_path / "run", free_port()
    cmd = [SRRL, "up", "--max-steps", "700", "--profile", "small", "--auto-ack"]
    cmd += ["--pacing", "realtime", "--checkpoint-every", "1", "--out", str(out)]
    proc = start([*cmd, "--http-port", str(port)], tmp_path / "up.log")
    url = f"http://127.0.0.1:{port}/api/status"
    try:
        wait_for(lambda: (get_json(url) or {}).get("steps", 0) >= 200, 150, "step 200", 0.05)
        victim = pid_of(out, "forward")
        assert victim is not None
        os.kill(victim, signal.SIGKILL)
        assert proc.wait(timeout=200) == 0, (tmp_path / "up.log").read_text()[-3000:]
    finally:
        kill_group(proc)
    assert "learner-forward exited with -9" in (tmp_path / "up.log").read_text()
    sup = (out / "logs" / "supervisor-r0.log").read_text()
    assert "holding the robot" not in sup  # realtime: a learner outage does not stop the robot
    assert json.loads((out / "summary.json").read_text())["steps"] == 700
    report = subprocess.run(
        [SRRL, "inspect", str(out), "--json"], capture_output=True, text=True, timeout=60
    )
    assert report.returncode == 0, report.stdout + report.stderr
    fwd = json.loads(report.stdout)["roles"]["forward"]
    assert fwd["missing"] == 0 and fwd["duplicates"] == 0
    assert fwd["replay_rows"] == fwd["executed"] + fwd["bridges"]
