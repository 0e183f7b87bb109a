"""`srrl up` as a newcomer runs it (and goes on with `--resume`), and the two-host setup, with
real processes and Zenoh."""

from __future__ import annotations

import json
import os
import re
import subprocess
import time

import pytest

from .helpers import SRRL, free_port, get_json, kill_group, lines, start, stop

SERVICE_SCRIPTS = ("srrl-sim", "srrl-ros2", "srrl-actor", "srrl-learner", "srrl-supervisor")
SERVICES = {
    "sim-r0",
    "actor-forward-r0",
    "actor-reset-r0",
    "learner-forward",
    "learner-reset",
    "supervisor-r0",
}


@pytest.mark.timeout(360)
def test_srrl_up_demo_runs_learns_exits_cleanly_and_goes_on_with_resume(tmp_path):
    port, out = free_port(), tmp_path / "run"
    cmd = [SRRL, "up", "--max-steps", "300", "--profile", "small", "--auto-ack"]
    proc = start([*cmd, "--out", str(out), "--http-port", str(port)], tmp_path / "up.log")
    seen_alive, answers, versions, healthy = set(), 0, [], False
    try:
        while proc.poll() is None:
            status = get_json(f"http://127.0.0.1:{port}/api/status")
            if status is not None:
                answers += 1
                seen_alive |= {n for n, s in status["services"].items() if s["alive"]}
                versions.append(status["actors"].get("forward", {}).get("weights_version", 0))
                health = get_json(f"http://127.0.0.1:{port}/health")  # None while 503
                healthy = healthy or (health is not None and health["ok"])
            time.sleep(0.2)
        assert proc.wait(timeout=180) == 0, (tmp_path / "up.log").read_text()[-3000:]
    finally:
        kill_group(proc)
    assert answers > 0, "/api/status never answered during the run"
    assert seen_alive >= SERVICES, f"never seen alive: {SERVICES - seen_alive}"
    assert healthy, "/health never answered 200 while every service was alive"
    assert max(versions) > min(versions), "the forward actor's weights version never rose"
    for role in ("forward", "reset"):
        learner = json.loads((out / f"learner-{role}.json").read_text())
        assert learner["updates"] > 0, f"the {role} learner did not update"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 300
    for name in ("config.yaml", "metrics.jsonl", "trajectories.json"):
        assert (out / name).is_file()
    log = (tmp_path / "up.log").read_text()
    assert "all processes stopped" in log and "did not stop in time" not in log
    goes_on_with_resume(out, summary, tmp_path)


def goes_on_with_resume(out, before: dict, tmp_path) -> None:
    """`srrl up --resume`: the stopped run goes on from every process's checkpoint in its
    folder (the same flags, a larger --max-steps), nothing lost and nothing twice; what cannot
    go on is refused before anything starts (`srrl up`'s checks, here in this process)."""
    from shared import cli
    from shared.cli.up_options import checked

    flags = ["up", "--profile", "small", "--auto-ack", "--max-steps", "400", "--out", str(out)]
    refused = {
        "already holds a run": [],  # without --resume: never written into
        "was started with other run flags": ["--resume", "--seed", "3"],
        "already ran 300 steps": ["--resume", "--max-steps", "300"],
    }
    for why, extra in refused.items():
        with pytest.raises(ValueError, match=why):
            checked(cli.build_parser().parse_args([*flags, *extra]))
    cmd = [SRRL, *flags, "--resume", "--http-port", str(free_port())]
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=150)
    assert again.returncode == 0, again.stderr[-3000:]
    progress = [int(n) for n in re.findall(r"srrl\.up: step (\d+)", again.stderr)]
    assert progress and min(progress) >= 300, progress  # from where it resumes, not from 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 400 and summary["uncounted_steps"] == 0
    assert summary["hard_resets"] >= before["hard_resets"]
    assert summary["forward_steps"] + summary["reset_steps"] == 400
    steps = [r["step"] for r in lines(out / "metrics.jsonl", "counters")]
    assert steps == [100, 200, 300, 400]  # one run, continued
    log = (out / "logs" / "supervisor-r0.log").read_text()
    assert "resuming" in log and "from its checkpoint at step 300" in log
    check = subprocess.run([SRRL, "inspect", str(out)], capture_output=True, text=True, timeout=60)
    assert check.returncode == 0 and "nothing lost, nothing twice" in check.stdout, check.stdout


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_two_hosts_router_learner_side_robot_side(tmp_path):
    """A router, then the learning side and the robot side as separate commands; SIGTERM."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    run = ["--profile", "small", "--seed", "1"]
    procs = []
    try:
        router = start([SRRL, "router", "--listen", endpoint], tmp_path / "router.log")
        procs.append(router)
        learners = start(
            [
                SRRL,
                "up",
                "--side",
                "learner",
                "--connect",
                endpoint,
                *run,
                "--out",
                str(tmp_path / "learning"),
            ],
            tmp_path / "learner.log",
        )
        procs.append(learners)
        port = free_port()
        robot_cmd = [
            SRRL,
            "up",
            "--side",
            "robot",
            "--connect",
            endpoint,
            *run,
            "--auto-ack",
            "--max-steps",
            "100000",
            "--out",
            str(tmp_path / "robot"),
            "--http-port",
            str(port),
        ]
        robot = start(robot_cmd, tmp_path / "robot.log")
        procs.append(robot)
        status = f"http://127.0.0.1:{port}/api/status"
        deadline = time.monotonic() + 150

        def forward_updates() -> int:
            return (get_json(status) or {}).get("learner", {}).get("forward", {}).get("updates", 0)

        while forward_updates() < 20:  # the run trains across the two "hosts"
            assert robot.poll() is None, (tmp_path / "robot.log").read_text()[-3000:]
            assert time.monotonic() < deadline, "the two-host run did not train"
            time.sleep(0.3)
        assert learners.poll() is None, (tmp_path / "learner.log").read_text()[-2000:]
        for side in (robot, learners, router):  # SIGTERM stops each cleanly, within 10 s
            t0 = time.monotonic()
            assert stop(side, timeout=10) == 0
            assert time.monotonic() - t0 < 10
    finally:
        for p in procs:
            kill_group(p)
    trained = json.loads((tmp_path / "learning" / "learner-forward.json").read_text())
    assert trained["updates"] > 0 and trained["replay_size"] > 0
    assert json.loads((tmp_path / "robot" / "summary.json").read_text())["steps"] > 0


@pytest.mark.timeout(60)
def test_up_refuses_a_half_setup_with_a_clear_message(tmp_path):
    res = subprocess.run(
        [SRRL, "up", "--side", "robot"], capture_output=True, text=True, timeout=30
    )
    assert res.returncode == 2
    assert "--listen" in res.stderr and "--connect" in res.stderr


@pytest.mark.timeout(60)
def test_every_service_has_help():
    commands = {name: [SRRL + name[4:], "--help"] for name in SERVICE_SCRIPTS}
    commands |= {sub: [SRRL, sub, "--help"] for sub in ("up", "router")}
    running = {  # at once: each is an interpreter start-up, nothing more
        name: subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        for name, cmd in commands.items()
    }
    for name, proc in running.items():
        out, _ = proc.communicate(timeout=50)
        want = "--robot" if name in SERVICE_SCRIPTS else "--listen"
        assert proc.returncode == 0 and want in out, (name, out[-1000:])


def run_until(proc, port: int, steps: int, log) -> None:
    """Wait (≤ 120 s) until the run at `port` has executed `steps` steps; fail if it ended."""
    url, deadline = f"http://127.0.0.1:{port}/api/status", time.monotonic() + 120
    while (get_json(url) or {}).get("steps", 0) < steps:
        assert proc.poll() is None and time.monotonic() < deadline, log.read_text()[-2000:]
        time.sleep(0.2)


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_sigterm_in_realtime_loses_no_transition(tmp_path):
    """Stopped mid-run, the last step's transitions (published only at the next command) still
    reach the learners before they stop: `srrl inspect` finds nothing missing."""
    port, out = free_port(), tmp_path / "run"
    cmd = [SRRL, "up", "--max-steps", "100000", "--profile", "small", "--auto-ack"]
    cmd += ["--pacing", "realtime", "--out", str(out), "--http-port", str(port)]
    proc = start(cmd, tmp_path / "up.log")
    try:
        run_until(proc, port, 100, tmp_path / "up.log")
        assert stop(proc, timeout=10.0) == 0, (tmp_path / "up.log").read_text()[-2000:]
    finally:
        kill_group(proc)
    check = subprocess.run([SRRL, "inspect", str(out), "--json"], capture_output=True, text=True)
    report = json.loads(check.stdout)
    assert check.returncode == 0, check.stdout
    assert report["roles"]["forward"]["executed"] >= 100
    for role in report["roles"].values():
        assert role["missing"] == 0 and role["duplicates"] == 0, report


@pytest.mark.timeout(120)
def test_without_auto_ack_a_token_is_required(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "SRRL_OPERATOR_TOKEN"}
    res = subprocess.run(
        [SRRL, "up", "--profile", "small", "--max-steps", "10"],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 2 and "SRRL_OPERATOR_TOKEN" in res.stderr
    sup = SRRL + "-supervisor"
    res = subprocess.run(
        [sup, "--max-steps", "10", "--out", str(tmp_path / "x")],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert (
        res.returncode == 2 and "SRRL_OPERATOR_TOKEN" in res.stderr and "--token-file" in res.stderr
    )
    assert not (tmp_path / "x").exists()


@pytest.mark.timeout(60)
def test_up_refuses_what_it_can_check_before_starting_anything(tmp_path):
    """A short operator token, a bad --set key: refused at once, in one line, nothing started."""
    env = {**os.environ, "SRRL_OPERATOR_TOKEN": "short"}
    cases = [
        ([SRRL, "up", "--profile", "small", "--max-steps", "10"], env, "too short"),
        ([SRRL, "up", "--auto-ack", "--set", "bogus=1"], os.environ, "--set bogus: unknown"),
    ]  # (the other checks before a process starts: tests/unit/test_up_checks.py)
    for cmd, environ, why in cases:
        out = tmp_path / why.split()[0].strip("-")
        t0 = time.monotonic()
        res = subprocess.run(
            [*cmd, "--out", str(out)], env=environ, capture_output=True, text=True, timeout=30
        )
        assert res.returncode == 2 and why in res.stderr, res.stderr
        assert "started" not in res.stderr and not out.exists()
        assert time.monotonic() - t0 < 15


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_a_child_that_refuses_to_start_is_named_with_its_reason(tmp_path):
    """A learner whose checkpoint is garbage exits 2; `srrl up` says why (its log's error line)
    and exits non-zero, instead of only "exited with 2"."""
    out = tmp_path / "run"
    (out / "checkpoints").mkdir(parents=True)
    (out / "checkpoints" / "learner-forward.ckpt").write_bytes(b"not a checkpoint")
    cmd = [SRRL, "up", "--profile", "small", "--max-steps", "50", "--auto-ack"]
    res = subprocess.run(
        [*cmd, "--out", str(out), "--http-port", str(free_port())],
        capture_output=True,
        text=True,
        timeout=100,
    )
    assert res.returncode != 0
    assert "learner-forward refused to start" in res.stderr, res.stderr[-2000:]
    assert "learner-forward| " in res.stderr and "not a readable checkpoint" in res.stderr
