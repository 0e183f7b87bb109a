"""A ROS 2 robot (the fake rmw_zenoh robot of tests/fake_ros2.py, our simulator's world behind
it) trained with `srrl up --robot-driver ros2 --site FILE`, as a lab would: the operator moves
the robot at each hard reset (here: a teleport) and acknowledges it with a token; and the
driver's safety layers seen from the base: a missing topic, a stale scan and garbage CDR end in
zero commands, an outage and a pose that jumps in a new start, a SIGKILLed driver leaves the
base to its own timeout, and the driver `srrl up` restarts sends only zeros until the
supervisor's `start`."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import time
from pathlib import Path

import httpx
import pytest

from .helpers import SRRL, chromium, free_port, get_json, kill_group, start, stop, wait_for
from .ros2_robot import TOKEN, FakeRobot, only_zeros


def up(tmp: Path, site: Path, port: int, steps: int) -> object:
    cmd = [SRRL, "up", "--robot-driver", "ros2", "--site", str(site), "--pacing", "realtime"]
    cmd += ["--profile", "small", "--max-steps", str(steps), "--out", str(tmp / "run")]
    cmd += ["--set", "forward.utd=1", "--set", "reset.utd=1"]  # learners that leave CPU to CI
    os.environ["SRRL_OPERATOR_TOKEN"] = TOKEN
    try:
        return start([*cmd, "--http-port", str(port)], tmp / "up.log")
    finally:
        del os.environ["SRRL_OPERATOR_TOKEN"]


def status(port: int) -> dict:
    return get_json(f"http://127.0.0.1:{port}/api/status") or {}


def ack_pending(port: int, fake: FakeRobot) -> int:
    """The operator: each pending hard reset, the robot moved into ρ0 (a teleport), then acked."""
    n = 0
    for hr in status(port).get("pending_hard_resets") or []:
        fake.set(teleport=list(fake.env.sample_start_pose(fake.rng)))
        r = httpx.post(f"http://127.0.0.1:{port}/api/hard-resets/{hr['id']}/ack",
                       headers={"Authorization": f"Bearer {TOKEN}"})  # fmt: skip
        assert r.status_code == 200, r.text
        n += 1
    return n


def driving(fake: FakeRobot, port: int, what: str) -> None:
    """Until the base gets non-zero commands (the operator acks what is pending meanwhile)."""

    def moving() -> bool:
        ack_pending(port, fake)
        return any(c[1] != 0.0 for c in fake.commands_after(time.time() - 1))

    wait_for(moving, 90, what)


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_srrl_up_trains_a_ros2_robot_safely_and_srrl_eval_reports_it(tmp_path):
    """One run, as a lab's first week: the robot's nodes not up yet (the driver waits for
    its graph, sending nothing), a missing /scan (only zeros), training with the operator
    resetting the robot, a stale scan and garbage CDR (zeros), a SIGKILLed driver (the base's own
    timeout; the restarted driver sends zeros until start), then `srrl eval` on the robot and in
    simulation."""
    fake = FakeRobot(tmp_path, control={"scan": "off", "graph": "off"})  # no /scan, no graph
    port, stale_s, margin = free_port(), 0.25, 0.15
    proc = up(tmp_path, fake.site, port, 100_000)
    acked = 0
    try:
        # --- the robot's router is up, its nodes are not: the driver waits, sends nothing -----
        log = tmp_path / "run" / "logs" / "ros2-r0.log"
        wait_for(lambda: log.exists() and "waiting for the robot's graph" in log.read_text(), 90,
                 "the driver waiting for the robot's graph")  # fmt: skip
        time.sleep(3.0)  # (the supervisor, which sees the driver's heartbeat, waits with it)
        assert fake.stats().get("received", 0) == 0 and status(port).get("steps", 0) == 0
        assert "exited" not in (tmp_path / "up.log").read_text()  # no process gave up meanwhile
        fake.set(graph="on")
        # --- a missing topic: the driver runs and publishes; the base gets zeros only ---------
        wait_for(lambda: len(fake.stats().get("commands", [])) > 40, 90, "the driver's commands")
        assert only_zeros(fake.stats()["commands"]) and status(port).get("steps", 0) == 0
        fake.set(scan="ok")

        # --- training: the learners update, the operator resets the robot -------------------
        def trained() -> bool:
            s = status(port)
            learners = s.get("learner") or {}
            updated = all(learners.get(r, {}).get("updates", 0) > 0 for r in ("forward", "reset"))
            return acked >= 1 and s.get("steps", 0) >= 300 and updated

        deadline = time.monotonic() + 150
        while time.monotonic() < deadline and not trained():
            acked += ack_pending(port, fake)
            time.sleep(0.2)
        s = status(port)
        assert trained(), (acked, s.get("steps"), s.get("learner"))
        assert s["sim"]["ros2"] == 1 and s["sim"]["scan_hz"] > 15, sorted(s["sim"].items())
        assert s["sim"]["refused"] == 0, s["sim"]
        page_shows_the_driver(port)
        f = fake.stats()
        assert f["dropped_no_attachment"] == 0 and f["undecodable"] == 0, f
        # --- a stale scan, then CDR that does not decode: zeros at the control rate ---------
        for fault in ("off", "garbage"):
            driving(fake, port, "the base driving")
            at = fake.set(scan=fault)
            time.sleep(1.2)
            after = fake.commands_after(at + stale_s + margin)
            assert len(after) > 12 and only_zeros(after), (fault, after[:5])
            fake.set(scan="ok")
        assert status(port)["sim"]["refused"] > 0  # the garbage: counted, not a crash
        # --- an outage (no scan for 2 s > safety.outage_s): a new start before moving again ----
        driving(fake, port, "the base driving before the outage")
        starts, outages = (log.read_text().count(x) for x in ("the robot may move", "outage"))
        fake.set(scan="off")
        wait_for(lambda: log.read_text().count("outage") > outages, 10, "the driver's outage")
        time.sleep(0.8)
        fake.set(scan="ok")
        driving(fake, port, "the base driving after the outage")
        assert log.read_text().count("the robot may move") == starts + 1  # started anew
        sup = (tmp_path / "run" / "logs" / "supervisor-r0.log").read_text()
        assert "needs a new start" in sup
        # --- the pose jumps 0.5 m while driving (relocalised): a new start, as the outage ----
        starts = log.read_text().count("the robot may move")
        restarts = sup.count("driver needs a new start")  # (its start again, once each)
        for _ in range(3):  # (a hard reset may begin meanwhile: held, a jump is the human's)
            driving(fake, port, "the base driving before the jump")
            fake.set(shift=0.5)
            with contextlib.suppress(AssertionError):
                wait_for(lambda: "pose jumped" in log.read_text(), 3, "the driver's jump")
                break
        assert "pose jumped" in log.read_text()
        wait_for(lambda: log.read_text().count("the robot may move") == starts + 1, 15,
                 "the supervisor's new start after the jump")  # fmt: skip
        driving(fake, port, "the base driving after the jump")
        sup = (tmp_path / "run" / "logs" / "supervisor-r0.log").read_text()
        assert sup.count("driver needs a new start") == restarts + 1
        assert status(port)["sim"]["pose_jumps"] == 1
        # --- the base's node gone mid-run (its cmd_vel subscription): nobody hears, zeros ----
        fake.set(graph="off")
        wait_for(lambda: "subscription of /cmd_vel is gone" in log.read_text(), 10, "gone seen")
        fake.set(graph="on")
        wait_for(lambda: "subscription of /cmd_vel is back" in log.read_text(), 10, "back seen")
        driving(fake, port, "the base driving with its node back")
        # --- SIGKILL the driver: the base stops on its own timeout --------------------------
        driving(fake, port, "the base driving again")
        old_gid, timeouts = fake.stats()["commands"][-1][3], fake.stats()["timeouts"]
        os.kill(status(port)["services"]["sim-r0"]["pid"], signal.SIGKILL)
        killed = time.time()
        wait_for(lambda: fake.stats()["timeouts"] > timeouts, 5, "the base's own timeout")
        # --- the restarted driver: zeros until the supervisor's start, then driving ---------
        new = lambda: [c for c in fake.commands_after(killed) if c[3] != old_gid]  # noqa: E731
        wait_for(lambda: ack_pending(port, fake) >= 0 and any(c[1] != 0.0 for c in new()), 120,
                 "the restarted driver driving")  # fmt: skip
        first = new()
        moving = next(i for i, c in enumerate(first) if c[1] != 0.0)
        assert moving >= 1 and only_zeros(first[:moving]), first[: moving + 1]
        starts = log.read_text().count("the robot may move")
        assert starts >= 2  # a start before each driver's first move
        assert stop(proc) == 0
    finally:
        kill_group(proc)
        stop(fake.proc)
    summary = json.loads((tmp_path / "run" / "sim-r0.json").read_text())
    assert summary["driver"] == "ros2" and summary["steps"] > 0, summary
    # --- the trained run's policy, evaluated on the robot and in simulation -----------------
    fake = FakeRobot(tmp_path / "again")  # a fresh robot (where its odometry starts)
    try:
        report = evaluate(tmp_path, fake, ["--robot-driver", "ros2", "--site", str(fake.site)])
    finally:
        stop(fake.proc)
    sim = evaluate(tmp_path, None, ["--auto-ack"])
    for r in (report, sim):
        assert r["episodes"] == 1 and len(r["per_episode"]) == 1, r
        assert {"delta_x", "delta_y", "delta_theta", "delta_v", "return"} <= set(r), r
        assert r["violations"] <= r["hard_resets"]


def evaluate(tmp: Path, fake: FakeRobot | None, flags: list[str]) -> dict:
    """`srrl eval`; at each hard reset the operator moves the robot into ρ0 (the fake: a
    teleport) and says "Hard reset done" on the evaluation's page with a token."""
    out = tmp / f"eval-{'ros2' if fake else 'sim'}"
    log, port = tmp / f"{out.name}.log", free_port()
    cmd = [SRRL, "eval", "--run", str(tmp / "run"), "--episodes", "1", "--out", str(out), *flags]
    os.environ["SRRL_OPERATOR_TOKEN"] = TOKEN
    try:
        proc = start([*cmd, "--http-port", str(port)], log)
    finally:
        del os.environ["SRRL_OPERATOR_TOKEN"]
    url, answered, deadline = f"http://127.0.0.1:{port}", 0, time.monotonic() + 150
    try:
        while proc.poll() is None and time.monotonic() < deadline:
            for hr in (get_json(f"{url}/api/status") or {}).get("pending_hard_resets") or []:
                assert fake is not None, "--auto-ack asked the operator"
                ack = f"{url}/api/hard-resets/{hr['id']}/ack"
                assert httpx.post(ack).status_code == 401  # no token: the robot stays held
                fake.set(teleport=list(fake.env.sample_start_pose(fake.rng)))
                r = httpx.post(ack, headers={"Authorization": f"Bearer {TOKEN}"})
                assert r.status_code == 200 and r.json()["changed"], r.text
                answered += 1
            time.sleep(0.1)
        assert proc.wait(10) == 0, log.read_text()[-3000:]
    finally:
        kill_group(proc)
    assert "Δx [m]" in log.read_text()
    report = json.loads((out / "report.json").read_text())
    assert report["hard_resets"] == answered or fake is None, (report, answered)
    audit = out / "audit.jsonl"  # what the operator did, as training's (none with --auto-ack)
    events = [json.loads(x)["event"] for x in audit.read_text().splitlines()] if fake else []
    asked = ["evaluation_started"] + ["hard_reset_requested", "hard_reset_acked"] * answered
    assert events == (asked if fake else []) and (fake or not audit.exists()), events
    assert report["audit"] == (str(audit) if fake else None)
    return report


def page_shows_the_driver(port: int) -> None:
    """The operator's page (a real browser) shows the driver's health: the topics' rates."""
    from playwright.sync_api import expect, sync_playwright

    with sync_playwright() as pw:
        browser = chromium(pw)
        page = browser.new_page()
        page.goto(f"http://127.0.0.1:{port}")
        expect(page.locator("#driver-panel")).to_be_visible(timeout=20_000)
        expect(page.locator("#driver")).to_contain_text("Hz")
        expect(page.locator("#driver")).to_contain_text("staleness stops")
        expect(page.locator("#driver")).to_contain_text("pose jumps")
        expect(page.locator("#driver")).to_contain_text("scan misfits")
        expect(page.locator("#services")).to_contain_text("sim-r0 (the ROS 2 driver)")
        browser.close()
