"""The charging bay seen from above as plain numbers, for the operator's live map: the corridor
and bay walls, the bay's floor, the reset set T, the target pose, and the world points of a
scan's echoes (from an observation: the robot's own readings). Pure: no clock, no drawing."""

from __future__ import annotations

from typing import Any

import numpy as np

from .config import EnvConfig
from .world import wall_segments

MAX_ECHOES = 180  # drawn per scan (every k-th ray of a denser scan)


def geometry(cfg: EnvConfig, bay_x: float) -> dict[str, Any]:
    """bounds [x0, x1, y0, y1], walls [[x0, y0, x1, y1], …], the bay's floor and T (polygons)."""
    w, back = cfg.corridor_half_width, cfg.corridor_half_width + cfg.bay_depth
    lo, hi = cfg.reset_x_offsets
    r = cfg.reset_y_max

    def rect(x0: float, y0: float, x1: float, y1: float) -> list[list[float]]:
        return [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]

    return {
        "bounds": [cfg.corridor_x_min, cfg.corridor_x_max, -w, back],
        "walls": [[float(v) for v in row] for row in wall_segments(cfg, bay_x)],
        "bay": rect(bay_x, w, bay_x + cfg.bay_width, back),
        "reset_set": rect(bay_x + lo, -r, bay_x + hi, r),
        "platform": [float(cfg.platform_length), float(cfg.platform_width)],
    }


def echoes(cfg: EnvConfig, obs: np.ndarray, pose: Any, most: int = MAX_ECHOES) -> list[list[float]]:
    """World (x, y) of the echoes in an observation's lidar readings (distance / range, −1: no
    echo) seen from `pose` (x, y, θ); at most `most` of them, evenly spaced over the rays."""
    obs = np.asarray(obs, np.float64)
    n = cfg.lidar_rays
    if obs.shape != (n + 2,) or pose is None or len(pose) < 3:
        return []
    readings = obs[:n] if cfg.observation_order == "paper" else obs[2:]
    k = np.arange(0, n, max(1, -(-n // most)))
    d = readings[k] * cfg.lidar_range
    hit = readings[k] >= 0
    angles = pose[2] + cfg.angle_min + cfg.lidar_mount_angle + cfg.angle_increment * k[hit]
    x, y = pose[0] + d[hit] * np.cos(angles), pose[1] + d[hit] * np.sin(angles)
    return np.round(np.stack((x, y), axis=1), 3).tolist()
