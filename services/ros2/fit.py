"""Does the robot's scan fit the world at its pose? (`srrl ros2 check`.) The pose in the corridor
frame comes from the site's `bay.frame_origin`; the echoes from the robot's lidar, resampled into
the env's rays. Where both are right, the echoes lie on the env's walls. A frame origin off
sideways or turned shows in most rays; one off along the corridor only where the rays meet the
bay's edges or the corridor's ends (the side walls look the same from anywhere along it). The
driver judges it too, at every start and reset (the robot stands then): a wheel odometry that
drifts over a long run moves the corridor frame as a wrong frame origin does."""

from __future__ import annotations

from typing import Any

import numpy as np

from shared.env.charging_bay import ChargingBayEnv

OFF_M = 0.3  # an echo this far from the world's is off
OFF_SHARE, OFF_MEDIAN_M = 0.3, 0.15  # warned above this share of echoes off, or this median


def scan_vs_world(env: ChargingBayEnv, pose: Any, distances: np.ndarray) -> dict[str, Any]:
    """The robot's echoes against the world's at the observed pose (the env's walls and bay, no
    noise): a frame origin, bay_x or lidar mount that is wrong but keeps the pose inside the
    corridor passes every other check, yet the agent would learn on a scan that does not fit
    its pose. An echo is off when the world has none on its ray within range, or one more than
    OFF_M away. Only the robot's echoes count: a ray without one (a blind ray, glass, a
    field of view under 360°) says nothing about where the walls are."""
    x, y, th = pose
    world, _ = env.lidar.scan(x, y, th, env.world.walls, None)
    got = np.asarray(distances, np.float64)
    echo, both = got >= 0, (got >= 0) & (world >= 0)
    off = echo & ~(both & (np.abs(got - world) <= OFF_M))
    n = int(echo.sum())
    return {
        "echoes": n,
        "off": int(off.sum()),
        "share_off": round(float(off.sum()) / n, 3) if n else None,
        "median_abs_m": round(float(np.median(np.abs(got - world)[both])), 3)
        if both.any()
        else None,
    }


def disagreement(agree: dict[str, Any]) -> str | None:
    """A warning when too many of the robot's echoes are off the world's (None: they fit)."""
    share = agree["share_off"]
    median = agree["median_abs_m"]
    if share is None or agree["echoes"] < 10:
        return None
    if share <= OFF_SHARE and (median is None or median <= OFF_MEDIAN_M):
        return None
    return (
        f"scan: {agree['off']} of the robot's {agree['echoes']} echoes are more than {OFF_M} m "
        f"from where the env's walls are at this pose (median |Δ| "
        f"{'-' if median is None else f'{median:.2f} m'}): check bay.frame_origin, bay.bay_x "
        f"and lidar.mount — or the walls are not where the site's env says (things in the "
        f"corridor count too)"
    )
