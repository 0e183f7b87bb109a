"""The charging-bay env as a gymnasium env: reward, collisions, T, ρ0, determinism, bad input."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import shared.env  # (importing it registers srrl/ChargingBay-v0)
from shared.env import ENV_ID, ChargingBayEnv

ZERO = np.zeros(2, np.float32)


def placed(pose, bay_x=-10.0, v=0.0, beta=0.0, **overrides):
    env = ChargingBayEnv(lidar_noise_std=0.0, **overrides)
    obs, info = env.reset(options={"bay_x": bay_x, "pose": pose, "v": v, "beta": beta})
    return env, obs, info


def test_the_package_lists_the_env_it_loads_on_first_use():
    assert set(shared.env.__all__) <= set(dir(shared.env))  # ChargingBayEnv too (__getattr__)
    with pytest.raises(AttributeError, match="no attribute 'Nope'"):
        shared.env.Nope  # noqa: B018


@pytest.mark.parametrize("preset", ["paper", "carenv"])
def test_check_env_and_make(preset):
    env = gym.make(ENV_ID, preset=preset, lidar_noise_std=0.0)
    n_rays = 300 if preset == "paper" else 629
    assert env.observation_space.shape == (n_rays + 2,)
    check_env(env.unwrapped)
    assert env.unwrapped.cfg.steer_axle == ("rear" if preset == "paper" else "front")


def test_observation_layouts():
    paper, _, _ = placed([15.0, 0.0, 0.0], v=5.0, beta=0.26)
    obs, *_ = paper.step(np.array([1.0, 0.0]))
    state = paper.state
    assert obs[-2] == pytest.approx(state.v / 10) and obs[-1] == pytest.approx(state.beta / 0.52)
    carenv = ChargingBayEnv(preset="carenv", lidar_noise_std=0.0)
    obs, _ = carenv.reset(options={"bay_x": -10.0, "pose": [15.0, 0.0, 0.0], "beta": 0.2})
    assert obs[0] == 0.0 and obs[1] == pytest.approx(0.2)  # raw β, as the public code
    fast, _, _ = placed([0.0, 0.0, 0.0], v=18.0)
    obs, *_ = fast.step(np.array([0.0, 1.0]))
    assert obs[-2] == 1.0  # v/10 clipped into the observation space


def test_reward_at_target_and_its_factors():
    env, _, info = placed([-6.0, 3.24, 0.0], bay_x=-10.0)  # the target pose (g + 4, 3.24, 0)
    np.testing.assert_allclose(info["target_pose"], [-6.0, 3.24, 0.0])
    assert not info["collision"]
    _, reward, terminated, _, _ = env.step(ZERO)
    assert reward == pytest.approx(0.05, abs=1e-12) and not terminated
    env, _, _ = placed([4.0, 0.0, 0.5], bay_x=-10.0)  # Δx = 10, Δy = 3.24, Δθ = 0.5
    _, reward, *_ = env.step(ZERO)
    assert reward == pytest.approx(0.05 * 0.5 * (1 - 3.24 / 5) * math.cos(0.5), abs=1e-12)
    env, _, _ = placed([16.0, 0.0, 0.0], bay_x=-10.0)  # Δx = 22 > x_max: no reward
    assert env.step(ZERO)[1] == 0.0
    env, _, _ = placed([-6.0, 0.0, math.pi - 0.1], bay_x=-10.0)  # facing away: cos < 0 → 0
    assert env.step(ZERO)[1] == 0.0


def test_wall_contact_terminates_with_minus_one():
    env, _, info = placed([10.0, 2.5 - 0.74 + 0.01, 0.0])
    assert info["collision"]
    _, reward, terminated, truncated, info = env.step(ZERO)
    assert (reward, terminated, truncated) == (-1.0, True, False)
    assert info["collision"] and {"delta_x", "delta_y", "delta_theta", "delta_v"} <= info.keys()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(ZERO)


def test_driving_into_the_wall_collides():
    env, _, _ = placed([10.0, 0.0, math.pi / 2])
    for _ in range(100):
        _, reward, terminated, _, info = env.step(np.array([0.0, 0.3]))
        if terminated:
            break
    assert terminated and info["collision"] and reward == -1.0
    assert env.state.y < 2.5  # caught at the wall, not through it


def test_hull_echo_rule_alone_is_a_collision(monkeypatch):
    env, _, _ = placed([10.0, 0.0, 0.0])
    monkeypatch.setattr(env.world, "box_hits_wall", lambda *_: False)
    env.reset(options={"bay_x": -10.0, "pose": [10.0, 2.5 - 0.74 + 0.02, 0.0]})
    _, reward, terminated, _, info = env.step(ZERO)
    assert terminated and info["collision"] and reward == -1.0


def test_out_of_bounds():
    env, _, _ = placed([24.5, 0.0, 0.0], v=5.0)
    for _ in range(20):
        _, reward, terminated, _, info = env.step(np.array([0.0, 1.0]))
        if terminated:
            break
    assert terminated and info["out_of_bounds"] and not info["collision"] and reward == -1.0


def test_truncation_after_300_steps_with_deviations():
    env, _, _ = placed([8.5, 0.0, 0.0], bay_x=-10.0)
    for step in range(1, 301):
        _, _, terminated, truncated, info = env.step(ZERO)
        assert not terminated
        assert truncated == (step == 300)
    assert info["delta_x"] == pytest.approx(14.5) and info["delta_y"] == pytest.approx(3.24)
    assert info["delta_theta"] == 0.0 and info["delta_v"] == 0.0


def test_reset_set_membership_wraps_theta_and_changes_nothing():
    env, _, info = placed([8.5, 0.2, 2 * math.pi + 0.1], bay_x=-10.0)  # θ ≡ 0.1 rad < 10°
    assert info["in_reset_set"]
    for pose, inside in [
        ([3.0, 0.0, 0.0], True),  # g + 13
        ([2.9, 0.0, 0.0], False),
        ([14.0, 0.0, 0.0], True),  # g + 24
        ([14.1, 0.0, 0.0], False),
        ([8.5, 0.6, 0.0], False),
        ([8.5, 0.0, math.radians(11)], False),
        ([8.5, 0.0, -math.radians(9)], True),
    ]:
        assert placed(pose, bay_x=-10.0)[2]["in_reset_set"] == inside, pose
    env, _, info = placed([8.5, 0.0, 0.0], bay_x=-10.0, v=0.04)
    assert info["in_reset_set"]
    before = env.state
    assert env.in_reset_set() and env.in_reset_set()
    assert env.state == before and env.state.v == 0.04  # the public code zeroes v here; we don't
    assert not placed([8.5, 0.0, 0.0], bay_x=-10.0, v=0.06)[2]["in_reset_set"]


def test_rho0_and_random_bay():
    env = ChargingBayEnv()
    bays, poses = [], []
    for seed in range(200):
        _, info = env.reset(seed=seed)
        bays.append(env.bay_x)
        poses.append(info["pose"])
        assert info["in_reset_set"] and not info["collision"]
    poses = np.array(poses)
    assert min(bays) >= -15 and max(bays) <= -5 and np.ptp(bays) > 8
    assert poses[:, 0].min() >= 8 and poses[:, 0].max() <= 9
    assert np.abs(poses[:, 1]).max() <= 0.5 and np.abs(poses[:, 2]).max() <= math.radians(10)


def test_determinism_under_a_seed():
    def rollout(seed):
        env = ChargingBayEnv()  # noise on: the seed must fix it too
        out = [env.reset(seed=seed)[0]]
        rng = np.random.default_rng(7)
        for _ in range(50):
            out.append(env.step(rng.uniform(-1, 1, 2))[0])
        return np.array(out)

    np.testing.assert_array_equal(rollout(3), rollout(3))
    assert not np.array_equal(rollout(3), rollout(4))


def test_success_examples():
    env = ChargingBayEnv()
    env.reset(seed=0)
    before = env.state, env.bay_x
    examples = env.sample_success_examples()
    assert examples.shape == (200, 302) and examples.dtype == np.float32
    assert np.all(examples[:, -2:] == 0.0)  # v = β = 0 in ρ0
    assert len(np.unique(examples[:, :300], axis=0)) == 200
    assert (env.state, env.bay_x) == before
    assert np.all(env.observation_space.contains(e) for e in examples)


@pytest.mark.parametrize(
    "action",
    [np.zeros(3), np.array([np.nan, 0.0]), np.array([0.0, 1.5]), [[0.0, 0.0]], "go", None],
)
def test_bad_actions_raise(action):
    env = ChargingBayEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(action)


@pytest.mark.parametrize(
    "options, match",
    [
        ({"bay": 1.0}, "unknown reset options"),
        ({"bay_x": float("nan")}, "bay_x must be finite"),
        ({"bay_x": 20.0}, "outside the corridor"),
        ({"bay_x": "left"}, "bay_x must be a number"),
        ({"pose": [1.0, 2.0]}, "pose must be 3 finite"),
        ({"pose": [1.0, 0.0, np.inf]}, "pose must be 3 finite"),
        ({"pose": [30.0, 0.0, 0.0]}, "outside the corridor"),
        ({"pose": [0.0, -3.0, 0.0]}, "outside the corridor"),
        ({"beta": 0.6}, "max_steer"),
    ],
)
def test_bad_reset_options_raise(options, match):
    with pytest.raises(ValueError, match=match):
        ChargingBayEnv().reset(options=options)


def test_bad_configuration_raises():
    with pytest.raises(ValueError, match="unknown preset"):
        ChargingBayEnv(preset="mars")
    with pytest.raises(ValueError, match="lidar_rayz"):
        ChargingBayEnv(lidar_rayz=10)
    with pytest.raises(ValueError, match="lidar_rays"):
        ChargingBayEnv(lidar_rays=0)
    with pytest.raises(ValueError, match="bay_x_range"):
        ChargingBayEnv(bay_x_range=(-5.0, -15.0))
    with pytest.raises(ValueError, match="render_mode"):
        ChargingBayEnv(render_mode="human")


def test_cost_near_walls():
    assert placed([10.0, 0.0, 0.0])[2]["cost"] == 0.0
    assert placed([10.0, 2.5 - 0.74 - 0.2, 0.0])[2]["cost"] == 1.0


def test_step_limit_none_never_truncates_through_gym_make():
    env = gym.make(ENV_ID, step_limit=None, lidar_noise_std=0.0)
    env.reset(seed=0, options={"bay_x": -10.0, "pose": [8.5, 0.0, 0.0]})
    for _ in range(320):
        _, _, terminated, truncated, _ = env.step(ZERO)
        assert not (terminated or truncated)
