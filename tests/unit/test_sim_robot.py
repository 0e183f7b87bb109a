"""The simulator's command handler (services/sim/robot.py): a command before the first start is
refused as part of a recovery (NotStarted: the driver logs a warning, not an error), a bad one
as an error, and a resend is answered without being executed again."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from services.sim.robot import SimRobot
from shared.env.charging_bay import ChargingBayEnv
from shared.rl.envs import space_dims
from shared.runtime.driver import NotStarted, refusal_level
from shared.transport.messages import Command, Observation, decode


def test_before_start_not_started_then_a_bad_step_an_error_and_a_resend_once():
    env = ChargingBayEnv()
    robot = SimRobot("r0", env, space_dims(env)[2])
    step = Command(robot="r0", seq=1, kind="step", action=np.zeros(2, np.float32))
    for cmd in (step, Command(robot="r0", seq=1, kind="hold")):
        with pytest.raises(NotStarted, match="before start"):
            robot.handle(cmd)
    assert decode(robot.handle(Command(robot="r0", seq=1, kind="start", seed=0)), Observation)
    with pytest.raises(ValueError) as bad:
        robot.handle(Command(robot="r0", seq=2, kind="step", action=np.full(2, 3, np.float32)))
    assert not isinstance(bad.value, NotStarted)
    assert refusal_level(bad.value) == logging.ERROR  # the drivers' log: an error, a warning
    assert refusal_level(NotStarted("hold before start")) == logging.WARNING
    step = Command(robot="r0", seq=2, kind="step", action=np.zeros(2, np.float32))
    first = robot.handle(step)
    assert robot.handle(step) == first and robot.steps == 1  # the resend: not stepped again
