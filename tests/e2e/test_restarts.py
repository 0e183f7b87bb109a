"""The supervisor, then the sim, then the Zenoh router killed with SIGKILL mid-run (issue 9), every
process a client of that router: `srrl up` restarts each, everything reconnects and goes on; the
supervisor resumes from its checkpoint, a hard reset pending before its kill is still pending
after it and still needs the operator's token, and over the whole run nothing is lost and
nothing stored twice (`srrl inspect`)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
import urllib.error
import urllib.request

import pytest

from .helpers import SRRL, free_port, get_json, kill_group, start, wait_for
from .test_faults import argvs

TOKEN = "a-test-token-of-the-operator"
STEPS = 400  # --framework external: a hard reset at the end of every 100-step forward episode


def child_pid(router: str, module: str) -> int | None:
    """The pid of `services.<module>` (or of the router) of the run whose router listens on
    `router` (every child is its client: --connect ROUTER)."""
    for pid, argv in argvs():
        if module == "router" and b"router" in argv and router.encode() in argv:
            return pid
        if f"services.{module}".encode() in argv and router.encode() in argv:
            return pid
    return None


def post(url: str, token: str | None = None) -> int:
    headers = {} if token is None else {"Authorization": f"Bearer {token}"}
    try:
        with urllib.request.urlopen(urllib.request.Request(url, method="POST", headers=headers)):
            return 200
    except urllib.error.HTTPError as err:
        return err.code


def kill_and_wait_back(router: str, module: str) -> int:
    victim = child_pid(router, module)
    assert victim is not None
    os.kill(victim, signal.SIGKILL)
    wait_for(lambda: child_pid(router, module) not in (None, victim), 60, f"a new {module}")
    return victim


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_supervisor_and_sim_sigkill_nothing_lost_pending_reset_kept(tmp_path):
    out, port, router = tmp_path / "run", free_port(), f"tcp/127.0.0.1:{free_port()}"
    base = f"http://127.0.0.1:{port}"
    cmd = [SRRL, "up", "--max-steps", str(STEPS), "--profile", "small", "--seed", "3"]
    cmd += ["--framework", "external", "--pacing", "lockstep", "--out", str(out)]
    cmd += ["--http-port", str(port), "--checkpoint-every", "0.5", "--listen", router]
    os.environ["SRRL_OPERATOR_TOKEN"] = TOKEN  # inherited by `srrl up` and its children
    proc = start(cmd, tmp_path / "up.log")
    try:
        status = lambda: get_json(f"{base}/api/status") or {}  # noqa: E731
        first = wait_for(lambda: status().get("pending_hard_resets"), 200, "a hard reset")[0]
        kill_and_wait_back(router, "supervisor")
        # The restarted supervisor rebuilt its queue from the audit log: the same id, pending.
        back = wait_for(lambda: status().get("pending_hard_resets"), 90, "the page back")
        assert [h["id"] for h in back] == [first["id"]]
        assert post(f"{base}/api/hard-resets/{first['id']}/ack") == 401  # no token: refused
        assert post(f"{base}/api/hard-resets/{first['id']}/ack", "wrong-token-0123456789") == 403
        assert status()["mode"] in ("hold", "held")  # the robot stays held
        acked, kills = set(), []
        while proc.poll() is None:
            steps = status().get("steps", 0)
            for h in status().get("pending_hard_resets") or []:
                if h["id"] not in acked and h["step"] < STEPS:
                    assert post(f"{base}/api/hard-resets/{h['id']}/ack", TOKEN) == 200
                    acked.add(h["id"])
            if steps >= 150 and not kills:  # between two of its checkpoints
                kills.append(kill_and_wait_back(router, "supervisor"))
            elif steps >= 250 and len(kills) == 1:
                kills.append(kill_and_wait_back(router, "sim"))
            elif steps >= 330 and len(kills) == 2:
                kills.append(kill_and_wait_back(router, "router"))
            time.sleep(0.3)  # a poll, not a wait for readiness
        assert proc.wait(timeout=240) == 0, (tmp_path / "up.log").read_text()[-3000:]
    finally:
        os.environ.pop("SRRL_OPERATOR_TOKEN", None)
        kill_group(proc)
    assert len(kills) == 3
    up_log = (tmp_path / "up.log").read_text()
    assert up_log.count("supervisor-r0 exited with -9") == 2 and "sim-r0 exited with -9" in up_log
    assert "router exited with -9" in up_log
    sup = (out / "logs" / "supervisor-r0.log").read_text()
    assert sup.count("resuming") == 2 and "pending hard resets: " + first["id"] in sup
    assert "the robot's driver needs a new start" in sup
    audit = [json.loads(line) for line in (out / "audit.jsonl").read_text().splitlines()]
    first_acks = [e for e in audit if e["event"] == "hard_reset_acked" and e["id"] == first["id"]]
    assert len(first_acks) == 1 and first_acks[0]["by"] == "operator"
    # Every hard reset counted was asked for; one at the last step is not waited for (pending).
    requested = {e["id"]: e["step"] for e in audit if e["event"] == "hard_reset_requested"}
    done = {e["id"] for e in audit if e["event"] == "hard_reset_acked"}
    left = [i for i in requested if i not in done]
    assert all(requested[i] == STEPS for i in left), left

    report = subprocess.run(
        [SRRL, "inspect", str(out), "--json"], capture_output=True, text=True, timeout=60
    )
    assert report.returncode == 0, report.stdout + report.stderr
    forward = json.loads(report.stdout)["roles"]["forward"]
    assert forward["missing"] == 0 and forward["duplicates"] == 0
    assert forward["replay_rows"] == forward["executed"] + forward["bridges"] >= STEPS
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == STEPS and summary["robot_steps"] == forward["executed"]
    assert summary["uncounted_steps"] == forward["executed"] - STEPS  # the second kill's
    assert summary["hard_resets"] == len(requested) and summary["hard_resets_pending"] == len(left)
