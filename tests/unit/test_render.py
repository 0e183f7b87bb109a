"""The bird's-eye renderer (shared/env/render.py) and `srrl render` (shared/cli/figures.py)."""

from __future__ import annotations

import logging
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from shared import cli
from shared.cli import figures
from shared.env import PRESETS, ChargingBayEnv
from shared.env import render as R

REPO = Path(__file__).resolve().parents[2]
RAYS = {"paper": 300, "carenv": 629}


def _env(preset: str, seed: int = 0, **overrides) -> ChargingBayEnv:
    env = ChargingBayEnv(preset, render_mode="rgb_array", **overrides)
    env.reset(seed=seed)
    return env


def _colour_mask(rgb: np.ndarray, colour: tuple[int, int, int]) -> np.ndarray:
    return np.all(rgb == np.array(colour, np.uint8), axis=-1)


def _pixel(cfg, x: float, y: float) -> tuple[int, int]:
    """(row, column) of a world point."""
    col, row = R.View(cfg).px(x, y)
    return round(row), round(col)


def _distance_to_walls(points: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """Euclidean distance of each (x, y) point to the nearest wall segment."""
    a, b = walls[:, :2], walls[:, 2:]
    ab = b - a
    ap = points[:, None, :] - a[None]
    t = np.clip(np.sum(ap * ab, -1) / np.sum(ab * ab, -1), 0.0, 1.0)
    nearest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - nearest, axis=-1).min(axis=1)


# --- the renderer --------------------------------------------------------------------------------
@pytest.mark.parametrize("preset", PRESETS)
def test_render_shape_dtype_and_size(preset):
    env = _env(preset)
    assert env.lidar.n_rays == RAYS[preset]
    rgb = env.render()
    cfg = env.cfg
    height = round((2 * cfg.corridor_half_width + cfg.bay_depth) * R.SCALE) + 2 * R.MARGIN
    width = round((cfg.corridor_x_max - cfg.corridor_x_min) * R.SCALE) + 2 * R.MARGIN
    assert rgb.dtype == np.uint8
    assert rgb.shape == (height, width, 3) == (*R.image_size(cfg), 3)
    assert R.render_rgb(env).shape == rgb.shape


@pytest.mark.parametrize("preset", PRESETS)
def test_echoes_are_red_dots_on_the_walls(preset):
    env = _env(preset, lidar_noise_std=0.0)
    rgb = env.render()
    red = _colour_mask(rgb, R.ECHO)
    assert red.sum() > 0
    # every echo's own pixel is red ...
    echoes = R.echo_points(env)
    assert len(echoes) == int(np.sum(env.distances >= 0)) > 0
    for x, y in echoes:
        assert red[_pixel(env.cfg, x, y)]
    # ... and every red pixel lies on a wall, within the dot's size and a pixel's rounding
    rows, cols = np.nonzero(red)
    world = np.stack(
        (
            env.cfg.corridor_x_min + (cols - R.MARGIN) / R.SCALE,
            env.cfg.corridor_half_width + env.cfg.bay_depth - (rows - R.MARGIN) / R.SCALE,
        ),
        axis=1,
    )
    slack = (R.ECHO_HALF_PX + 1) * math.sqrt(2) / R.SCALE
    assert _distance_to_walls(world, env.world.walls).max() <= slack


@pytest.mark.parametrize("preset", PRESETS)
def test_platform_is_drawn_at_its_pose_with_its_front_marked(preset):
    env = _env(preset, seed=3)
    s, cfg = env.state, env.cfg
    rgb = env.render()
    assert tuple(rgb[_pixel(cfg, s.x, s.y)]) == R.PLATFORM
    hl = cfg.platform_length / 2
    c, sn = math.cos(s.theta), math.sin(s.theta)
    front = _pixel(cfg, s.x + c * (hl - 0.25), s.y + sn * (hl - 0.25))
    back = _pixel(cfg, s.x - c * (hl - 0.25), s.y - sn * (hl - 0.25))
    assert tuple(rgb[front]) == R.FRONT
    assert tuple(rgb[back]) == R.PLATFORM


def test_image_y_axis_points_up_and_the_bay_is_on_top():
    env = ChargingBayEnv("paper", render_mode="rgb_array")
    cfg = env.cfg
    rows = {}
    for y in (1.0, -1.0):
        env.reset(seed=0, options={"bay_x": -10.0, "pose": (5.0, y, 0.0)})
        rows[y] = np.nonzero(_colour_mask(env.render(), R.PLATFORM))[0].mean()
    assert rows[1.0] < rows[-1.0]
    rgb = env.render()
    inside_bay = _pixel(cfg, -10.0 + 1.0, cfg.corridor_half_width + 1.0)
    beside_bay = _pixel(cfg, -10.0 - 1.0, cfg.corridor_half_width + 1.0)
    assert tuple(rgb[inside_bay]) == R.FLOOR
    assert tuple(rgb[beside_bay]) == R.BACKGROUND
    lx, uy, _ = env.target_pose  # the parking spot's far edge is a white marking
    assert tuple(rgb[_pixel(cfg, lx, uy + cfg.platform_width / 2)]) == R.MARKING


def test_render_mode_none_returns_none():
    env = ChargingBayEnv("paper")
    env.reset(seed=0)
    assert env.render() is None


def test_render_before_reset_is_a_clear_error():
    with pytest.raises(RuntimeError, match="reset"):
        R.render_rgb(ChargingBayEnv("paper", render_mode="rgb_array"))


# --- the CLI, in process -----------------------------------------------------------------------
def test_cli_presets_match_the_env():
    assert figures.PRESETS == PRESETS


def test_cli_render_in_process_writes_the_envs_image(tmp_path, caplog):
    caplog.set_level(logging.INFO, logger="srrl")
    out = tmp_path / "sub" / "bay.png"
    argv = ["render", "--preset", "carenv", "--seed", "1", "--steps", "5", "--out", str(out)]
    assert cli.main(argv) == 0
    env = _env("carenv", seed=1)
    for _ in range(5):
        env.step(figures.RENDER_ACTION)
    with Image.open(out) as im:  # same seed, same steps: the very same picture
        np.testing.assert_array_equal(np.asarray(im.convert("RGB")), env.render())
    assert any("wrote" in r.getMessage() and str(out) in r.getMessage() for r in caplog.records)


def test_cli_render_stops_when_the_episode_ends(tmp_path, caplog):
    caplog.set_level(logging.INFO, logger="srrl")
    assert (
        cli.main(["render", "--seed", "0", "--steps", "10000", "--out", str(tmp_path / "b.png")])
        == 0
    )
    assert any(
        "terminated" in r.getMessage() or "truncated" in r.getMessage() for r in caplog.records
    )


@pytest.mark.parametrize(
    "argv",
    [
        [],
        ["nope"],
        ["render", "--preset", "nope"],
        ["render", "--seed", "x"],
        ["render", "--steps", "-1"],
        ["render", "--bogus"],
    ],
)
def test_cli_bad_arguments_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2
    assert "error:" in capsys.readouterr().err


def test_cli_version(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.startswith("srrl ")


# --- the CLI, as a real process ----------------------------------------------------------------
def _console_script() -> str:
    beside = Path(sys.executable).parent / "srrl"
    found = str(beside) if beside.exists() else shutil.which("srrl")
    assert found, "the `srrl` console script is not installed (pip install -e .)"
    return found


def _check_png(path: Path) -> None:
    expected = R.image_size(_env("paper").cfg)
    with Image.open(path) as im:
        assert im.format == "PNG"
        assert (im.height, im.width) == expected
        assert np.asarray(im.convert("RGB")).shape == (*expected, 3)


@pytest.mark.timeout(120)
def test_python_m_shared_cli_render(tmp_path):
    out = tmp_path / "bay.png"
    cmd = [sys.executable, "-m", "shared.cli", "render", "--seed", "0", "--out", str(out)]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=110)
    assert proc.returncode == 0, proc.stderr
    assert "wrote" in proc.stderr
    _check_png(out)


@pytest.mark.timeout(120)
def test_console_script_render_default_out(tmp_path):
    cmd = [_console_script(), "render", "--seed", "0", "--steps", "20"]
    proc = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=110)
    assert proc.returncode == 0, proc.stderr
    _check_png(tmp_path / "bay.png")


@pytest.mark.timeout(120)
@pytest.mark.parametrize("how", ["module", "script"])
def test_bad_preset_exits_2(how, tmp_path):
    head = [sys.executable, "-m", "shared.cli"] if how == "module" else [_console_script()]
    cmd = [*head, "render", "--preset", "nope", "--out", str(tmp_path / "x.png")]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=110)
    assert proc.returncode == 2
    assert "invalid choice: 'nope'" in proc.stderr
    assert not (tmp_path / "x.png").exists()
