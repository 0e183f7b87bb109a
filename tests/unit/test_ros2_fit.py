"""`srrl ros2 check`'s fit of the robot's scan to the world at its pose (services/ros2/fit.py):
a frame origin off sideways or turned, which keeps the pose inside the corridor and so passed
every other check, is warned of; the right one, and a few things in the corridor, are not."""

from __future__ import annotations

import numpy as np
import pytest

from services.ros2.fit import disagreement, scan_vs_world
from shared.env.charging_bay import ChargingBayEnv


def fit(true_pose, believed_pose, edit=None):
    env = ChargingBayEnv()
    env.reset(options={"bay_x": -10.0})
    d, _ = env.lidar.scan(*true_pose, env.world.walls, None)  # what the robot's lidar sees
    if edit is not None:
        edit(d)
    agree = scan_vs_world(env, believed_pose, d)
    return agree, disagreement(agree)


def test_the_right_pose_fits_and_a_few_things_in_the_corridor_are_no_warning():
    agree, warning = fit((-2.0, 0.0, 0.0), (-2.0, 0.0, 0.0))
    assert agree["off"] == 0 and agree["median_abs_m"] == 0.0 and warning is None

    def people(d):  # a tenth of the rays meet someone 1 m away; a blind sector reads no echo
        d[::10], d[100:140] = 1.0, -1.0

    agree, warning = fit((-2.0, 0.0, 0.0), (-2.0, 0.0, 0.0), people)
    assert 0.05 < agree["share_off"] < 0.2 and warning is None


def test_walls_read_a_little_short_everywhere_are_no_misplacement():
    """Resampling keeps the nearest of a sector's bins: a noisy lidar with fine bins reads every
    wall short (a review measured a median |Δ| of 0.17 m at 0.1° bins, σ 0.1 m); a wrong pose
    puts one wall nearer and the other farther, which the spread about the median Δ tells."""
    rng = np.random.default_rng(0)

    def short(d):
        echo = d >= 0
        d[echo] += -0.17 + rng.normal(0.0, 0.03, echo.sum())

    agree, warning = fit((-2.0, 0.0, 0.0), (-2.0, 0.0, 0.0), short)
    assert agree["median_abs_m"] > 0.15 and agree["spread_m"] < 0.05 and warning is None


def test_a_pose_off_sideways_or_turned_inside_the_corridor_is_warned_of():
    for believed in ((-2.0, 0.6, 0.0), (-2.0, 0.2, 0.0), (-2.0, 0.0, 0.15)):
        agree, warning = fit((-2.0, 0.0, 0.0), believed)
        assert warning is not None and "bay.frame_origin" in warning, (believed, agree)
        assert f"{agree['off']} of the robot's {agree['echoes']} echoes" in warning


def test_no_echo_at_all_says_nothing():
    agree, warning = fit((-2.0, 0.0, 0.0), (-2.0, 0.6, 0.0), lambda d: d.fill(-1.0))
    assert agree["echoes"] == 0 and agree["share_off"] is None and warning is None


def test_the_pose_the_scan_fits_best_and_the_frame_origin_that_gives_it():
    """From a pose read 0.5 m off sideways and turned, 1 m off along the corridor near the
    bay, or right: the search finds the robot's true pose, and the frame origin under which the
    odometry's reading is that pose (a round trip through motion.Frame)."""
    import math

    from services.ros2.fit import best_pose, better_origin, origin_for
    from services.ros2.motion import Frame

    env = ChargingBayEnv()
    env.reset(options={"bay_x": -10.0})
    cases = [((-2.0, 0.0, 0.0), (-2.0, 0.5, 0.1)), ((-7.0, 0.3, 0.2), (-6.0, 0.3, 0.2))]
    for true, read in cases:
        d, _ = env.lidar.scan(*true, env.world.walls, None)
        assert best_pose(env, read, d) == pytest.approx(true, abs=0.03)
    d, _ = env.lidar.scan(-7.0, 0.8, -3.13, env.world.walls, None)  # read 3.10: across ±π
    assert best_pose(env, (-7.0, 0.8, 3.10), d) == pytest.approx((-7.0, 0.8, -3.13), abs=0.03)
    truth, wrong = (5.0, -2.0, 0.3), (5.0, -2.5, 0.35)  # frame origins, in the odometry's frame
    c, s = math.cos(truth[2]), math.sin(truth[2])
    odom = (5.0 + c * -2.0, -2.0 + s * -2.0, truth[2])  # the robot at (-2, 0, 0) in the corridor
    read = Frame(wrong).to_corridor(*odom)
    assert origin_for(wrong, read, (-2.0, 0.0, 0.0)) == pytest.approx(truth, abs=1e-9)
    d, _ = env.lidar.scan(-2.0, 0.0, 0.0, env.world.walls, None)
    better = better_origin(env, wrong, read, d, scan_vs_world(env, read, d))
    assert better is not None and better["off"] == 0 and better["off_at_pose"] > 100
    assert better["frame_origin"] == pytest.approx(truth, abs=0.03)
    right = (-2.0, 0.0, 0.0)
    # the right origin: nothing fits better
    assert better_origin(env, truth, right, d, scan_vs_world(env, right, d)) is None
