"""A real lidar's scan (a `sensor_msgs/LaserScan`) in the simulator's lidar layout: for each of
the env's rays, the nearest echo among the scan's bins whose direction falls in that ray's
sector — the safe side (an obstacle between two rays is seen). Pure numpy.

The scan's origin and zero direction are where the lidar is mounted on the platform (`mount`:
x, y forward/left of the platform's pose in metres, yaw in rad); every echo is moved into the
platform frame first, so its distance and direction are as the env's lidar (at the pose) would
measure them. A bin whose range is NaN, +inf, 0, below `range_min` or above `range_max` is no echo
(ROS: nothing in range, or not measured); −inf is an echo at `range_min` (REP 117: a detection too
close to the sensor to quantify — the nearest obstacle there is). Negative angle increments and
partial scans (a field of view under 360°) are fine; a sector no bin falls in has no echo.
"""

from __future__ import annotations

import functools
import math

import numpy as np

NO_ECHO = -1.0  # the env's lidar convention (shared/env/lidar.py)


def resample(
    ranges: np.ndarray,
    angle_min: float,
    angle_increment: float,
    range_min: float,
    range_max: float,
    ray_angles: np.ndarray,
    lidar_range: float,
    mount: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> np.ndarray:
    """Distances (metres, NO_ECHO where none) along the env's `ray_angles` (platform frame,
    evenly spaced around the platform), from a scan whose bin i looks along
    angle_min + i·increment."""
    r = np.asarray(ranges, np.float64).reshape(-1)
    n_rays = len(ray_angles)
    out = np.full(n_rays, NO_ECHO)
    if r.size == 0 or n_rays == 0:
        return out
    too_close = np.isneginf(r)  # REP 117: −inf is an obstacle closer than range_min
    r = np.where(too_close, max(float(range_min), 0.0), r)
    valid = too_close | (np.isfinite(r) & (r >= range_min) & (r <= range_max) & (r > 0.0))
    if not valid.any():
        return out
    first, step = _spacing(ray_angles)
    mx, my, myaw = (float(v) for v in mount)
    g = _geometry(r.size, float(angle_min), float(angle_increment), myaw, first, step, n_rays)
    cos_b, sin_b, centred = g
    if mx == 0.0 and my == 0.0:  # the lidar at the pose: each bin's ray is fixed
        dist, sector = r[valid], centred[valid]
    else:
        px = mx + r[valid] * cos_b[valid]  # the echo in the platform frame
        py = my + r[valid] * sin_b[valid]
        dist = np.hypot(px, py)
        sector = _sector(np.arctan2(py, px), first, step, n_rays)
    keep = (dist <= lidar_range) & (sector >= 0)
    nearest = np.full(n_rays, np.inf)
    np.minimum.at(nearest, sector[keep], dist[keep])
    hit = np.isfinite(nearest)
    out[hit] = nearest[hit]
    return out


def _spacing(ray_angles: np.ndarray) -> tuple[float, float]:
    """The rays' first angle and their own spacing (the carenv preset's is 0.01 rad)."""
    first, n_rays = float(ray_angles[0]), len(ray_angles)
    return first, (float(ray_angles[-1]) - first) / (n_rays - 1) if n_rays > 1 else 2.0 * math.pi


def _sector(direction: np.ndarray, first: float, step: float, n_rays: int) -> np.ndarray:
    """Each direction's ray: the nearest (half a step either side). Rays all around (the
    paper's): past the last ray's half sector is the first ray's. Rays over less (a site's
    fan): −1 outside the fan (no ray sees there; it had been folded into the first ray)."""
    offset = (direction - first) % (2.0 * math.pi)
    sector = np.rint(offset / step).astype(np.intp)
    if n_rays * step >= 2.0 * math.pi - step / 2:  # all around
        sector[sector >= n_rays] = 0
        return sector
    before = np.rint((offset - 2.0 * math.pi) / step) == 0
    sector[before] = 0  # within half a step before the first ray
    sector[(sector >= n_rays) & ~before] = -1
    return sector


@functools.lru_cache(maxsize=8)
def _geometry(size: int, angle_min: float, increment: float, yaw: float, first: float,
              step: float, n_rays: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """A scan layout's bin directions on the platform (cos, sin) and, for a lidar mounted at
    the pose, each bin's ray: computed once per layout (a lidar's never changes)."""
    direction = angle_min + increment * np.arange(size) + yaw
    cos_b, sin_b = np.cos(direction), np.sin(direction)
    centred = _sector(np.arctan2(sin_b, cos_b), first, step, n_rays)
    return cos_b, sin_b, centred


def covered_rays(size: int, angle_min: float, angle_increment: float, ray_angles: np.ndarray,
                 mount_yaw: float = 0.0) -> int:  # fmt: skip
    """How many of the env's rays at least one bin of a scan of this layout falls in (by its
    direction on the platform; a lidar mounted off the pose shifts near echoes a little). The
    others never see an echo, whatever is there: a field of view under 360°, or bins sparser
    than the rays."""
    n_rays = len(ray_angles)
    if size <= 0 or n_rays == 0:
        return 0
    first, step = _spacing(ray_angles)
    centred = _geometry(size, float(angle_min), float(angle_increment), float(mount_yaw), first,
                        step, n_rays)[2]  # fmt: skip
    return int(np.unique(centred[centred >= 0]).size)
