"""`srrl ros2 check` against the fake ROS 2 robot on the first day (a wrong topic, a silent scan,
nobody there), and a DDS robot behind zenoh-bridge-ros2dds; training one is test_ros2.py's."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from shared.config.site import load_site

from .helpers import SRRL, kill_group, start, stop, wait_for
from .ros2_robot import FakeRobot, only_zeros


@pytest.mark.timeout(120)
def test_ros2_check_on_the_first_day(tmp_path):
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
        assert o["scan_vs_world"]["off"] == 0 and o["scan_vs_world"]["echoes"] > 100
        assert o["best_fit"] is None  # nothing fits better than the pose read
        assert not any(w.startswith("scan:") for w in report["warnings"])
        # a frame origin 0.5 m off sideways keeps the pose inside the corridor: usable (exit 0)
        # but warned of, as the scan does not fit the world there (it had passed in silence)
        aside = tmp_path / "aside.yaml"
        aside.write_text(fake.site.read_text().replace("[5.0, -2.0, 0.3]", "[5.0, -2.5, 0.3]"))
        res = check(aside, "--json")
        assert res.returncode == 0, res.stdout + res.stderr
        said = json.loads(res.stdout)
        assert any("check bay.frame_origin" in w for w in said["warnings"]), said["warnings"]
        # ... and the frame origin under which the scan fits: the site's right one
        assert said["observation"]["best_fit"]["frame_origin"] == pytest.approx(
            [5.0, -2.0, 0.3], abs=0.05), said["observation"]  # fmt: skip
        assert any("would put it there" in w for w in said["warnings"])
        # site files with one mistake each: PROBLEMs, exit 1 — a topic nobody has; a frame
        # origin 100 m off (the pose outside the world: training would hard-reset at its first
        # step) or 6 m off sideways (beside the walls); a pose topic the driver cannot read
        mistakes = [
            ("cmd_vel: /cmd_vel", "cmd_vel: /cmd_vel2", "/cmd_vel2"),
            ("[5.0, -2.0, 0.3]", "[105.0, -2.0, 0.3]", "out of the world's bounds"),
            ("[5.0, -2.0, 0.3]", "[5.0, 4.0, 0.3]", "beyond the walls"),
            ("pose: /odom", "pose: /scan", "PROBLEM: pose: the robot's /scan is"),
        ]
        for i, (was, now, said) in enumerate(mistakes):
            bad = tmp_path / f"mistake{i}.yaml"
            bad.write_text(fake.site.read_text().replace(was, now))
            res = check(bad)
            assert res.returncode == 1 and said in res.stdout, res.stdout + res.stderr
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
