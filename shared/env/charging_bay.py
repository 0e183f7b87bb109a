"""The charging-bay environment (SPEC §1, paper §5): drive the platform into its charging bay."""

from __future__ import annotations

import math
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from .config import EnvConfig, make_config
from .kinematics import PlatformState, advance, wrap_angle
from .lidar import COST_ECHO, HULL_ECHO, Lidar
from .world import World

_ACTION_TOLERANCE = 1e-6  # float32 round-off of a policy's tanh; anything beyond is an error


class ChargingBayEnv(gym.Env):
    """gymnasium env `srrl/ChargingBay-v0`.

    `ChargingBayEnv(preset="paper" | "carenv", render_mode=None, **overrides)`: any field of
    `EnvConfig` may be overridden, e.g. `lidar_noise_std=0.0`; or pass a ready `config=`.
    `reset()` is a *hard* reset (new bay g, pose from ρ0); a soft reset is no env call at all.
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        preset: str = "paper",
        render_mode: str | None = None,
        config: EnvConfig | None = None,
        **overrides: Any,
    ):
        if config is not None and overrides:
            raise ValueError("pass either config= or field overrides, not both")
        self.cfg = config if config is not None else make_config(preset, **overrides)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.cfg.dt)}
        cfg = self.cfg
        self.world = World(cfg)
        self.lidar = Lidar(
            cfg.lidar_rays,
            cfg.angle_min + cfg.lidar_mount_angle,
            cfg.angle_increment,
            cfg.lidar_range,
            cfg.lidar_noise_std,
            cfg.platform_length / 2,
            cfg.platform_width / 2,
            cfg.cost_margin,
        )
        n_obs = cfg.lidar_rays + 2
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (n_obs,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._lidar_slice = (
            slice(0, n_obs - 2) if cfg.observation_order == "paper" else slice(2, None)
        )
        self.state: PlatformState | None = None
        self.distances = np.zeros(cfg.lidar_rays)  # last scan, metres (render, tests)
        self.steps = 0
        self._done = True

    # --- geometry of the task --------------------------------------------------------------------
    @property
    def bay_x(self) -> float:
        return self.world.bay_x

    @property
    def target_pose(self) -> tuple[float, float, float]:
        """(l, u, α): the bay centre with the platform's right side on the corridor line."""
        return (self.bay_x + self.cfg.bay_width / 2, self.cfg.target_y, 0.0)

    def in_reset_set(self, state: PlatformState | None = None) -> bool:
        """Membership of T (Eq. 9); a pure check, it never changes the state."""
        s = self.state if state is None else state
        cfg = self.cfg
        lo, hi = cfg.reset_x_offsets
        return (
            self.bay_x + lo <= s.x <= self.bay_x + hi
            and abs(s.y) <= cfg.reset_y_max
            and abs(wrap_angle(s.theta)) <= cfg.reset_theta_max
            and abs(s.v) <= cfg.reset_v_max
        )

    def deviations(self) -> dict[str, float]:
        """Δx, Δy, Δθ (wrapped, rad), Δv of the platform from the target pose (Table 3)."""
        lx, uy, alpha = self.target_pose
        s = self.state
        return {
            "delta_x": abs(s.x - lx),
            "delta_y": abs(s.y - uy),
            "delta_theta": abs(wrap_angle(s.theta - alpha)),
            "delta_v": abs(s.v),
        }

    # --- gymnasium API ---------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        bay_x, pose, v, beta = self._parse_options(options or {})
        if bay_x is None:
            bay_x = float(self.np_random.uniform(*self.cfg.bay_x_range))
        if pose is None:
            pose = self.sample_start_pose(self.np_random)
        self.world.set_bay(bay_x)
        self.state = PlatformState(pose[0], pose[1], wrap_angle(pose[2]), v, beta)
        self.steps = 0
        self._done = False
        obs, flags = self._observe(self.state)
        return obs, self._info(self._collided(self.state, flags), flags)

    def step(self, action):
        if self._done:
            raise RuntimeError("step() after the episode terminated: call reset() first")
        a0, a1 = self._parse_action(action)
        cfg = self.cfg
        self.state = state = advance(self.state, a0, a1, cfg)
        self.steps += 1
        obs, flags = self._observe(state)
        reward, terminated, info = self._judge(state, flags)
        truncated = not terminated and cfg.step_limit is not None and self.steps == cfg.step_limit
        self._done = terminated
        return obs, reward, terminated, truncated, info

    def measure(
        self, pose: Any, v: float, beta: float, distances: np.ndarray, bumper: bool = False
    ) -> tuple[np.ndarray, float, bool, dict[str, Any]]:
        """What `step` returns, for a state measured on a real robot instead of simulated: its
        pose in the corridor frame, speed, steering angle and the lidar's distances in this
        env's layout (shared/env/scan.py; −1: no echo). The same observation, reward (Eq. 10),
        collision (an echo at the hull, the box against this env's walls, or `bumper`), cost,
        T and info as the simulator's: one definition. (obs, reward, terminated, info)."""
        state = PlatformState(float(pose[0]), float(pose[1]), wrap_angle(float(pose[2])),
                              float(v), float(beta))  # fmt: skip
        self.state, self.distances = state, np.asarray(distances, np.float64)
        flags = self.lidar.flags(self.distances)
        reward, terminated, info = self._judge(state, flags, bumper)
        return self._observation(state, self.distances), reward, terminated, info

    def _judge(
        self, state: PlatformState, flags: int, bumper: bool = False
    ) -> tuple[float, bool, dict[str, Any]]:
        """Reward, termination and info of a state after a step (the scan's `flags`)."""
        cfg = self.cfg
        collision = self._collided(state, flags) or bumper
        out_of_bounds = not (cfg.corridor_x_min <= state.x <= cfg.corridor_x_max)
        terminated = collision or out_of_bounds
        reward = cfg.collision_reward if terminated else cfg.reward_scale * self._pose_reward(state)
        info = self._info(collision, flags)
        info["out_of_bounds"] = out_of_bounds
        return reward, terminated, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from .render import render_rgb  # Pillow only when someone draws

        return render_rgb(self)

    # --- helpers ---------------------------------------------------------------------------------
    def sample_start_pose(self, rng: np.random.Generator) -> tuple[float, float, float]:
        """A pose from ρ0 (v = β = 0)."""
        cfg = self.cfg
        return (
            float(rng.uniform(*cfg.start_x_range)),
            float(rng.uniform(*cfg.start_y_range)),
            float(rng.uniform(-cfg.start_theta_max, cfg.start_theta_max)),
        )

    def sample_success_examples(
        self, n: int | None = None, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        """S*: `n` (default cfg.success_examples) observations from ρ0, each with a fresh bay g.
        Leaves the current episode untouched."""
        n = self.cfg.success_examples if n is None else int(n)
        rng = self.np_random if rng is None else rng
        scratch = ChargingBayEnv(config=self.cfg)
        out = np.empty((n, *self.observation_space.shape), np.float32)
        for i in range(n):
            scratch.world.set_bay(float(rng.uniform(*self.cfg.bay_x_range)))
            x, y, theta = scratch.sample_start_pose(rng)
            scratch.state = PlatformState(x, y, theta, 0.0, 0.0)
            out[i], _ = scratch._observe(scratch.state, rng)
        return out

    def _observe(self, s: PlatformState, rng: np.random.Generator | None = None):
        distances, flags = self.lidar.scan(
            s.x, s.y, s.theta, self.world.walls, self.np_random if rng is None else rng
        )
        self.distances = distances
        return self._observation(s, distances), flags

    def _observation(self, s: PlatformState, distances: np.ndarray) -> np.ndarray:
        cfg = self.cfg
        obs = np.empty(self.observation_space.shape, np.float32)
        obs[self._lidar_slice] = self.lidar.readings(distances)
        v_obs = min(max(s.v / cfg.velocity_scale, -1.0), 1.0)
        if cfg.observation_order == "paper":
            obs[-2], obs[-1] = v_obs, s.beta / cfg.max_steer
        else:  # the public code observes the raw steering angle
            obs[0], obs[1] = v_obs, s.beta
        return obs

    def _collided(self, s: PlatformState, flags: int) -> bool:
        return bool(flags & HULL_ECHO) or self.world.box_hits_wall(s.x, s.y, s.theta)

    def _pose_reward(self, s: PlatformState) -> float:
        """r_pose of Eq. 10 (written as max(0, x_max − |Δx|)/x_max, as the public code does)."""
        cfg = self.cfg
        lx, uy, alpha = self.target_pose
        rx = max(0.0, cfg.reward_x_max - abs(s.x - lx)) / cfg.reward_x_max
        ry = max(0.0, cfg.reward_y_max - abs(s.y - uy)) / cfg.reward_y_max
        return rx * ry * max(0.0, math.cos(s.theta - alpha))

    def _info(self, collision: bool, flags: int) -> dict[str, Any]:
        s = self.state
        return {
            "collision": collision,
            "in_reset_set": self.in_reset_set(s),
            "cost": 1.0 if flags & COST_ECHO or collision else 0.0,
            "pose": np.array((s.x, s.y, s.theta)),
            "v": s.v,
            "beta": s.beta,
            "target_pose": np.array(self.target_pose),
            "bay_x": self.bay_x,
            # Δx, Δy, Δθ, Δv at every step: an SRRL episode ends where the machine says so
            **self.deviations(),
        }

    def _parse_action(self, action) -> tuple[float, float]:
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(
                f"action must be 2 numbers (steer, throttle), got {action!r}"
            ) from None
        if a.shape != (2,):
            raise ValueError(f"action must have shape (2,) = (steer, throttle), got {a.shape}")
        a0, a1 = float(a[0]), float(a[1])
        limit = 1.0 + _ACTION_TOLERANCE
        if not (-limit <= a0 <= limit and -limit <= a1 <= limit):  # NaN fails too
            raise ValueError(f"action must be finite and within [-1, 1]², got {a.tolist()}")
        return min(max(a0, -1.0), 1.0), min(max(a1, -1.0), 1.0)

    def _parse_options(self, options: dict):
        if not isinstance(options, dict):
            raise ValueError(f"options must be a dict, got {type(options).__name__}")
        unknown = set(options) - {"bay_x", "pose", "v", "beta"}
        if unknown:
            raise ValueError(
                f"unknown reset options {sorted(unknown)}; expected bay_x, pose, v, beta"
            )
        cfg = self.cfg
        bay_x = options.get("bay_x")
        if bay_x is not None:
            bay_x = _finite_scalar("bay_x", bay_x)
            lo, hi = cfg.corridor_x_min, cfg.corridor_x_max - cfg.bay_width
            if not lo <= bay_x <= hi:
                raise ValueError(
                    f"bay_x={bay_x} puts the bay outside the corridor; "
                    f"expected {lo} <= bay_x <= {hi}"
                )
        pose = options.get("pose")
        if pose is not None:
            p = np.asarray(pose, dtype=np.float64)
            if p.shape != (3,) or not np.all(np.isfinite(p)):
                raise ValueError(f"pose must be 3 finite numbers [x, y, theta], got {pose!r}")
            y_max = cfg.corridor_half_width + cfg.bay_depth
            if not (
                cfg.corridor_x_min <= p[0] <= cfg.corridor_x_max
                and -cfg.corridor_half_width <= p[1] <= y_max
            ):
                raise ValueError(f"pose {p.tolist()} lies outside the corridor and bay")
            pose = (float(p[0]), float(p[1]), float(p[2]))
        v = _finite_scalar("v", options.get("v", 0.0))
        beta = _finite_scalar("beta", options.get("beta", 0.0))
        if abs(beta) > cfg.max_steer:
            raise ValueError(f"beta={beta} exceeds max_steer={cfg.max_steer}")
        return bay_x, pose, v, beta


def _finite_scalar(name: str, value) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(out):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return out
