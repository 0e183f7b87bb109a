"""A fleet as a user runs it: `srrl up --robots 3`, each robot its own sim and supervisor, one
learner and one actor per role, one operator page.

Lockstep: the run exits 0, every robot stepped, both replays hold rows of all three, `srrl
inspect` finds nothing missing or doubled per robot, and a second run with the same seed gives
the same `episode`, `counters` and `hard_reset` lines per robot. Realtime: a hard reset pending
on one robot holds that robot only, an ack with another robot's path is refused, the fleet page
in Chromium (desktop and phone width) shows every robot and the pending reset with its robot's
id, and SIGKILL of one robot's supervisor or simulator leaves the others stepping until it is
back and goes on.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import httpx
import pytest

from .helpers import SRRL, chromium, free_port, get_json, kill_group, lines, start, stop, wait_for
from .test_operator_page import TOKEN, shots_dir

ROBOTS = ("r0", "r1", "r2")
COMPARED = ("episode", "counters", "hard_reset")


def record(run: Path, robot: str) -> list[dict]:
    out = []
    for row in lines(run / "robots" / robot / "metrics.jsonl", *COMPARED):
        row.pop("waited_s", None)  # (auto-ack: ~0, but a wall time)
        out.append(row)
    return out


@pytest.mark.slow
@pytest.mark.timeout(420)
def test_a_lockstep_fleet_loses_nothing_and_a_seeded_run_repeats_exactly(tmp_path):
    runs = []
    for k in range(2):
        run = tmp_path / f"run{k}"
        cmd = [SRRL, "up", "--robots", "3", "--profile", "small", "--auto-ack", "--seed", "3"]
        cmd += ["--max-steps", "120", "--out", str(run), "--http-port", "0"]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
        runs.append(run)
    run = runs[0]
    for robot in ROBOTS:
        summary = json.loads((run / "robots" / robot / "summary.json").read_text())
        assert summary["steps"] == 120, robot
    for role in ("forward", "reset"):
        held = json.loads((run / f"learner-{role}.json").read_text())["last_seq"]
        assert sorted(held) == list(ROBOTS) and all(held.values()), (role, held)
    inspect = subprocess.run([SRRL, "inspect", str(run), "--json"], capture_output=True, text=True)
    assert inspect.returncode == 0, inspect.stdout
    report = json.loads(inspect.stdout)
    for robot in ROBOTS:
        for role, r in report["robots"][robot].items():
            assert r["missing"] == 0 and r["duplicates"] == 0 and r["executed"] > 0, (robot, role)
    # one robot's folder: that robot, against the fleet's learners (it said all were missing)
    one = subprocess.run([SRRL, "inspect", str(run / "robots" / "r1"), "--json"],
                         capture_output=True, text=True)  # fmt: skip
    assert one.returncode == 0, one.stdout
    assert json.loads(one.stdout)["robot"] == "r1"
    assert json.loads(one.stdout)["roles"] == report["robots"]["r1"]
    for robot in ROBOTS:
        first, second = record(runs[0], robot), record(runs[1], robot)
        assert first and first == second, robot
    # `srrl eval` of the fleet: its learners' checkpoints load with a robot's config (the
    # evaluator's own loader, in this process; the evaluator's run is test_ros2.py's)
    from services.evaluator.episodes import load_policies
    from shared.cli.robot_eval import check_run_folder
    from shared.rl.envs import make_env, space_dims

    obs_dim, act_dim, _ = space_dims(make_env("srrl/ChargingBay-v0", {}))
    for where in (run, run / "robots" / "r1"):
        check_run_folder(where)
        policies = load_policies(where, obs_dim, act_dim)
        assert policies.forward is not None and policies.reset is not None
        assert policies.forward.updates > 0  # the trained agent, not a fresh one


@pytest.mark.slow
@pytest.mark.timeout(360)
def test_a_lockstep_fleet_goes_on_to_its_end_after_its_learner_is_sigkilled(tmp_path):
    """Two robots share a learner per role, in lockstep. SIGKILLed mid-run, the forward learner
    restarts from its checkpoint, and each supervisor sends it again what it lacks of its own
    robot's (up to what the learner had asked for): the run goes on to its end. Without that
    the fleet hung for good, each supervisor waiting for an answer to a step the restarted
    learner had never been sent. Nothing is lost or stored twice."""
    run, port = tmp_path / "run", free_port()
    cmd = [SRRL, "up", "--robots", "2", "--profile", "small", "--auto-ack", "--seed", "3"]
    cmd += ["--max-steps", "300", "--checkpoint-every", "1", "--out", str(run)]
    proc = start([*cmd, "--http-port", str(port)], tmp_path / "up.log")
    url, ckpt = f"http://127.0.0.1:{port}", run / "checkpoints" / "learner-forward.ckpt"
    try:
        # a checkpoint to restart from: on a fast machine 200 steps come before the first one
        wait_for(lambda: ckpt.is_file() and len(s := robot_steps(url)) == 2
                 and min(s.values()) > 200, 180, "a checkpoint and 200 steps on each robot",
                 0.05)  # fmt: skip
        kill(run, "learner-forward")
        rc = proc.wait(timeout=180)
    finally:
        kill_group(proc)
    log = (tmp_path / "up.log").read_text()
    assert rc == 0, log[-3000:]
    assert "learner-forward exited with -9" in log
    assert "resumed from" in (run / "logs" / "learner-forward.log").read_text()
    report = subprocess.run([SRRL, "inspect", str(run), "--json"], capture_output=True, text=True)
    assert report.returncode == 0, report.stdout
    for robot in ("r0", "r1"):
        assert json.loads((run / "robots" / robot / "summary.json").read_text())["steps"] == 300
        for role, r in json.loads(report.stdout)["robots"][robot].items():
            assert r["missing"] == 0 and r["duplicates"] == 0 and r["executed"] > 0, (robot, role)


def status(url: str) -> dict:
    return get_json(f"{url}/api/status") or {}


def robot_steps(url: str) -> dict[str, int]:
    return {r: s["steps"] for r, s in (status(url).get("robots") or {}).items()}


def ack_all(url: str) -> None:
    for hr in status(url).get("pending_hard_resets") or []:
        path = f"{url}/api/robots/{hr['robot']}/hard-resets/{hr['id']}/ack"
        httpx.post(path, headers={"Authorization": f"Bearer {TOKEN}"})


def kill(run: Path, service: str) -> int:
    """SIGKILL the child `service` (sim-r2, supervisor-r1) of the `srrl up` writing to `run`."""
    kind, robot = service.rsplit("-", 1)
    for proc in Path("/proc").iterdir():
        try:
            argv = (proc / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        words = [a.decode(errors="replace") for a in argv]
        if f"services.{kind}" in words and robot in words and any(str(run) in w for w in words):
            os.kill(int(proc.name), signal.SIGKILL)
            return int(proc.name)
    raise AssertionError(f"no process {service} of {run}")


def others_step(url: str, but: str, seconds: float = 3.0, acks: bool = True) -> set[str]:
    """The robots other than `but` that stepped within `seconds` (acking their hard resets)."""
    before, deadline = robot_steps(url), time.monotonic() + seconds
    while time.monotonic() < deadline:
        if acks:
            for hr in status(url).get("pending_hard_resets") or []:
                if hr["robot"] != but:
                    path = f"{url}/api/hard-resets/{hr['id']}/ack"
                    httpx.post(path, headers={"Authorization": f"Bearer {TOKEN}"})
        time.sleep(0.2)
    after = robot_steps(url)
    return {r for r in after if r != but and after[r] > before.get(r, 0)}


@pytest.mark.slow
@pytest.mark.timeout(480)
def test_a_realtime_fleet_one_robot_held_or_killed_never_stops_the_others(tmp_path):
    from playwright.sync_api import expect, sync_playwright

    port, shots = free_port(), shots_dir(tmp_path)
    url = f"http://127.0.0.1:{port}"
    cmd = [SRRL, "up", "--robots", "3", "--pacing", "realtime", "--profile", "small"]
    cmd += ["--max-steps", "100000", "--out", str(tmp_path / "run"), "--http-port", str(port)]
    os.environ["SRRL_OPERATOR_TOKEN"] = TOKEN
    try:
        proc = start(cmd, tmp_path / "up.log")
    finally:
        del os.environ["SRRL_OPERATOR_TOKEN"]
    try:
        wait_for(lambda: len(robot_steps(url)) == 3, 120, "the fleet page with three robots")
        wait_for(lambda: all(robot_steps(url).values()), 120, "every robot to step")
        # --- a hard reset pending on one robot holds that robot only ----------------------------
        hr = wait_for(lambda: (status(url).get("pending_hard_resets") or [None])[0], 180, "a reset")
        held, at = hr["robot"], robot_steps(url)[hr["robot"]]
        assert others_step(url, held), "a pending hard reset of one robot held the others"
        assert robot_steps(url)[held] == at and status(url)["robots"][held]["pending_hard_resets"]
        other = next(r for r in ROBOTS if r != held)
        auth = {"Authorization": f"Bearer {TOKEN}"}
        refused = httpx.post(f"{url}/api/robots/{other}/hard-resets/{hr['id']}/ack", headers=auth)
        assert refused.status_code == 409 and robot_steps(url)[held] == at
        assert httpx.post(f"{url}/api/hard-resets/{hr['id']}/ack").status_code == 401
        # --- the page: every robot, the pending reset with its robot's id ----------------------
        with sync_playwright() as pw:
            browser = chromium(pw)
            for name, size in (("desktop", (1280, 900)), ("phone", (390, 844))):
                page = browser.new_page(viewport={"width": size[0], "height": size[1]})
                page.goto(url)
                expect(page.locator("#conn")).to_contain_text("live", timeout=30_000)
                for robot in ROBOTS:
                    expect(page.locator(f"#robot-{robot}")).to_be_visible(timeout=10_000)
                pend = page.locator(f"#pending li[data-robot='{held}'] .pending-robot")
                expect(pend).to_have_text(held, timeout=10_000)
                expect(page.locator(f"button[data-id='{hr['id']}']")).to_be_visible()
                width = page.evaluate("document.documentElement.scrollWidth")
                assert width <= size[0], f"{name}: the page is {width} px wide"
                page.screenshot(path=str(shots / f"fleet-{name}.png"), full_page=True)
            page.fill("#token", TOKEN)
            page.click(f"button[data-id='{hr['id']}']")
            wait_for(lambda: robot_steps(url)[held] > at, 30, f"{held} to move after its ack")
            # --- Stop for one robot holds that robot only; Resume (with the token) frees it
            page.click("#robot-r0 .small-stop")
            wait_for(lambda: status(url)["robots"]["r0"]["stopped"], 10, "r0 to be stopped")
            frozen = robot_steps(url)["r0"]
            assert others_step(url, "r0"), "Stop of r0 held the others"
            assert robot_steps(url)["r0"] <= frozen + 1
            expect(page.locator("#robot-r0 .resume")).to_be_visible(timeout=10_000)
            page.click("#robot-r0 .resume")

            def r0_goes_on() -> bool:  # (a hard reset requested as Stop came: 409 until acked)
                ack_all(url)
                if status(url)["robots"]["r0"]["stopped"]:
                    httpx.post(f"{url}/api/robots/r0/resume", headers=auth)
                return robot_steps(url)["r0"] > frozen + 2

            wait_for(r0_goes_on, 60, "r0 to go on after Resume", 0.5)
            browser.close()
        # --- SIGKILL of one robot's supervisor, then of another's simulator --------------------
        for service in ("supervisor-r1", "sim-r2"):
            victim = service.rsplit("-", 1)[1]
            before = robot_steps(url)[victim]
            kill(tmp_path / "run", service)
            assert others_step(url, victim, 4.0), f"the others stopped when {service} was killed"
            wait_for(
                lambda v=victim, b=before: (ack_all(url), robot_steps(url).get(v, 0) > b + 5)[1],
                120,
                f"{victim} to go on after {service} was killed",
            )
        assert stop(proc, timeout=30) == 0
    finally:
        kill_group(proc)
    log = (tmp_path / "up.log").read_text()
    assert "supervisor-r1 exited" in log and "sim-r2 exited" in log
