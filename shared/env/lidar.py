"""The lidar: a vectorised ray cast against the wall segments, the hull-echo and cost rules.

pymunk's per-ray `segment_query_first` costs ~1.1 ms per 300-ray scan here (measured, see
benchmarks/sim.py); one numba-compiled loop over rays × walls does the same scan in ~6 µs, which is
what makes ≥ 10 000 steps/s possible. pymunk's query stays the reference in the tests. numba is
imported and the loop compiled (or loaded from numba's cache beside this file) at the first scan:
a process that only builds the env for its spaces (a learner, an actor, the supervisor) or reads
a real robot's scans never imports it (~0.4 s of CPU with scipy).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

HULL_ECHO = 1  # an echo at or inside the platform's hull: a collision (SPEC §1)
COST_ECHO = 2  # an echo within cost_margin of the hull: WCSAC's cost


def ray_angles(n_rays: int, angle_min: float, increment: float) -> np.ndarray:
    """Ray directions in the platform frame: angle_min + increment·k, k = 0..n−1."""
    return angle_min + increment * np.arange(n_rays, dtype=np.float64)


def hull_distances(angles: np.ndarray, half_length: float, half_width: float) -> np.ndarray:
    """Distance from the box centre to its edge along each ray: min(hl/|cos φ|, hw/|sin φ|)."""
    with np.errstate(divide="ignore"):
        along = half_length / np.abs(np.cos(angles))
        across = half_width / np.abs(np.sin(angles))
    return np.minimum(along, across)


def _scan_loop(
    px, py, theta, ray_cos, ray_sin, walls, range_max, noise, hull, cost_margin, distances
):  # pragma: no cover - compiled
    cos_t = math.cos(theta)
    sin_t = math.sin(theta)
    flags = 0
    for i in range(ray_cos.shape[0]):
        dx = ray_cos[i] * cos_t - ray_sin[i] * sin_t
        dy = ray_sin[i] * cos_t + ray_cos[i] * sin_t
        best = math.inf
        for j in range(walls.shape[0]):
            ex = walls[j, 2] - walls[j, 0]
            ey = walls[j, 3] - walls[j, 1]
            denom = dx * ey - dy * ex
            if denom == 0.0:  # parallel: no single crossing point
                continue
            ax = walls[j, 0] - px
            ay = walls[j, 1] - py
            t = (ax * ey - ay * ex) / denom  # distance along the unit ray
            u = (ax * dy - ay * dx) / denom  # position along the wall, 0..1
            if t > 0.0 and 0.0 <= u <= 1.0 and t < best:
                best = t
        if best > range_max:
            distances[i] = -1.0
            continue
        d = min(max(best + noise[i], 0.0), range_max)
        distances[i] = d
        if d <= hull[i]:
            flags |= HULL_ECHO
        if d <= hull[i] + cost_margin:
            flags |= COST_ECHO
    return flags


def _scan(*args: Any) -> int:
    """The first scan: import numba, compile the loop, and put the compiled loop in this name's
    place (no wrapper left on the ≥ 10 000 scans/s that follow)."""
    global _scan
    import numba

    _scan = numba.njit(cache=True, nogil=True)(_scan_loop)
    return _scan(*args)


class Lidar:
    """N rays in the platform frame, origin at the platform's pose."""

    def __init__(
        self,
        n_rays: int,
        angle_min: float,
        increment: float,
        range_max: float,
        noise_std: float,
        half_length: float,
        half_width: float,
        cost_margin: float,
    ):
        self.angles = ray_angles(n_rays, angle_min, increment)
        self.range_max = float(range_max)
        self.noise_std = float(noise_std)
        self.cost_margin = float(cost_margin)
        self.hull = hull_distances(self.angles, half_length, half_width)
        self._cos = np.cos(self.angles)
        self._sin = np.sin(self.angles)
        self._zeros = np.zeros(n_rays)

    @property
    def n_rays(self) -> int:
        return self.angles.shape[0]

    def scan(
        self, x: float, y: float, theta: float, walls: np.ndarray, rng: np.random.Generator | None
    ) -> tuple[np.ndarray, int]:
        """Distances in metres (−1: no echo within range) and the HULL_ECHO | COST_ECHO flags.

        Noise N(0, σ²) is added to echoes only, then clipped to [0, range]."""
        noise = self._zeros
        if self.noise_std > 0.0 and rng is not None:
            noise = rng.normal(0.0, self.noise_std, self.n_rays)
        distances = np.empty(self.n_rays)
        flags = _scan(
            float(x),
            float(y),
            float(theta),
            self._cos,
            self._sin,
            walls,
            self.range_max,
            noise,
            self.hull,
            self.cost_margin,
            distances,
        )
        return distances, int(flags)

    def flags(self, distances: np.ndarray) -> int:
        """HULL_ECHO | COST_ECHO of given distances (a real lidar's, resampled), as `scan`
        sets them: an echo at or inside the hull, or within cost_margin of it."""
        d = np.asarray(distances, np.float64)
        echo = d >= 0.0
        out = HULL_ECHO if np.any(echo & (d <= self.hull)) else 0
        return out | (COST_ECHO if np.any(echo & (d <= self.hull + self.cost_margin)) else 0)

    def readings(self, distances: np.ndarray) -> np.ndarray:
        """Normalised readings: distance / range, −1 where there is no echo."""
        return np.where(distances >= 0.0, distances / self.range_max, -1.0).astype(np.float32)
