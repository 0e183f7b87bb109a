"""A ROS 2 robot (the fake rmw_zenoh robot of tests/fake_ros2.py, our simulator's world behind
it) trained with `srrl up --robot-driver ros2 --site FILE`, as a lab would: the operator moves
the robot at each hard reset (here: a teleport) and acknowledges it with a token; and the
driver's safety layers seen from the base: a missing topic, a stale scan and garbage CDR end in
zero commands, a SIGKILLed driver leaves the base to its own timeout, and the driver `srrl up`
restarts sends only zeros until the supervisor's `start`."""

from __future__ import annotations

import json
import os
import shutil
import signal
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from shared.config.site import load_site
from shared.env.charging_bay import ChargingBayEnv
from shared.env.config import make_config

from .helpers import SRRL, free_port, get_json, kill_group, start, stop, wait_for

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
TOKEN = "ros2-operator-token-0123456789"
SITE = """\
robot: r0
ros2:
  connect: tcp/127.0.0.1:{port}
  backend: rmw_zenoh
  scan: /scan
  pose: /odom
  cmd_vel: /cmd_vel
bay:
  frame_origin: [5.0, -2.0, 0.3]   # the corridor is not where odometry starts
  bay_x: -10.0
platform:
  max_speed: 2.0
  max_yaw_rate: 2.0
"""


class FakeRobot:
    def __init__(self, tmp: Path, control: dict | None = None, backend: str = "backend: rmw_zenoh"):
        tmp.mkdir(parents=True, exist_ok=True)
        self.port = free_port()
        self.site = tmp / "site.yaml"
        self.site.write_text(SITE.format(port=self.port).replace("backend: rmw_zenoh", backend))
        self.control, self.stats_file, self.n = tmp / "control.json", tmp / "fake.json", 0
        if control:
            self.set(**control)
        cmd = [sys.executable, "-m", "tests.fake_ros2", "--listen", f"tcp/127.0.0.1:{self.port}"]
        cmd += ["--site", str(self.site), "--control", str(self.control)]
        self.proc = start([*cmd, "--stats", str(self.stats_file)], tmp / "fake.log")
        wait_for(self.stats, 30, "the fake robot")
        s = load_site(self.site)
        self.env = ChargingBayEnv(config=make_config("paper", **s.env_settings()))
        self.rng = np.random.default_rng(0)

    def stats(self) -> dict:
        try:
            return json.loads(self.stats_file.read_text())
        except (OSError, ValueError):
            return {}

    def set(self, **control) -> float:
        """A fault or a teleport; returns when the fake applied it (its clock: time.time())."""
        self.n += 1
        self.control.write_text(json.dumps({**control, "n": self.n}))
        if not hasattr(self, "proc"):
            return time.time()
        return wait_for(
            lambda: self.stats().get("control_at") if self.stats().get("control_n") == self.n
            else None, 10, "the fake to apply the control file", 0.05
        )  # fmt: skip

    def commands_after(self, t: float) -> list:
        return [c for c in self.stats().get("commands", []) if c[0] > t]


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
    """One run, as a lab's first week: a missing /scan (only zeros), training with the operator
    resetting the robot, a stale scan and garbage CDR (zeros), a SIGKILLed driver (the base's own
    timeout; the restarted driver sends zeros until start), then `srrl eval` on the robot and in
    simulation."""
    fake = FakeRobot(tmp_path, control={"scan": "off"})  # no /scan: a missing topic
    port, stale_s, margin = free_port(), 0.25, 0.15
    proc = up(tmp_path, fake.site, port, 100_000)
    acked = 0
    try:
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
        log = (tmp_path / "run" / "logs" / "ros2-r0.log").read_text()
        assert log.count("the robot may move") >= 2  # a start before each driver's first move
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
    return report


def page_shows_the_driver(port: int) -> None:
    """The operator's page (a real browser) shows the driver's health: the topics' rates."""
    from playwright.sync_api import expect, sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        page = browser.new_page()
        page.goto(f"http://127.0.0.1:{port}")
        expect(page.locator("#driver-panel")).to_be_visible(timeout=20_000)
        expect(page.locator("#driver")).to_contain_text("Hz")
        expect(page.locator("#driver")).to_contain_text("staleness stops")
        browser.close()


def only_zeros(commands: list) -> bool:
    return bool(commands) and all(c[1] == 0.0 and c[2] == 0.0 for c in commands)


@pytest.mark.timeout(120)
def test_ros2_check_on_the_first_day(tmp_path):
    import subprocess

    def check(site: Path, *extra: str) -> subprocess.CompletedProcess:
        return subprocess.run([SRRL, "ros2", "check", "--site", str(site), *extra],
                              capture_output=True, text=True, timeout=60)  # fmt: skip

    fake = FakeRobot(tmp_path)
    try:
        res = check(fake.site, "--json")
        assert res.returncode == 0, res.stdout + res.stderr
        report = json.loads(res.stdout)
        assert report["topics"]["/scan"]["type"] == "sensor_msgs/msg/LaserScan"
        assert report["topics"]["/scan"]["hz"] > 10 and report["problems"] == []
        assert report["topics"]["/cmd_vel"]["subscriptions"] == 1
        o = report["observation"]
        assert o["rays"] == fake.env.lidar.n_rays and o["pose_corridor"] == pytest.approx(
            [-2.0, 0.0, 0.0], abs=1e-3)  # the fake's start, through the site's frame  # fmt: skip
        wrong = tmp_path / "wrong.yaml"
        wrong.write_text(fake.site.read_text().replace("cmd_vel: /cmd_vel", "cmd_vel: /cmd_vel2"))
        res = check(wrong)
        assert res.returncode == 1 and "/cmd_vel2" in res.stdout, res.stdout
        fake.set(scan="off")
        res = check(fake.site)
        assert res.returncode == 1 and "PROBLEM: scan" in res.stdout and "/scan" in res.stdout
        assert fake.stats()["received"] == 0  # the check never sent a command
    finally:
        stop(fake.proc)
    res = check(fake.site)  # nobody listens there any more
    assert res.returncode == 1 and "cannot reach" in res.stdout, res.stdout


@pytest.mark.timeout(180)
def test_a_dds_robot_behind_zenoh_bridge_ros2dds(tmp_path):
    """The bridge's convention: keys are the topics under its namespace, raw CDR, no attachment,
    no graph to read (the site names the types: the defaults Odometry and Twist)."""
    import subprocess

    fake = FakeRobot(tmp_path, backend='backend: ros2dds\n  namespace: "bot1"')
    try:
        res = subprocess.run([SRRL, "ros2", "check", "--site", str(fake.site)],
                             capture_output=True, text=True, timeout=60)  # fmt: skip
        assert res.returncode == 0 and "/scan" in res.stdout, res.stdout + res.stderr
        assert "warning: cmd_vel" in res.stdout  # its subscription is not visible through it
        # The driver alone (no supervisor: it never starts), its commands on the bridge's key.
        pairs = [x for p in load_site(fake.site).env_pairs() for x in ("--env-set", p)]
        cmd = [SRRL + "-ros2", "--site", str(fake.site), "--pacing", "realtime", *pairs,
               "--listen", "tcp/127.0.0.1:0"]  # fmt: skip
        driver = start(cmd, tmp_path / "driver.log")
        try:
            wait_for(lambda: fake.stats().get("received", 0) > 20, 60, "commands via the bridge")
            assert stop(driver) == 0
        finally:
            kill_group(driver)
        f = fake.stats()
        assert only_zeros(f["commands"]) and {c[3] for c in f["commands"]} == {"bridge"}, f
    finally:
        stop(fake.proc)
