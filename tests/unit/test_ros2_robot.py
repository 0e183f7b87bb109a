"""The ROS 2 driver's core without a bus (services/ros2/robot.py): the corridor frame, an action
through the simulator's own models, and the zero-command rules."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.ros2.motion import Drive, Frame, Reach, yaw_of
from services.ros2.robot import ZERO, Ros2Robot, Sensors
from shared.config.site import Site
from shared.env.charging_bay import ChargingBayEnv
from shared.env.kinematics import accelerate, steer
from shared.runtime.driver import NotStarted
from shared.transport.messages import Command, Observation, decode


class Q:
    def __init__(self, yaw: float):
        self.x = self.y = 0.0
        self.z, self.w = math.sin(yaw / 2), math.cos(yaw / 2)


def test_yaw_of_a_quaternion_and_the_corridor_frame():
    assert yaw_of(Q(0.7)) == pytest.approx(0.7)
    f = Frame((5.0, -2.0, math.pi / 2))
    x, y, th = f.to_corridor(5.0, 1.0, math.pi / 2 + 0.1)  # 3 m along the frame's x axis
    assert (x, y, th) == pytest.approx((3.0, 0.0, 0.1))


def test_an_action_means_what_it_meant_in_simulation():
    env = ChargingBayEnv()
    site = Site(platform={"max_speed": 10.0, "max_yaw_rate": 10.0, "wheelbase": 2.4})
    drive = Drive(env.cfg, site)
    v, omega, beta = drive.command(np.array([1.0, 1.0]), 1.0)
    assert beta == pytest.approx(steer(0.0, 1.0, env.cfg))
    assert v == pytest.approx(accelerate(1.0, 1.0, env.cfg))
    sign = 1.0 if env.cfg.steer_axle == "front" else -1.0
    assert omega == pytest.approx(sign * v * math.tan(beta) / 2.4)
    slow = Drive(env.cfg, Site(platform={"max_speed": 0.2, "max_yaw_rate": 0.1}))
    v, omega, _ = slow.command(np.array([1.0, 1.0]), 3.0)
    assert v == 0.2 and abs(omega) <= 0.1  # the site's limits


def fresh(env: ChargingBayEnv, now: float) -> Sensors:
    s = Sensors(distances=np.full(env.lidar.n_rays, -1.0), scan_at=now, pose=(-2.0, 0.0, 0.0),
                pose_at=now)  # fmt: skip
    return s


def cmd(kind: str, seq: int, action=None) -> Command:
    a = None if action is None else np.asarray(action, np.float32)
    return Command(robot="r0", seq=seq, kind=kind, action=a)


def test_zeros_before_start_while_stale_and_after_the_deadman():
    env = ChargingBayEnv()
    env.reset(options={"bay_x": -10.0})
    robot = Ros2Robot("r0", env, Drive(env.cfg, Site()), stale_s=0.25)
    s = fresh(env, 0.0)
    assert robot.command_now(s, 0.0) == ZERO
    for kind, action in (("step", [0.0, 1.0]), ("hold", None)):  # before start: part of a
        with pytest.raises(NotStarted):  # recovery (a warning in the log), no error
            robot.handle(cmd(kind, 1, action), s, 0.0)
    obs = decode(robot.handle(cmd("start", 1), s, 0.0), Observation)
    with pytest.raises(ValueError) as bad:
        robot.handle(cmd("step", 2, [3.0, 1.0]), s, 0.0)  # out of range: a bad command
    assert not isinstance(bad.value, NotStarted)
    assert obs.seq == 1 and obs.kind == "start"
    assert robot.handle(cmd("step", 2, [0.5, 1.0]), s, 0.01) is None  # answered a tick later
    assert robot.command_now(s, 0.02) != ZERO
    reply = decode(robot.finish_step(s, 0.05), Observation)
    assert reply.seq == 2 and robot.steps == 1
    assert robot.handle(cmd("step", 2, [0.5, 1.0]), s, 0.06) is not None  # a resend: same reply
    assert robot.steps == 1
    assert robot.command_now(s, 0.5) == ZERO and robot.stale_stops == 1  # the scan is 0.5 s old
    robot.handle(cmd("step", 3, [0.5, 1.0]), fresh(env, 0.6), 0.6)
    assert robot.command_now(fresh(env, 0.6), 0.6) != ZERO
    robot.stop()  # the deadman
    assert robot.command_now(fresh(env, 0.7), 0.7) == ZERO and robot.pending is None
    robot.handle(cmd("hold", 4), fresh(env, 0.8), 0.8)
    assert robot.command_now(fresh(env, 0.8), 0.8) == ZERO


def test_a_stale_reading_answers_nothing():
    env = ChargingBayEnv()
    env.reset(options={"bay_x": -10.0})
    robot = Ros2Robot("r0", env, Drive(env.cfg, Site()), stale_s=0.25)
    assert robot.handle(cmd("start", 1), Sensors(), 0.0) is None  # no scan yet: no guess
    assert robot.why_stale == "no scan yet" and not robot.started


def test_a_speed_topic_of_its_own_is_watched_as_the_scan_and_the_pose():
    """With `ros2.speed`, a minute-old speed was used as fresh, and one that never came was 0:
    the readings are stale (zeros to the base, no observation) until it comes and once it ages."""
    env = ChargingBayEnv()
    env.reset(options={"bay_x": -10.0})
    s = Sensors.of(Site(ros2={"speed": "/wheel_odom"}))
    s.distances, s.scan_at, s.pose, s.pose_at = fresh(env, 0.0).distances, 0.0, (-2.0, 0, 0), 0.0
    assert s.stale(0.1, 0.25) == "no speed yet"
    s.speed, s.speed_at = 0.45, 0.0
    assert s.stale(0.1, 0.25) is None
    s.scan_at = s.pose_at = 60.0
    assert s.stale(60.1, 0.25) == "the speed is 60.10 s old"
    assert Sensors.of(Site()).speed_at is None  # the speed comes with the pose: no third clock


def test_an_outage_of_the_readings_needs_a_new_start_and_a_step_chosen_before_never_runs():
    """Readings stale for `outage_s` while started (the robot's router restarted, its Wi-Fi
    gone): the driver counts an epoch (its heartbeat says it: the supervisor starts it again),
    and the step resent since the outage began is refused, not run where the robot is now.
    A shorter blip is only zeros, and its beginning and end are logged once each."""
    env = ChargingBayEnv()
    env.reset(options={"bay_x": -10.0})
    robot = Ros2Robot("r0", env, Drive(env.cfg, Site()), stale_s=0.25, outage_s=1.0)
    robot.handle(cmd("start", 1), fresh(env, 0.0), 0.0)
    robot.handle(cmd("step", 2, [0.5, 1.0]), fresh(env, 0.0), 0.0)
    decode(robot.finish_step(fresh(env, 0.05), 0.05), Observation)
    old = fresh(env, 0.1)  # the last readings before a blip of 0.5 s
    assert robot.command_now(old, 0.5) == ZERO and robot.epoch == 0
    robot.command_now(fresh(env, 0.6), 0.6)  # fresh again (the deadman ends the old step)
    assert [lvl for lvl, _ in robot.news] == ["warning", "info"] and robot.started
    robot.news.clear()
    assert robot.handle(cmd("step", 3, [0.5, 1.0]), old, 1.0) is None  # stale: unanswered
    assert robot.command_now(old, 1.9) == ZERO and robot.epoch == 0  # (seen stale since 1.0)
    assert robot.command_now(old, 2.0) == ZERO and robot.epoch == 1 and not robot.started
    assert "outage" in robot.news[-1][1] and robot.pending is None
    with pytest.raises(ValueError, match="outage"):  # the resend of step 3, fresh again
        robot.handle(cmd("step", 3, [0.5, 1.0]), fresh(env, 8.0), 8.0)
    assert robot.command_now(fresh(env, 8.0), 8.0) == ZERO
    assert decode(robot.handle(cmd("start", 4), fresh(env, 8.1), 8.1), Observation).seq == 4
    assert robot.handle(cmd("step", 5, [0.5, 1.0]), fresh(env, 8.2), 8.2) is None
    assert robot.command_now(fresh(env, 8.2), 8.2) != ZERO  # driving again after the start


def test_a_step_resent_after_a_short_staleness_is_answered_not_driven_again():
    """Each seq at most once: a step driven, then stopped by a stale scan (or the deadman), and
    resent by the supervisor, is answered from the readings now — its steering not integrated
    twice, the base not driven for it again."""
    env = ChargingBayEnv()
    env.reset(options={"bay_x": -10.0})
    robot = Ros2Robot("r0", env, Drive(env.cfg, Site()), stale_s=0.25, outage_s=1.0)
    robot.handle(cmd("start", 1), fresh(env, 0.0), 0.0)
    robot.handle(cmd("step", 2, [1.0, 1.0]), fresh(env, 0.0), 0.05)
    beta = robot.drive.beta
    assert robot.command_now(fresh(env, 0.0), 0.1) != ZERO and beta != 0.0
    assert robot.finish_step(fresh(env, 0.0), 0.3) is None  # stale: unanswered, stopped
    robot.stop()  # the deadman meanwhile
    assert robot.handle(cmd("step", 2, [1.0, 1.0]), fresh(env, 0.6), 0.6) is None  # the resend
    assert robot.drive.beta == beta and robot.command_now(fresh(env, 0.6), 0.6) == ZERO
    reply = decode(robot.finish_step(fresh(env, 0.65), 0.65), Observation)
    assert reply.seq == 2 and robot.steps == 1
    assert robot.handle(cmd("step", 3, [1.0, 1.0]), fresh(env, 0.7), 0.7) is None
    assert robot.command_now(fresh(env, 0.7), 0.7) != ZERO  # the next step drives


def test_a_new_start_numbers_anew_so_an_earlier_steps_number_is_driven():
    """A driver that outlives its supervisor meets a later step with a number it applied
    before: after `start` that is a new step, driven, not answered from the old one."""
    env = ChargingBayEnv()
    env.reset(options={"bay_x": -10.0})
    robot = Ros2Robot("r0", env, Drive(env.cfg, Site()), stale_s=0.25)
    robot.handle(cmd("start", 1), fresh(env, 0.0), 0.0)
    robot.handle(cmd("step", 2, [1.0, 1.0]), fresh(env, 0.0), 0.0)
    robot.finish_step(fresh(env, 0.05), 0.05)
    robot.replies = type(robot.replies)()  # a new supervisor's numbering (its own seqs)
    robot.handle(cmd("start", 1), fresh(env, 0.1), 0.1)
    robot.handle(cmd("step", 2, [1.0, -1.0]), fresh(env, 0.1), 0.15)
    assert robot.command_now(fresh(env, 0.15), 0.15) != ZERO and robot.pending.seq == 2


def test_a_pose_beyond_the_walls_is_never_an_observation():
    """The env has no wall beside the corridor to collide with: a frame origin off sideways
    trained 150 steps on poses 6 m outside it. Such a pose (the whole robot past a wall) is
    unusable as a stale one; a robot in its bay's recess is where it may be."""
    env = ChargingBayEnv()
    env.reset(options={"bay_x": -10.0})
    robot = Ros2Robot("r0", env, Drive(env.cfg, Site()), stale_s=0.25)
    outside = fresh(env, 0.0)
    outside.pose = (-2.0, -6.0, 0.0)
    assert robot.handle(cmd("start", 1), outside, 0.0) is None and not robot.started
    assert "beyond the walls" in robot.why_stale
    parked = fresh(env, 0.1)
    parked.pose = (-6.0, env.cfg.target_y, 0.0)  # the env's own target, in the recess
    assert decode(robot.handle(cmd("start", 1), parked, 0.1), Observation).seq == 1


def test_a_pose_that_jumps_needs_a_new_start_and_no_transition_spans_it():
    """A localisation that relocalises (AMCL), an odometry that restarts, a robot carried: while
    the base drives the steps, the pose moves farther than it can drive in the time between.
    That is as an outage (a new epoch, the step under way never answered, a resend refused).
    Motion within the base's reach, bunched samples, a slow pose stream and a robot moved
    while held (a hard reset's human) are not jumps."""
    env = ChargingBayEnv()
    env.reset(options={"bay_x": -10.0})
    site = Site()  # 0.5 m/s, 1 rad/s; slack 0.3 m, 0.5 rad
    robot = Ros2Robot("r0", env, Drive(env.cfg, site), 0.25, 1.0, Reach(env.cfg, site))

    def at(now: float, x: float, yaw: float = 0.0, stamp: float = 0.0) -> Sensors:
        s = fresh(env, now)
        s.pose, s.pose_stamp = (x, 0.0, yaw), stamp
        return s

    robot.handle(cmd("start", 1), at(0.0, -2.0), 0.0)
    robot.handle(cmd("step", 2, [0.5, 1.0]), at(0.0, -2.0), 0.0)
    for i, x in enumerate((-1.9, -1.8), start=1):  # 0.1 m per 0.05 s (2 m/s: the slack)
        assert robot.command_now(at(0.05 * i, x), 0.05 * i) != ZERO
    # two samples 0.01 s apart by arrival, 0.2 s by their stamps: bunched, no jump
    robot.command_now(at(0.20, -1.8, stamp=10.0), 0.20)
    robot.command_now(at(0.21, -1.55, stamp=10.2), 0.21)
    robot.command_now(at(1.2, -1.1, yaw=0.9), 1.2)  # 1 s without a pose (the outage's limit)
    assert robot.jumps == 0 and robot.epoch == 0 and robot.started
    robot.finish_step(at(1.2, -1.1, 0.9), 1.2)
    robot.handle(cmd("step", 3, [0.5, 1.0]), at(1.25, -1.1, 0.9), 1.25)
    assert robot.command_now(at(1.25, -1.1, 0.9), 1.25) != ZERO
    assert robot.command_now(at(1.3, -0.5, 0.9), 1.3) == ZERO  # 0.6 m in 0.05 s: a jump
    assert robot.jumps == 1 and robot.epoch == 1 and not robot.started
    assert robot.pending is None and "jumped 0.60 m in 0.05 s" in robot.news[-1][1]
    assert robot.finish_step(at(1.35, -0.5, 0.9), 1.35) is None  # its transition: never
    with pytest.raises(ValueError, match="jump"):  # the supervisor's resend of step 3
        robot.handle(cmd("step", 3, [0.5, 1.0]), at(1.4, -0.5, 0.9), 1.4)
    assert decode(robot.handle(cmd("start", 4), at(1.5, -0.5, 0.9), 1.5), Observation).seq == 4
    robot.handle(cmd("step", 5, [0.5, 1.0]), at(1.5, -0.5, 0.9), 1.5)
    robot.command_now(at(1.55, -0.5, -0.1), 1.55)  # turned 1 rad in 0.05 s: a jump too
    assert robot.jumps == 2 and robot.epoch == 2 and "heading jumped" in robot.news[-1][1]
    # held for a hard reset, the robot carried 3 m and turned: the reset takes it as it is
    robot.handle(cmd("start", 6), at(1.6, -0.5, -0.1), 1.6)
    robot.handle(cmd("hold", 7), at(1.65, -0.5, -0.1), 1.65)
    robot.command_now(at(1.7, 2.5, 1.0), 1.7)
    assert decode(robot.handle(cmd("reset", 8), at(1.75, 2.5, 1.0), 1.75), Observation).seq == 8
    robot.handle(cmd("step", 9, [0.5, 1.0]), at(1.8, 2.5, 1.0), 1.8)
    assert robot.command_now(at(1.85, 2.5, 1.0), 1.85) != ZERO
    assert robot.jumps == 2 and robot.epoch == 2 and robot.started


def test_a_jump_first_seen_by_the_steps_answer_or_the_next_step_answers_neither():
    """The service answers a step (`finish_step`) before the tick's command, and a pose can come
    between one step's answer and the next step: whichever sees the jump first, no step is
    answered across it. So is a jump between a start and its first step (the transition
    begins at the start's observation)."""
    env = ChargingBayEnv()
    env.reset(options={"bay_x": -10.0})
    site = Site()

    def at(now: float, x: float) -> Sensors:
        s = fresh(env, now)
        s.pose = (x, 0.0, 0.0)
        return s

    for where in ("finish_step", "next step", "after start"):
        robot = Ros2Robot("r0", env, Drive(env.cfg, site), 0.25, 1.0, Reach(env.cfg, site))
        robot.handle(cmd("start", 1), at(0.0, -2.0), 0.0)
        if where == "after start":
            with pytest.raises(ValueError, match="jump"):
                robot.handle(cmd("step", 2, [0.5, 1.0]), at(0.05, -1.0), 0.05)
        else:
            robot.handle(cmd("step", 2, [0.5, 1.0]), at(0.0, -2.0), 0.0)
        if where == "finish_step":
            assert robot.finish_step(at(0.05, -1.0), 0.05) is None
        if where == "next step":
            assert decode(robot.finish_step(at(0.05, -2.0), 0.05), Observation).seq == 2
            with pytest.raises(ValueError, match="jump"):
                robot.handle(cmd("step", 3, [0.5, 1.0]), at(0.1, -1.0), 0.1)
            assert robot.finish_step(at(0.15, -1.0), 0.15) is None
        assert (robot.jumps, robot.epoch, robot.started, robot.pending) == (1, 1, False, None)
        assert robot.steps == (1 if where == "next step" else 0), where


def test_an_ackermann_cars_reach_turns_with_its_steering():
    env = ChargingBayEnv()
    car = Reach(env.cfg, Site(platform={"kind": "ackermann", "max_speed": 1.0, "wheelbase": 2.0}))
    assert car.yaw_rate == pytest.approx(math.tan(env.cfg.max_steer) / 2.0)
    assert car.jump((0, 0, 0), (0, 0, car.yaw_rate * 1.0 + 0.49), 1.0) is None
    assert "heading" in car.jump((0, 0, 0), (0, 0, car.yaw_rate * 1.0 + 0.51), 1.0)
    with pytest.raises(ValueError, match="jump_m"):
        Site(safety={"jump_m": 0.0})


def test_a_start_or_reset_whose_scan_does_not_fit_the_world_is_news_and_counted():
    """At a start or reset the robot stands: a scan that does not lie on the env's walls at the
    pose (an odometry drifted 0.5 m sideways over a long run) is a warning and counted; the
    start is answered all the same. A scan that fits is neither."""
    env = ChargingBayEnv()
    env.reset(options={"bay_x": -10.0})
    robot = Ros2Robot("r0", env, Drive(env.cfg, Site()), stale_s=0.25)
    seen, _ = env.lidar.scan(-2.0, 0.0, 0.0, env.world.walls, None)  # the robot's true pose
    s = Sensors(distances=seen, scan_at=0.0, pose=(-2.0, 0.0, 0.0), pose_at=0.0)
    assert robot.handle(cmd("start", 1), s, 0.0) is not None
    assert robot.misfits == 0 and not robot.news
    s.pose = (-2.0, 0.5, 0.0)  # what the drifted odometry says
    assert robot.handle(cmd("reset", 2), s, 0.1) is not None
    assert robot.misfits == 1 and robot.news[-1][0] == "warning"
    assert (
        robot.news[-1][1].startswith("reset 2: scan:") and "bay.frame_origin" in robot.news[-1][1]
    )
    assert "it fits best +0.00 m along, -0.50 m across, +0.000 rad from" in robot.news[-1][1]
    robot.handle(cmd("hold", 3), s, 0.2)  # a hold is no new episode: not judged
    assert robot.misfits == 1
    s.scan_at = s.pose_at = 0.3  # (fresh readings)
    for _ in range(2):  # a start, then the same start resent (its answer lost): judged once
        assert robot.handle(cmd("start", 4), s, 0.3) is not None
    assert robot.misfits == 2
