"""Faults injected into a real `srrl up`: a learner killed with SIGKILL mid-run is restarted by
`srrl up`, resumes from its checkpoint and is caught up from the supervisor's outbox: over the
whole run nothing is lost and nothing stored twice (`srrl inspect`), and in lockstep its replay
and weights end exactly as in the same run without the kill; in realtime a killed learner does
not stop the robot and a killed actor holds it until it is back."""

from __future__ import annotations

import json
import os
import signal
import subprocess
from pathlib import Path

import pytest

from shared.srrl.digest import replay_digest, weights_digest
from shared.storage import checkpoint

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


def up(tmp_path: Path, name: str, kill_at: int) -> Path:
    out, port = tmp_path / name, free_port()
    cmd = [SRRL, "up", "--max-steps", str(STEPS), *RUN, "--checkpoint-every", "0.5"]
    proc = start([*cmd, "--out", str(out), "--http-port", str(port)], tmp_path / f"{name}.log")
    try:
        url = f"http://127.0.0.1:{port}/api/status"
        ckpt = out / "checkpoints" / "learner-forward.ckpt"  # to restart from, on any machine
        wait_for(
            lambda: ckpt.is_file() and (get_json(url) or {}).get("steps", 0) >= kill_at,
            150,
            f"a checkpoint and step {kill_at}",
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

    # The same run without the kill, in one process (test_lockstep.py: the services reproduce
    # it exactly): the restarted learner's replay and weights end as they would have.
    clean = tmp_path / "clean"
    train = [SRRL, "train", "--framework", "srrl", "--steps", str(STEPS), "--out", str(clean)]
    train += [f for f in RUN if f not in ("--auto-ack", "--pacing", "lockstep")]
    done = subprocess.run(train, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr[-3000:]
    state = checkpoint.load(clean / "checkpoints" / "latest.pt", checkpoint.TRAINER)["trainer"]
    for role in ("forward", "reset"):
        a = json.loads((killed / f"learner-{role}.json").read_text())
        assert a["replay_digest"] == replay_digest(state["buffers"][role]), role
        assert a["weights_digest"] == weights_digest(state["agents"][role]["nets"]), role
        assert a["updates"] == state["agents"][role]["updates"], role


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
def test_realtime_a_killed_learner_does_not_stop_the_robot_a_killed_actor_holds_it(tmp_path):
    """Realtime, one run, two SIGKILLs. The forward learner: the robot does not wait for it; its
    transitions wait in the outbox and the restarted learner is sent again, in order, what its
    checkpoint lacks. Then the active actor: the robot is held from the first unanswered
    request (within 2 control periods) until `srrl up` has restarted it, and the run goes on by
    itself to its end. Nothing is lost or stored twice over the whole run."""
    out, port, steps = tmp_path / "run", free_port(), 700
    cmd = [SRRL, "up", "--max-steps", str(steps), "--profile", "small", "--auto-ack"]
    cmd += ["--pacing", "realtime", "--checkpoint-every", "1", "--out", str(out)]
    proc = start([*cmd, "--http-port", str(port)], tmp_path / "up.log")
    url = f"http://127.0.0.1:{port}/api/status"
    try:
        wait_for(lambda: (get_json(url) or {}).get("steps", 0) >= 200, 150, "step 200", 0.05)
        victim = pid_of(out, "forward")
        assert victim is not None
        os.kill(victim, signal.SIGKILL)
        wait_for(lambda: pid_of(out, "forward") not in (None, victim), 30, "its restart")
        status = wait_for(
            lambda: (s := get_json(url)) and s.get("steps", 0) >= 400 and s["mode"] != "hold" and s,
            150,
            "step 400",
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
    assert "learner-forward exited with -9" in up_log
    assert f"actor-{role}-r0 exited with -9" in up_log and "restart #1" in up_log
    sup = (out / "logs" / "supervisor-r0.log").read_text()
    holds = [line for line in sup.splitlines() if "holding the robot until" in line]
    assert holds and all(f"actor-{role}-r0" in line for line in holds), holds  # no learner
    assert "every process is back" in sup
    assert json.loads((out / "summary.json").read_text())["steps"] == steps
    report = subprocess.run(
        [SRRL, "inspect", str(out), "--json"], capture_output=True, text=True, timeout=60
    )
    assert report.returncode == 0, report.stdout + report.stderr
    fwd = json.loads(report.stdout)["roles"]["forward"]
    assert fwd["missing"] == 0 and fwd["duplicates"] == 0
    assert fwd["replay_rows"] == fwd["executed"] + fwd["bridges"]
