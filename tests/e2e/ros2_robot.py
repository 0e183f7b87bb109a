"""The fake ROS 2 robot of the e2e tests (tests/fake_ros2.py in its own process, our simulator's
world behind it, on an rmw_zenoh or zenoh-bridge-ros2dds site) and the operator's token."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from shared.config.site import load_site
from shared.env.charging_bay import ChargingBayEnv
from shared.env.config import make_config

from .helpers import free_port, start, wait_for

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


def only_zeros(commands: list) -> bool:
    return bool(commands) and all(c[1] == 0.0 and c[2] == 0.0 for c in commands)
