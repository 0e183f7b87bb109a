"""`srrl ros2 check`'s fit of the robot's scan to the world at its pose (services/ros2/fit.py):
a frame origin off sideways or turned, which keeps the pose inside the corridor and so passed
every other check, is warned of; the right one, and a few things in the corridor, are not."""

from __future__ import annotations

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


def test_a_pose_off_sideways_or_turned_inside_the_corridor_is_warned_of():
    for believed in ((-2.0, 0.6, 0.0), (-2.0, 0.2, 0.0), (-2.0, 0.0, 0.15)):
        agree, warning = fit((-2.0, 0.0, 0.0), believed)
        assert warning is not None and "bay.frame_origin" in warning, (believed, agree)
        assert f"{agree['off']} of the robot's {agree['echoes']} echoes" in warning


def test_no_echo_at_all_says_nothing():
    agree, warning = fit((-2.0, 0.0, 0.0), (-2.0, 0.6, 0.0), lambda d: d.fill(-1.0))
    assert agree["echoes"] == 0 and agree["share_off"] is None and warning is None
