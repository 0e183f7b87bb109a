"""gymnasium envs as the agents see them: made by id, actions in [−1, 1]^A mapped onto the env's
Box, flat float32 observations, EBSAC's success examples S*, deterministic episodes, and the
env's state as plain data (`Recorder`: a checkpoint needs no pickle of the env objects)."""

from __future__ import annotations

import dataclasses
import re
from typing import Any

import gymnasium as gym
import numpy as np

_MAX_EVAL_STEPS = 100_000  # per episode: an env without a time limit must not hang evaluation


# SRRL runs (in process and as services) make their env with this: their state machine ends
# the episodes. Why, for an env that does not take it (`make_env`'s `added`).
SRRL_STEP_LIMIT = {
    "step_limit": "SRRL runs pass step_limit=None (their state machine ends the episodes): "
    "use srrl/ChargingBay-v0 or an env that takes step_limit"
}


def make_env(env_id: str, env_kwargs: dict[str, Any], added: dict[str, str] | None = None):
    """gymnasium.make, after registering our envs; errors name the id and the kwargs, and a
    keyword the env refuses in one line: one of the user's (--env-set, --env-kwargs), or one
    the caller adds itself (`added`: keyword → why)."""
    if env_id.startswith("srrl/"):
        import shared.env  # noqa: F401  registers srrl/ChargingBay-v0 (make loads the simulator)
    try:
        return gym.make(env_id, **env_kwargs)
    except gym.error.Error as err:
        raise ValueError(f"cannot make env {env_id!r} with {env_kwargs}: {err}") from None
    except TypeError as err:  # gymnasium.make re-raises the env's own TypeError
        found = re.search(r"unexpected keyword argument '(\w+)'", str(err))
        if found is None:
            raise ValueError(f"cannot make env {env_id!r} with {env_kwargs}: {err}") from None
        key = found.group(1)
        why = (added or {}).get(key, "drop it from --env-set/--env-kwargs")
        raise ValueError(f"env {env_id!r} takes no keyword argument {key!r}: {why}") from None


@dataclasses.dataclass(frozen=True)
class ActionMap:
    """a ∈ [−1, 1]^A → the env's Box: centre + a·half-width (exactly a for bounds ±1)."""

    space: gym.spaces.Box

    def __call__(self, a: np.ndarray) -> np.ndarray:
        low, high = self.space.low.astype(np.float64), self.space.high.astype(np.float64)
        env_a = (low + high) / 2 + a.reshape(low.shape) * ((high - low) / 2)
        return np.clip(env_a, low, high).astype(self.space.dtype)  # clip: float round-off


def space_dims(env: gym.Env) -> tuple[int, int, ActionMap]:
    """(obs_dim, act_dim, action map); only Box spaces with finite action bounds."""
    obs_space, act_space = env.observation_space, env.action_space
    if not isinstance(obs_space, gym.spaces.Box):
        raise ValueError(f"observation space must be a Box (flattened to 1-D), got {obs_space}")
    if not isinstance(act_space, gym.spaces.Box):
        raise ValueError(f"action space must be a continuous Box, got {act_space}")
    if not (np.isfinite(act_space.low).all() and np.isfinite(act_space.high).all()):
        raise ValueError(f"action bounds must be finite to rescale [-1, 1] onto, got {act_space}")
    return int(np.prod(obs_space.shape)), int(np.prod(act_space.shape)), ActionMap(act_space)


def flat(obs: Any) -> np.ndarray:
    return np.asarray(obs, dtype=np.float32).reshape(-1)


def success_examples(env: gym.Env, n: int, obs_dim: int) -> np.ndarray:
    """S* for EBSAC, drawn once from the env (`sample_success_examples`, SPEC §1)."""
    if not hasattr(env.unwrapped, "sample_success_examples"):
        raise ValueError(
            f"ebsac needs success examples, but env {type(env.unwrapped).__name__} "
            "has no sample_success_examples(n) (srrl/ChargingBay-v0 has)"
        )
    # Through a Recorder when there is one: the draw is part of the env's recorded state.
    sample = getattr(env, "sample_success_examples", env.unwrapped.sample_success_examples)
    obs = np.asarray(sample(n), np.float32).reshape(n, -1)
    if obs.shape[1] != obs_dim:
        raise ValueError(f"success examples have {obs.shape[1]} features, observations {obs_dim}")
    return obs


def run_episodes(
    agent: Any, env: gym.Env, amap: ActionMap, episodes: int, max_steps: int = _MAX_EVAL_STEPS
) -> tuple[list[float], list[dict[str, Any]]]:
    """Deterministic episodes (a = tanh(mean)) from env.reset(): (returns, each final info)."""
    returns, finals = [], []
    for _ in range(episodes):
        obs, info = env.reset()
        returns.append(0.0)
        for _ in range(max_steps):
            obs, reward, terminated, truncated, info = env.step(
                amap(agent.act(flat(obs), deterministic=True))
            )
            returns[-1] += float(reward)
            if terminated or truncated:
                break
        finals.append(info)
    return returns, finals


class Recorder(gym.Wrapper):
    """Remembers how the env reached its state — the RNG state before its last reset, that
    reset's arguments, the actions and S* draws since — so that `state()` is plain data and
    `restore()` replays it into a fresh env of the same id and kwargs: the same env, bit for
    bit, with no pickle. Exact for any env that draws its randomness from `np_random` (the
    gymnasium contract); `restore` checks that the RNG and the last observation end where they
    were, and refuses otherwise. The log grows with the steps since the last reset (an SRRL
    env resets at hard resets only: two floats a step, replayed at ~10⁴ steps/s)."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self._reset: dict[str, Any] | None = None
        self._actions: list[np.ndarray] = []
        self._draws: list[tuple[int, int]] = []  # (actions before it, n): sample_success_examples
        self._last_obs: Any = None  # what the newest reset or step returned

    def _rng(self) -> dict[str, Any]:
        return self.env.unwrapped.np_random.bit_generator.state

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        rng = None if seed is not None else self._rng()
        self._reset = {"seed": seed, "rng": rng, "options": options}
        self._actions, self._draws = [], []
        out = self.env.reset(seed=seed, options=options)
        self._last_obs = out[0]
        return out

    def step(self, action: Any):
        self._actions.append(np.array(action, copy=True))
        out = self.env.step(action)
        self._last_obs = out[0]
        return out

    def sample_success_examples(self, n: int) -> np.ndarray:
        self._draws.append((len(self._actions), int(n)))
        return self.env.unwrapped.sample_success_examples(n)

    def state(self) -> dict[str, Any]:
        actions = np.stack(self._actions) if self._actions else np.zeros((0,), np.float32)
        return {
            "reset": None if self._reset is None else dict(self._reset),
            "actions": actions,
            "draws": [list(d) for d in self._draws],
            "rng": self._rng(),
            "last_obs": None if self._last_obs is None else np.asarray(self._last_obs),
        }

    def restore(self, state: dict[str, Any]) -> None:
        """Replay `state` (from `state()` of an env made the same way) into this fresh env."""
        r = state["reset"]
        if r is None:  # never reset: only the generator matters
            self.env.unwrapped.np_random.bit_generator.state = state["rng"]
            return
        if r["seed"] is None:
            self.env.unwrapped.np_random.bit_generator.state = r["rng"]
        self.reset(seed=r["seed"], options=r["options"])
        draws = [tuple(d) for d in state["draws"]]
        for i, action in enumerate(state["actions"]):
            while draws and draws[0][0] == i:
                self.sample_success_examples(draws.pop(0)[1])
            self.step(action)
        for _, n in draws:
            self.sample_success_examples(n)
        same_obs = state["last_obs"] is None or np.array_equal(
            np.asarray(self._last_obs), state["last_obs"]
        )
        if self._rng() != state["rng"] or not same_obs:
            raise ValueError(
                f"{self.env.spec.id if self.env.spec else 'the env'} did not replay to its "
                "checkpointed state (it draws randomness outside np_random): cannot resume it"
            )
