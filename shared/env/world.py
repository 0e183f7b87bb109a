"""The static world in pymunk: the corridor and bay walls, and the platform's box for
collision queries. pymunk never integrates the (kinematic) body: we place it each step."""

from __future__ import annotations

import numpy as np
import pymunk

from .config import EnvConfig

_PLATFORM = 0b01
_WALLS = 0b10


def beyond_walls(cfg: EnvConfig, bay_x: float, x: float, y: float, margin: float = 0.0) -> bool:
    """Is a centre at (x, y) more than `margin` beyond the walls — the corridor's, or the back
    of the bay's recess behind its +y wall? No robot can be there (its frame is wrong: a real
    robot's odometry against `bay.frame_origin`); the env has no wall out there to collide
    with, so it would not end an episode."""
    w, back = cfg.corridor_half_width, cfg.corridor_half_width + cfg.bay_depth
    in_bay = bay_x - margin <= x <= bay_x + cfg.bay_width + margin
    return y < -w - margin or y > (back if in_bay else w) + margin


def wall_segments(cfg: EnvConfig, bay_x: float) -> np.ndarray:
    """The six zero-thickness walls (x0, y0, x1, y1) for a bay whose left edge is at `bay_x`."""
    x0, x1, w = cfg.corridor_x_min, cfg.corridor_x_max, cfg.corridor_half_width
    g, bay_end, back = bay_x, bay_x + cfg.bay_width, cfg.corridor_half_width + cfg.bay_depth
    return np.array(
        [
            (x0, -w, x1, -w),
            (x0, w, g, w),
            (g, w, g, back),
            (g, back, bay_end, back),
            (bay_end, back, bay_end, w),
            (bay_end, w, x1, w),
        ],
        dtype=np.float64,
    )


class World:
    """pymunk space holding the walls and the platform box; answers collision and ray queries."""

    def __init__(self, cfg: EnvConfig):
        self.cfg = cfg
        self.space = pymunk.Space()
        self.body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        self.box = pymunk.Poly.create_box(self.body, (cfg.platform_length, cfg.platform_width))
        self.box.filter = pymunk.ShapeFilter(categories=_PLATFORM, mask=_WALLS)
        self.space.add(self.body, self.box)
        self._wall_shapes: list[pymunk.Segment] = []
        self.walls = np.zeros((0, 4))
        self.bay_x = float("nan")

    def set_bay(self, bay_x: float) -> None:
        """Rebuild the walls around a bay at `bay_x` (a hard reset's new g)."""
        if self._wall_shapes:
            self.space.remove(*self._wall_shapes)
        self.walls = wall_segments(self.cfg, bay_x)
        self._wall_shapes = []
        for x0, y0, x1, y1 in self.walls:
            seg = pymunk.Segment(self.space.static_body, (x0, y0), (x1, y1), 0.0)
            seg.filter = pymunk.ShapeFilter(categories=_WALLS, mask=_PLATFORM)
            self._wall_shapes.append(seg)
        self.space.add(*self._wall_shapes)
        self.bay_x = float(bay_x)

    def box_hits_wall(self, x: float, y: float, theta: float) -> bool:
        """Does the platform box at this pose intersect (or touch) any wall?"""
        self.body.position = (x, y)
        self.body.angle = theta
        self.space.reindex_shapes_for_body(self.body)
        return bool(self.space.shape_query(self.box))

    def ray_cast(self, x: float, y: float, angle: float, range_max: float) -> float:
        """One ray in the world frame through pymunk (the reference for the fast lidar):
        distance to the first wall, or −1 if none within `range_max`."""
        end = (x + range_max * np.cos(angle), y + range_max * np.sin(angle))
        hit = self.space.segment_query_first((x, y), end, 0.0, pymunk.ShapeFilter(mask=_WALLS))
        return -1.0 if hit is None else float(hit.alpha * range_max)
