"""The base's motion in the driver, pure: the corridor frame a pose is read in, how an action
becomes the base's velocity command (`Drive`), and how far the base can move between two poses
(`Reach`: farther is a jump). robot.py's `Ros2Robot` uses them; no bus, no clock.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from shared.config.site import Site
from shared.env.kinematics import accelerate, steer, wrap_angle

Pose = tuple[float, float, float]  # x, y (m), yaw (rad) in the corridor frame


def yaw_of(q: Any) -> float:
    """The yaw of a quaternion (x, y, z, w)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


class Frame:
    """The corridor frame, whose origin (x, y, yaw) the site gives in the pose's frame."""

    def __init__(self, origin: tuple[float, float, float]):
        self.x0, self.y0, self.yaw0 = (float(v) for v in origin)
        self._c, self._s = math.cos(self.yaw0), math.sin(self.yaw0)

    def to_corridor(self, x: float, y: float, yaw: float) -> tuple[float, float, float]:
        dx, dy = x - self.x0, y - self.y0
        return (self._c * dx + self._s * dy, -self._s * dx + self._c * dy,
                wrap_angle(yaw - self.yaw0))  # fmt: skip


class Drive:
    """The agent's action a = (steer, throttle) ∈ [−1, 1]² → the base's command, through the
    simulator's steering controller and longitudinal model (shared/env/kinematics.py), so that an
    action means on the robot what it meant in simulation: β follows β* at the env's rate, v' is
    the model's next speed from the measured one; a differential base gets
    (v', ω = v'·tan β / wheelbase, negated for rear steering), an Ackermann car (v', β); both
    clamped to the site's limits. β is the model's (a differential base has none to measure)."""

    def __init__(self, env_cfg: Any, site: Site):
        self.cfg, self.platform = env_cfg, site.platform
        self.beta = 0.0

    def reset(self) -> None:
        self.beta = 0.0

    def command(self, action: np.ndarray, v: float) -> tuple[float, float, float]:
        a0, a1 = (min(max(float(a), -1.0), 1.0) for a in action)
        self.beta = steer(self.beta, a0, self.cfg)
        p = self.platform
        v_cmd = min(max(accelerate(float(v), a1, self.cfg), -p.max_speed), p.max_speed)
        omega = v_cmd * math.tan(self.beta) / p.wheelbase
        omega = omega if self.cfg.steer_axle == "front" else -omega
        return v_cmd, min(max(omega, -p.max_yaw_rate), p.max_yaw_rate), self.beta


class Reach:
    """How far the base can move between two poses Δt apart: the site's speed limit (the
    command's clamp) and the yaw rate its commands allow — a differential base's
    `max_yaw_rate`, an Ackermann car's v·tan β_max / wheelbase at the speed limit — plus the
    site's slack (`safety.jump_m`, `jump_rad`: odometry noise, samples that come bunched). A
    pose past that is a jump: a localisation that relocalised, an odometry that restarted, a
    robot carried. A transition across it would teach motion the robot never made."""

    def __init__(self, env_cfg: Any, site: Site):
        p, s = site.platform, site.safety
        self.speed, self.jump_m, self.jump_rad = p.max_speed, s.jump_m, s.jump_rad
        self.yaw_rate = (p.max_yaw_rate if p.kind == "differential"
                         else p.max_speed * math.tan(env_cfg.max_steer) / p.wheelbase)  # fmt: skip

    def jump(self, last: Pose, new: Pose, dt: float) -> str | None:
        """Why `new` cannot follow `last` after `dt` seconds (None: it can)."""
        dist = math.hypot(new[0] - last[0], new[1] - last[1])
        reach = self.speed * dt + self.jump_m
        if dist > reach:
            return f"the pose jumped {dist:.2f} m in {dt:.2f} s (the base reaches {reach:.2f} m)"
        turn = abs(wrap_angle(new[2] - last[2]))
        turn_reach = self.yaw_rate * dt + self.jump_rad
        if turn > turn_reach:
            return (f"the heading jumped {turn:.2f} rad in {dt:.2f} s (the base turns at most "
                    f"{turn_reach:.2f} rad)")  # fmt: skip
        return None
