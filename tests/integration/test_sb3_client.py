"""The env used by a real client nobody here wrote: Stable-Baselines3's SAC."""

import gymnasium as gym
import numpy as np
import pytest

import shared.env  # noqa: F401  (registers srrl/ChargingBay-v0)
from shared.env import ENV_ID

sb3 = pytest.importorskip("stable_baselines3", reason="dev extra: pip install -e '.[dev]'")


@pytest.mark.timeout(300)
def test_sb3_sac_trains_a_few_hundred_steps(tmp_path, monkeypatch):
    monkeypatch.setenv("SB3_LOGDIR", str(tmp_path))  # else SB3 leaves /tmp/SB3-<time> behind
    env = gym.make(ENV_ID)
    model = sb3.SAC(
        "MlpPolicy",
        env,
        learning_starts=100,
        batch_size=64,
        buffer_size=10_000,
        seed=0,
        device="cpu",
        verbose=0,
    )
    model.learn(total_timesteps=400)
    assert model.num_timesteps == 400
    assert model.replay_buffer.size() == 400
    obs, _ = env.reset(seed=1)
    for _ in range(20):
        action, _ = model.predict(obs, deterministic=True)
        assert env.action_space.contains(action.astype(np.float32))
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            obs, _ = env.reset()
    env.close()
