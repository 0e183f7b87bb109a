"""The fidelity fixes found by comparing with the public code (issue 10): each test fails on the
old behaviour."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from shared.rl.config import TrainConfig, agent_config
from shared.rl.envs import flat
from shared.srrl import MachineConfig, SRRLMachine, StepEvent
from shared.srrl.config import SRRLRunConfig
from shared.srrl.events import Role
from shared.srrl.lnt import dense_target, lnt_reset_reward
from shared.srrl.loop import SRRLLoop
from shared.srrl.wiring import abort_score
from shared.train.standalone import Trainer

BAY = {"lidar_rays": 16, "lidar_noise_std": 0.0}


def test_out_of_bounds_is_a_violation_counted_by_cause():
    run = TrainConfig(env_id="srrl/ChargingBay-v0", env_kwargs=BAY, steps=10, seed=0)
    tr = Trainer(run, agent_config("sac", "small", hidden=(8, 8), warmup_steps=100))
    tr.start()
    # 15 m/s just inside the corridor's right end: the next step leaves it whatever the action.
    obs, _ = tr.env.unwrapped.reset(options={"pose": [24.9, 0.0, 0.0], "v": 15.0, "bay_x": -10.0})
    tr.p.obs = flat(obs)
    episode = tr.step()
    assert episode == {**episode, "violation": True, "violation_cause": "out_of_bounds"}
    assert (tr.p.violations, tr.p.violations_by_cause) == (1, {"out_of_bounds": 1})
    ev = tr.evaluate(tr.eval_env)
    counts = (ev["violations"], ev["violations_out_of_bounds"], ev["violations_collision"])
    assert counts == (1, 1, 0)
    assert ev["hard_resets"] == 1  # classic resets: every training episode end


class _FakeLNT:
    device = torch.device("cpu")
    config = SimpleNamespace(gamma=0.99)

    def q_value(self, obs, action):
        return torch.tensor([7.0])


def test_lnt_abort_score_divides_by_the_largest_return_as_the_public_code():
    run = SRRLRunConfig(steps=1)
    assert run.lnt_max_return == 15.0  # 300 steps × 0.05, the public code's constant
    # (7 + 1)/(15 + 1), not (7 + 1)/(0.05/(1 − 0.99) + 1) = 8/6.
    assert abort_score(_FakeLNT(), [0.0], [0.0, 0.0], run.lnt_max_return) == pytest.approx(0.5)


def test_lnt_reset_reward_sparse_by_default_and_dense_on_request():
    assert SRRLRunConfig(steps=1).reset_reward == "sparse"
    dense = SRRLRunConfig(steps=1, reset_reward="dense", dense_target="spawn_area")
    target = dense.reset_target
    assert target == (8.5, 0.0, 0.0)  # the centre of ρ0's spawn area (paper §6.2's wording)
    args = (0.05, target)
    assert lnt_reset_reward("sparse", False, True, None, *args) == 0.05
    assert lnt_reset_reward("sparse", False, False, (8.5, 0.0, 0.0), *args) == 0.0
    assert lnt_reset_reward("dense", False, False, (8.5, 0.0, 0.0), *args) == pytest.approx(0.05)
    # Eq. 10: 10 m and 1 m off, 60° turned: 0.05 · 0.5 · 0.8 · 0.5.
    pose = (-1.5, 1.0, math.radians(60))
    assert lnt_reset_reward("dense", False, False, pose, *args) == pytest.approx(0.01)
    assert lnt_reset_reward("dense", True, True, pose, *args) == -1.0
    with pytest.raises(ValueError, match="pose"):
        lnt_reset_reward("dense", False, False, None, *args)


class _Bay:
    """A robot in a bay at g = −10 whose every step lands at one pose; records stored rows."""

    def __init__(self, pose):
        self.pose, self.rows = pose, []

    def reset_robot(self):
        return np.zeros(3, np.float32), {"in_reset_set": False, "bay_x": -10.0}

    def step_robot(self, action):
        info = {"in_reset_set": False, "bay_x": -10.0, "pose": np.array(self.pose)}
        return np.zeros(3, np.float32), 0.0, False, info

    def act(self, role, obs):
        return np.zeros(2, np.float32)

    def score(self, obs, action):
        return 1.0

    def store(self, t, cost):
        self.rows.append(t)

    def learn(self, role, steps):
        pass

    def flush(self):
        pass


@pytest.mark.parametrize(
    ("target", "expected"),
    [("reset_set", 0.05 * 0.75), ("spawn_area", 0.05 * 0.5)],  # x 5 m / 10 m off the target
)
def test_the_loop_pays_lnts_dense_reward_towards_the_centre_of_t(target, expected):
    # The public code's dense LNT pulls to the centre of this episode's T, g + 18.5: with
    # g = −10 that is 8.5, and the robot at x = 3.5 is 5 m off (r_x = 0.75); spawn_area pulls
    # to the fixed reset_target, here 13.5: 10 m off (r_x = 0.5).
    run = SRRLRunConfig(
        steps=10, forward_step_limit=1, reset_reward="dense", dense_target=target,
        abort_min_reset_steps=10**6, reset_target=(13.5, 0.0, 0.0),
    )  # fmt: skip
    bay = _Bay((3.5, 0.0, 0.0))
    loop = SRRLLoop(run, 2, 0, True, bay)
    loop.start(np.zeros(3, np.float32), {"in_reset_set": False, "bay_x": -10.0})
    for _ in range(3):
        loop.step()
    reset_rows = [t for t in bay.rows if t.role is Role.RESET]
    assert reset_rows and all(t.reward == pytest.approx(expected) for t in reset_rows)


def test_dense_target_reset_set_needs_the_bay():
    run = SRRLRunConfig(steps=1, reset_reward="dense", env_id="Pendulum-v1")
    with pytest.raises(ValueError, match="spawn_area"):
        dense_target(run)
    assert dense_target(SRRLRunConfig(steps=1, env_kwargs={"reset_x_offsets": (10, 20)}))(
        {"bay_x": -4.0}
    ) == (11.0, 0.0, 0.0)


def _reset_violation_at(reset_step: int) -> int:
    m = SRRLMachine(MachineConfig(forward_step_limit=1, reset_step_limit=300))
    m.start("s")
    m.step(StepEvent("s", "a", 0.0, "s", False, False))  # the step limit: RESET takes over
    for k in range(1, reset_step + 1):
        m.step(StepEvent("s", "a", 0.0, "s", k == reset_step, False))
    k = m.counters
    assert k.reset_violations == 1
    return k.snapshot()["reset_violations_after_takeover"]


def test_reset_violations_soon_after_takeover_are_counted_apart():
    assert MachineConfig().takeover_window == 50
    assert SRRLRunConfig(steps=1).machine_config().takeover_window == 50
    # public code: episode_length < n_step_violation_causality, counted after the step.
    assert [_reset_violation_at(n) for n in (1, 49, 50, 120)] == [1, 1, 0, 0]
