"""Does the robot's scan fit the world at its pose? (`srrl ros2 check`.) The pose in the corridor
frame comes from the site's `bay.frame_origin`; the echoes from the robot's lidar, resampled into
the env's rays. Where both are right, the echoes lie on the env's walls. A frame origin off
sideways or turned shows in most rays; one off along the corridor only where the rays meet the
bay's edges or the corridor's ends (the side walls look the same from anywhere along it). The
driver judges it too, at every start and reset (the robot stands then): a wheel odometry that
drifts over a long run moves the corridor frame as a wrong frame origin does."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from shared.env.charging_bay import ChargingBayEnv
from shared.env.kinematics import wrap_angle

OFF_M = 0.3  # an echo this far from the world's is off
OFF_SHARE, OFF_SPREAD_M = 0.3, 0.15  # warned above this share of echoes off, or this spread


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
    n, delta = int(echo.sum()), (got - world)[both]
    # the spread about the median Δ, not |Δ|: resampling keeps the nearest of a sector's bins,
    # so a noisy lidar with fine bins reads every wall a little short (0.17 m at 0.1° bins and
    # σ 0.1 m), which is no misplacement; a wrong pose puts one wall nearer, the other farther
    spread = float(np.median(np.abs(delta - np.median(delta)))) if delta.size else None
    return {
        "echoes": n,
        "off": int(off.sum()),
        "share_off": round(float(off.sum()) / n, 3) if n else None,
        "median_abs_m": round(float(np.median(np.abs(delta))), 3) if delta.size else None,
        "spread_m": None if spread is None else round(spread, 3),
    }


def disagreement(agree: dict[str, Any]) -> str | None:
    """A warning when the robot's echoes are off the world's (None: they fit): more than
    OFF_SHARE of them off by more than OFF_M, or their spread about the median Δ over
    OFF_SPREAD_M (a turned or shifted frame with few echoes far off). A scan of fewer than 10
    echoes is not judged (too few to tell: a sparse fan, a mostly blind scan)."""
    share, spread, median = agree["share_off"], agree["spread_m"], agree["median_abs_m"]
    if share is None or agree["echoes"] < 10:
        return None
    if share <= OFF_SHARE and (spread is None or spread <= OFF_SPREAD_M):
        return None
    return (
        f"scan: {agree['off']} of the robot's {agree['echoes']} echoes are more than {OFF_M} m "
        f"from where the env's walls are at this pose (median |Δ| "
        f"{'-' if median is None else f'{median:.2f} m'}): check bay.frame_origin, bay.bay_x "
        f"and lidar.mount — or the walls are not where the site's env says (things in the "
        f"corridor count too)"
    )


# The search around the observed pose: across × heading on a grid, then along, then each finer.
_ACROSS, _HEADING, _ALONG = np.arange(-1.0, 1.0001, 0.05), np.arange(-0.3, 0.3001, 0.02), 2.0
_FINE = ((1, 0.1, 0.01), (2, 0.03, 0.005), (0, 0.2, 0.02))  # (coordinate, half-width, step)


def best_pose(env: ChargingBayEnv, pose: Any, distances: np.ndarray) -> tuple[float, ...]:
    """The pose near `pose` at which the scan fits the world best: within ±1 m across the
    corridor and ±0.3 rad on a grid (a turned frame and a shifted one trade off, so not one at
    a time), then ±2 m along it, then each again finer. The fit of a pose: Σ over the robot's
    echoes of max(0, 1 − (Δ/OFF_M)²), so that an echo off by more than OFF_M (something in the
    corridor) counts nothing either way. ~1 400 ray casts, 20–30 ms; the heading found is
    wrapped into (−π, π]."""
    got = np.asarray(distances, np.float64)
    echo = got >= 0

    def score(p: list[float]) -> float:
        world, _ = env.lidar.scan(p[0], p[1], p[2], env.world.walls, None)
        near = echo & (world >= 0)
        return float(np.clip(1.0 - ((got[near] - world[near]) / OFF_M) ** 2, 0.0, None).sum())

    x, y, th = (float(v) for v in pose)
    best, top = [x, y, th], score([x, y, th])
    for dy in _ACROSS:
        for dth in _HEADING:
            trial = [x, y + float(dy), th + float(dth)]
            if (s := score(trial)) > top + 1e-9:
                best, top = trial, s
    rungs = [(0, _ALONG, 0.1), *_FINE, *_FINE]
    for i, half, step in rungs:
        centre = best[i]
        for v in np.arange(centre - half, centre + half + step / 2, step):
            trial = [*best[:i], float(v), *best[i + 1 :]]
            if (s := score(trial)) > top + 1e-9:
                best, top = trial, s
    return best[0], best[1], wrap_angle(best[2])


def origin_for(origin: Any, observed: Any, fitted: Any) -> tuple[float, float, float]:
    """The frame origin (x, y, yaw, in the pose's frame) under which the robot's pose, read as
    `observed` with `origin`, is `fitted` in the corridor (the inverse of motion.Frame)."""
    x0, y0, yaw0 = (float(v) for v in origin)
    ox, oy, oth = (float(v) for v in observed)
    c, s = math.cos(yaw0), math.sin(yaw0)
    qx, qy = x0 + c * ox - s * oy, y0 + s * ox + c * oy  # the pose in its own frame
    yaw = wrap_angle(oth + yaw0 - fitted[2])
    c, s = math.cos(yaw), math.sin(yaw)
    return qx - (c * fitted[0] - s * fitted[1]), qy - (s * fitted[0] + c * fitted[1]), yaw


def better_origin(env: ChargingBayEnv, origin: Any, pose: Any, distances: np.ndarray,
                  at: dict[str, Any]) -> dict[str, Any] | None:  # fmt: skip
    """Where the scan fits clearly better than at `pose` (whose fit, `scan_vs_world`'s, is
    `at`): ≥ 5 % of the robot's echoes, at least 5, fewer off, and ≥ 5 cm or 0.01 rad away.
    That pose, its fit and the frame origin that would give it; None where `pose` fits as well
    as any near it."""
    fitted = best_pose(env, pose, distances)
    there = scan_vs_world(env, fitted, distances)
    gained = at["off"] - there["off"]
    moved = math.hypot(fitted[0] - pose[0], fitted[1] - pose[1])
    turned = abs(wrap_angle(fitted[2] - pose[2]))
    if gained < max(5, 0.05 * at["echoes"]) or (moved < 0.05 and turned < 0.01):
        return None
    return {"pose": [round(v, 3) for v in fitted], "off": there["off"], "off_at_pose": at["off"],
            "frame_origin": [round(v, 3) for v in origin_for(origin, pose, fitted)]}  # fmt: skip


def say_origin(better: dict[str, Any], echoes: int) -> str:
    x, y, th = better["pose"]
    return (
        f"scan: it fits the world best with the robot at x {x:.2f} m, y {y:.2f} m, θ "
        f"{th:.3f} rad in the corridor ({better['off']} of {echoes} echoes off there, "
        f"{better['off_at_pose']} at the pose read): bay.frame_origin "
        f"{better['frame_origin']} would put it there (along the corridor only the bay's edges "
        f"and the corridor's ends tell x: check x against them)"
    )
