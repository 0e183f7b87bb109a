"""A real lidar's scan in the env's lidar layout (shared/env/scan.py), and the env's judgement
of a measured state (`ChargingBayEnv.measure`): the simulator's own numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.env import ChargingBayEnv
from shared.env.scan import NO_ECHO, covered_rays, resample

POSE = {"bay_x": -10.0, "pose": [-4.0, 1.0, 0.3]}


def scans(n_fine: int = 3607):  # no fine ray on a sector boundary
    """The env's own rays at POSE, and a fine scan of the same world from the same point."""
    env = ChargingBayEnv("paper", lidar_noise_std=0.0)
    env.reset(seed=1, options=POSE)
    fine = ChargingBayEnv("paper", lidar_noise_std=0.0, lidar_rays=n_fine)
    fine.reset(seed=1, options=POSE)
    return env, fine


def test_a_fine_scan_of_the_same_world_gives_the_envs_rays_on_the_safe_side():
    env, fine = scans()
    ang, d_fine = fine.lidar.angles, fine.distances
    ranges = np.where(d_fine >= 0, d_fine, np.inf)  # ROS: inf where nothing is in range
    got = resample(ranges, ang[0], ang[1] - ang[0], 0.05, 30.0, env.lidar.angles, 10.0)
    want, half = env.distances, math.pi / env.lidar.n_rays
    for k, phi in enumerate(env.lidar.angles):  # the nearest fine echo within the sector
        diff = np.abs(np.angle(np.exp(1j * (ang - phi))))
        sector = d_fine[(diff <= half + 1e-9) & (d_fine >= 0)]
        assert got[k] == pytest.approx(sector.min() if sector.size else NO_ECHO, rel=1e-12), k
    both = (want >= 0) & (got >= 0)
    assert np.all(got[both] <= want[both] + 1e-9)  # never farther than the env's own ray
    assert np.mean((want >= 0) == (got >= 0)) > 0.99  # echoes where the env has them
    close = np.abs(got[both] - want[both]) <= want[both] * math.tan(2 * half) + 0.01
    assert np.mean(close) > 0.9  # within the angular resolution, but at grazing walls


def test_invalid_bins_are_no_echo_and_too_close_ones_the_nearest():
    """NaN, +inf (nothing in range), 0 and readings outside [range_min, range_max]: no echo.
    −inf is REP 117's "too close to the sensor to quantify": an obstacle at range_min, never free
    space (it was dropped as no echo, so the policy saw nothing where the obstacle was nearest)."""
    rays = np.linspace(-math.pi, math.pi, 8, endpoint=False)
    ranges = [np.nan, np.inf, -np.inf, 0.01, 50.0, 2.0, 0.0, 2.0]
    got = resample(ranges, -math.pi, 2 * math.pi / 8, 0.1, 30.0, rays, 10.0)
    assert got.tolist() == [NO_ECHO, NO_ECHO, 0.1, NO_ECHO, NO_ECHO, 2.0, NO_ECHO, 2.0]
    only_close = np.full(360, np.inf)
    only_close[180] = -np.inf
    got = resample(only_close, -math.pi, 2 * math.pi / 360, 0.0, 30.0, rays, 10.0)
    assert sorted(got.tolist()) == [NO_ECHO] * 7 + [0.0]  # range_min 0: at the lidar itself
    assert resample([], 0.0, 0.1, 0.1, 10.0, rays, 10.0).tolist() == [NO_ECHO] * 8
    beyond = resample([12.0] * 8, -math.pi, 2 * math.pi / 8, 0.1, 30.0, rays, 10.0)
    assert beyond.tolist() == [NO_ECHO] * 8  # past the env's lidar range


def test_negative_increments_partial_scans_and_the_mounting():
    rays = np.linspace(-math.pi, math.pi, 4, endpoint=False)  # back, right, front, left
    # counter-clockwise from +π/2 down to −π/2 (right): a partial scan, reversed order
    got = resample([1.0, 2.0, 3.0], math.pi / 2, -math.pi / 2, 0.1, 30.0, rays, 10.0)
    assert got.tolist() == [NO_ECHO, 3.0, 2.0, 1.0]
    # mounted 0.5 m ahead of the pose, looking backwards: its "ahead" is the platform's back
    got = resample([1.5], 0.0, 0.1, 0.1, 30.0, rays, 10.0, mount=(0.5, 0.0, math.pi))
    assert got[0] == pytest.approx(1.0) and got[1:].tolist() == [NO_ECHO] * 3


def test_measure_is_step_for_the_same_state():
    env = ChargingBayEnv("paper", lidar_noise_std=0.0)
    env.reset(seed=3)
    for action in ([0.2, 0.5], [-1.0, 1.0], [0.0, -0.3]):
        obs, reward, terminated, _, info = env.step(action)
        s, d = env.state, env.distances.copy()
        m_obs, m_reward, m_term, m_info = env.measure((s.x, s.y, s.theta), s.v, s.beta, d)
        np.testing.assert_array_equal(m_obs, obs)
        assert (m_reward, m_term) == (reward, terminated)
        assert m_info.keys() == info.keys()
        for key, value in info.items():
            np.testing.assert_array_equal(m_info[key], value, err_msg=key)


def test_measure_a_bumper_or_an_echo_at_the_hull_is_a_collision():
    env = ChargingBayEnv("paper", lidar_noise_std=0.0)
    env.reset(seed=0, options={"bay_x": -10.0, "pose": [8.5, 0.0, 0.0]})
    far = np.full(env.lidar.n_rays, 5.0)
    _, reward, terminated, info = env.measure((8.5, 0.0, 0.0), 0.0, 0.0, far)
    assert not terminated and not info["collision"] and info["in_reset_set"]
    _, reward, terminated, info = env.measure((8.5, 0.0, 0.0), 0.0, 0.0, far, bumper=True)
    assert terminated and info["collision"] and reward == env.cfg.collision_reward
    near = far.copy()
    near[0] = 0.5  # inside the hull behind the platform (half length 1.905 m)
    _, _, terminated, info = env.measure((8.5, 0.0, 0.0), 0.0, 0.0, near)
    assert terminated and info["collision"] and info["cost"] == 1.0


def test_rays_no_bin_falls_in_are_counted():
    """The env's 300 rays (1.2° apart): a 0.5° scan over 360° covers them all; a 2° one every
    other ray or so; a 270° field of view leaves the rear quarter blind."""
    rays = ChargingBayEnv("paper").lidar.angles
    assert covered_rays(720, -math.pi, math.radians(0.5), rays) == 300
    assert covered_rays(180, -math.pi, math.radians(2.0), rays) == 180
    assert covered_rays(1080, -0.75 * math.pi, math.radians(0.25), rays) == 225
    assert covered_rays(1080, 0.75 * math.pi, -math.radians(0.25), rays) == 225  # reversed
    assert covered_rays(0, 0.0, 0.1, rays) == 0


def test_rays_over_less_than_a_circle_see_nothing_from_behind_their_fan():
    """A site's env with rays over the front half only: a full-circle scan's bins behind the fan
    had been folded into the first ray (an echo no ray of the fan looks at, and a phantom
    obstacle at its edge). They are dropped; bins within half a step of the fan still count."""
    front = np.linspace(-math.pi / 2, math.pi / 2, 181)  # 1° apart
    inc = math.radians(0.5)
    directions = -math.pi + inc * np.arange(720)
    ranges = np.where(np.abs(directions) < math.radians(90.6), 3.0, 1.0)  # behind: 1 m
    out = resample(ranges, -math.pi, inc, 0.05, 30.0, front, 10.0)
    assert (out == 3.0).all()
    assert covered_rays(720, -math.pi, inc, front) == 181
    behind = resample(np.full(90, 1.0), 0.75 * math.pi, math.radians(1.0), 0.05, 30.0, front, 10)
    assert (behind == NO_ECHO).all() and covered_rays(90, 0.75 * math.pi, 0.0175, front) == 0
