"""Bird's-eye RGB view of the charging bay (paper Fig. 2): walls, bay markings, robot, lidar."""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np
from PIL import Image, ImageDraw

from .config import EnvConfig

SCALE = 24.0  # pixels per metre
MARGIN = 12  # pixels around the world on every side

BACKGROUND = (250, 250, 250)
FLOOR = (150, 150, 150)
WALL = (0, 0, 0)
MARKING = (255, 255, 255)
RESET_SET = (175, 200, 175)
PLATFORM = (30, 90, 220)
FRONT = (255, 210, 0)
ECHO = (255, 0, 0)

WALL_PX = 3
MARKING_PX = 2
ECHO_HALF_PX = 1  # echo dots are (2·half + 1) px squares


class Scene(Protocol):
    """What is drawn: the charging-bay env (`ChargingBayEnv`) has these, and so may a recording."""

    cfg: EnvConfig
    state: Any  # PlatformState (x, y, theta, …), None before the first reset
    distances: np.ndarray  # the last scan, metres; < 0: no echo
    lidar: Any  # .angles: each ray's angle in the platform frame
    bay_x: float
    target_pose: tuple[float, float, float]
    world: Any  # .walls: (x0, y0, x1, y1) rows


class View:
    """World (metres, y up) to image (pixels, y down) transform for one env configuration."""

    def __init__(self, cfg: EnvConfig):
        self.x_min = cfg.corridor_x_min
        self.y_top = cfg.corridor_half_width + cfg.bay_depth
        y_bottom = -cfg.corridor_half_width
        self.width = round((cfg.corridor_x_max - cfg.corridor_x_min) * SCALE) + 2 * MARGIN
        self.height = round((self.y_top - y_bottom) * SCALE) + 2 * MARGIN

    def px(self, x, y):
        """Pixel coordinates (column, row) of world points; works on scalars and arrays."""
        return MARGIN + (x - self.x_min) * SCALE, MARGIN + (self.y_top - y) * SCALE

    def points(self, xy) -> list[tuple[float, float]]:
        return [self.px(x, y) for x, y in xy]

    def rect(self, x0: float, y0: float, x1: float, y1: float) -> list[tuple[float, float]]:
        return self.points([(x0, y0), (x1, y0), (x1, y1), (x0, y1)])


def box_corners(
    x: float, y: float, theta: float, length: float, width: float
) -> list[tuple[float, float]]:
    """World corners of a length × width box centred at (x, y), its length along `theta`."""
    c, s = math.cos(theta), math.sin(theta)
    hl, hw = length / 2, width / 2
    return [
        (x + c * dx - s * dy, y + s * dx + c * dy)
        for dx, dy in ((hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw))
    ]


def echo_points(env: Scene) -> np.ndarray:
    """World (x, y) of every lidar echo of the last scan, shape (n_echoes, 2)."""
    s = env.state
    d = np.asarray(env.distances, dtype=np.float64)
    hit = d >= 0.0
    world_angle = s.theta + env.lidar.angles[hit]
    return np.stack(
        (s.x + d[hit] * np.cos(world_angle), s.y + d[hit] * np.sin(world_angle)), axis=1
    )


def render_rgb(env: Scene) -> np.ndarray:
    """The env's current state as an (H, W, 3) uint8 image; call after reset()."""
    if env.state is None:
        raise RuntimeError("render() before reset(): there is nothing to draw yet")
    cfg = env.cfg
    view = View(cfg)
    w, back = cfg.corridor_half_width, cfg.corridor_half_width + cfg.bay_depth
    image = Image.new("RGB", (view.width, view.height), BACKGROUND)
    draw = ImageDraw.Draw(image)

    # floor: the corridor and the bay
    draw.polygon(view.rect(cfg.corridor_x_min, -w, cfg.corridor_x_max, w), fill=FLOOR)
    draw.polygon(view.rect(env.bay_x, w, env.bay_x + cfg.bay_width, back), fill=FLOOR)

    # the reset set T (positions only), faint
    lo, hi = cfg.reset_x_offsets
    r = cfg.reset_y_max
    draw.polygon(view.rect(env.bay_x + lo, -r, env.bay_x + hi, r), outline=RESET_SET, width=1)

    # the bay's floor markings: the target pose's platform-size box, like a parking spot
    lx, uy, alpha = env.target_pose
    spot = view.points(box_corners(lx, uy, alpha, cfg.platform_length, cfg.platform_width))
    draw.line([*spot, spot[0]], fill=MARKING, width=MARKING_PX, joint="curve")

    # walls
    for x0, y0, x1, y1 in env.world.walls:
        draw.line([view.px(x0, y0), view.px(x1, y1)], fill=WALL, width=WALL_PX)

    # the platform, with a triangle at its front so the heading is visible
    s = env.state
    draw.polygon(
        view.points(box_corners(s.x, s.y, s.theta, cfg.platform_length, cfg.platform_width)),
        fill=PLATFORM,
    )
    c, sn = math.cos(s.theta), math.sin(s.theta)
    hl, hw = cfg.platform_length / 2, cfg.platform_width / 2
    tip = (s.x + c * hl, s.y + sn * hl)
    base = hl - min(0.8, cfg.platform_length / 3)
    left = (s.x + c * base - sn * hw * 0.6, s.y + sn * base + c * hw * 0.6)
    right = (s.x + c * base + sn * hw * 0.6, s.y + sn * base - c * hw * 0.6)
    draw.polygon(view.points([tip, left, right]), fill=FRONT)

    # lidar echoes: small red squares, set directly in the pixel array (fast for 1000s of rays)
    rgb = np.asarray(image).copy()
    echoes = echo_points(env)
    if len(echoes):
        cols, rows = view.px(echoes[:, 0], echoes[:, 1])
        cols, rows = np.rint(cols).astype(np.intp), np.rint(rows).astype(np.intp)
        k = ECHO_HALF_PX
        for dr in range(-k, k + 1):
            for dc in range(-k, k + 1):
                rr, cc = rows + dr, cols + dc
                ok = (rr >= 0) & (rr < view.height) & (cc >= 0) & (cc < view.width)
                rgb[rr[ok], cc[ok]] = ECHO
    return rgb


def image_size(cfg: EnvConfig) -> tuple[int, int]:
    """(height, width) in pixels of `render_rgb` for an env with this configuration."""
    view = View(cfg)
    return view.height, view.width
