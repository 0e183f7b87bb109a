"""Typed, validated configuration of the charging-bay environment and its two presets (SPEC §1)."""

from __future__ import annotations

import difflib
import math
import typing
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator


def one_line(err: ValidationError, model: type[BaseModel] | None = None) -> str:
    """A pydantic error on one line, each bad field with what it expected and what it got (every
    configuration of the project reports its errors this way). Given the `model` that was
    validated, an unknown key also names the known key it most resembles: `ros2.conect: unknown
    key; did you mean 'connect'?`."""
    parts = []
    for e in err.errors():
        where = ".".join(str(p) for p in e["loc"]) or "settings"
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] == "extra_forbidden" and model is not None:
            msg = "unknown key" + _did_you_mean(model, e["loc"])
        got = f" (got {e['input']!r})" if e["type"] != "missing" and "input" in e else ""
        parts.append(f"{where}: {msg}{got}")
    return "; ".join(parts)


def _did_you_mean(model: type[BaseModel], loc: tuple) -> str:
    """'; did you mean X?' for the last key of `loc`, from the keys of the model that holds it
    (nested models followed through their fields, list indices and mapping keys); else ''."""
    holder: Any = model
    skip = False  # the next part of loc is a list index or a mapping key
    for part in loc[:-1]:
        if skip:
            skip = False
            continue
        field = holder.model_fields.get(part) if isinstance(part, str) else None
        if field is None:
            return ""
        holder, skip = _inner_model(field.annotation)
        if holder is None:
            return ""
    near = closest(str(loc[-1]), holder.model_fields)
    return f"; did you mean {near!r}?" if near else ""


def closest(word: str, choices: Any) -> str | None:
    """The one of `choices` a mistyped `word` most resembles (difflib's ratio ≥ 0.6), or None:
    every "did you mean" of the configuration's errors."""
    near = difflib.get_close_matches(word, list(choices), n=1)
    return near[0] if near else None


def _inner_model(annotation: Any) -> tuple[Any, bool]:
    """The one model class inside a field's type (`Sub`, `Sub | None`, `list[Sub]`,
    `dict[str, Sub]`) and whether it sits in a container; (None, False) if there is none."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation, False
    args = [a for a in typing.get_args(annotation) if a is not type(None)]
    container = typing.get_origin(annotation) in (list, dict, tuple, set, frozenset)
    found = [_inner_model(a) for a in (args[-1:] if container else args)]
    found = [f for f in found if f[0] is not None]
    if len(found) != 1:
        return None, False
    return found[0][0], container or found[0][1]


# 4 · c_R · m · g of the public code's "simple engine/drag" model (c_R = 0.013, m = 800 kg).
_ROLLING_FORCE = 4 * 0.013 * 800.0 * 9.81


class EnvConfig(BaseModel):
    """Every number of the charging-bay world. Lengths in metres, angles in radians, time in s."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    # --- world -------------------------------------------------------------------------------
    corridor_x_min: float = Field(
        -25.0, description="left end of the corridor (out of bounds beyond)"
    )
    corridor_x_max: float = Field(
        25.0, description="right end of the corridor (out of bounds beyond)"
    )
    corridor_half_width: float = Field(2.5, gt=0, description="walls at y = ±this")
    bay_width: float = Field(8.0, gt=0, description="extent of the charging bay along x")
    bay_depth: float = Field(
        2.0, gt=0, description="depth of the bay into the wall y = +half width"
    )
    bay_x_range: tuple[float, float] = Field(
        (-15.0, -5.0),
        description="g ~ U(range): x of the bay's left edge, drawn at each hard reset",
    )
    # --- platform and kinematics ---------------------------------------------------------------
    dt: float = Field(0.05, gt=0, description="seconds per step")
    platform_length: float = Field(3.81, gt=0, description="box length along the heading")
    platform_width: float = Field(1.48, gt=0, description="box width")
    wheelbase: float = Field(2.4, gt=0, description="axle distance; reference point midway")
    steer_axle: Literal["rear", "front"] = Field("rear", description="which axle steers")
    max_steer: float = Field(0.52, gt=0, description="|β| limit; β* = max_steer · a0")
    steer_rate: float = Field(1.0, gt=0, description="steering controller rate limit (rad/s)")
    mass: float = Field(800.0, gt=0, description="kg")
    drag_coefficient: float = Field(1.875, ge=0, description="drag force = coeff · v² (N s²/m²)")
    rolling_force: float = Field(_ROLLING_FORCE, ge=0, description="rolling resistance (N)")
    brake_force: float = Field(12000.0, ge=0, description="F = brake_force · a1 when braking (N)")
    engine_power: float = Field(20000.0, ge=0, description="F = power · a1 / max(|v|, v_min) (W)")
    engine_min_speed: float = Field(2.0, gt=0, description="v_min of the engine force (m/s)")
    throttle_deadzone: float = Field(0.05, ge=0, lt=1, description="|a1| below this is 0")
    # --- lidar ---------------------------------------------------------------------------------
    lidar_rays: int = Field(300, ge=1, le=100_000, description="number of rays")
    lidar_angle_min: float | None = Field(None, description="first ray angle; None: −π")
    lidar_angle_increment: float | None = Field(None, gt=0, description="None: 2π / rays")
    lidar_mount_angle: float = Field(
        0.0, description="ray k looks along angle_min + increment·k + this, in the platform frame"
    )
    lidar_range: float = Field(10.0, gt=0, description="echoes beyond this read −1")
    lidar_noise_std: float = Field(0.025, ge=0, description="Gaussian noise on echoes (m)")
    observation_order: Literal["paper", "carenv"] = Field(
        "paper", description="paper: [lidar…, v/10, β/β_max]; carenv: [v/10, β, lidar…]"
    )
    velocity_scale: float = Field(10.0, gt=0, description="observed v = v / scale, clipped to ±1")
    # --- reward and episode --------------------------------------------------------------------
    reward_scale: float = Field(0.05, ge=0, description="h of Eq. 10")
    reward_x_max: float = Field(20.0, gt=0, description="x_max of Eq. 10")
    reward_y_max: float = Field(5.0, gt=0, description="y_max of Eq. 10")
    collision_reward: float = Field(-1.0, description="reward on a collision or out of bounds")
    # Not `max_episode_steps`: gymnasium.make takes that name for its own TimeLimit wrapper.
    step_limit: int | None = Field(
        300, ge=1, description="truncation after this many steps; None: never"
    )
    cost_margin: float = Field(
        0.3,
        ge=0,
        description="cost = 1 if an echo is this close to the hull (m); 0.3 in the SRRL runs "
        "(public cfg/srrl.yaml), 0.0 for standalone WCSAC (cfg/wcsac.yaml: cost = collision)",
    )
    # --- ρ0 and the reset set T ----------------------------------------------------------------
    start_x_range: tuple[float, float] = Field((8.0, 9.0), description="ρ0: x ~ U(range)")
    start_y_range: tuple[float, float] = Field((-0.5, 0.5), description="ρ0: y ~ U(range)")
    start_theta_max: float = Field(math.radians(10), ge=0, description="ρ0: θ ~ U(±this)")
    reset_x_offsets: tuple[float, float] = Field(
        (13.0, 24.0), description="T: x ∈ [g + lo, g + hi]"
    )
    reset_y_max: float = Field(0.5, ge=0, description="T: |y| ≤ this")
    reset_theta_max: float = Field(math.radians(10), ge=0, description="T: |wrap(θ)| ≤ this")
    reset_v_max: float = Field(0.05, ge=0, description="T: |v| ≤ this")
    success_examples: int = Field(200, ge=1, description="size of S* for the reset agent")

    @model_validator(mode="after")
    def _check_ranges(self) -> EnvConfig:
        for name in ("bay_x_range", "start_x_range", "start_y_range", "reset_x_offsets"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError(
                    f"{name} must be a finite (low, high) with low <= high, got {lo, hi}"
                )
        if self.corridor_x_min >= self.corridor_x_max:
            raise ValueError("corridor_x_min must be < corridor_x_max")
        lo, hi = self.bay_x_range
        if lo < self.corridor_x_min or hi + self.bay_width > self.corridor_x_max:
            raise ValueError(f"bay_x_range {lo, hi} puts the bay outside the corridor")
        return self

    @property
    def angle_min(self) -> float:
        return -math.pi if self.lidar_angle_min is None else self.lidar_angle_min

    @property
    def angle_increment(self) -> float:
        if self.lidar_angle_increment is None:
            return 2 * math.pi / self.lidar_rays
        return self.lidar_angle_increment

    @property
    def target_y(self) -> float:
        """u of Eq. 10: the platform's right side on the corridor line, inside the bay."""
        return self.corridor_half_width + self.platform_width / 2


PRESETS = ("paper", "carenv")


def make_config(preset: str = "paper", **overrides) -> EnvConfig:
    """The named preset with `overrides` applied; unknown names or bad values raise ValueError."""
    if preset == "paper":
        base: dict = {}
    elif preset == "carenv":
        # tgottwald/srrl's CarEnv-LidarParking-v1: front steering, 629 rays at −3.14 + 0.01·k.
        # Its scan is mounted backwards: ray k looks along −3.14 + 0.01·k + π (fitted to the
        # reference recordings, which it then reproduces to 1e-6; a mount of 0 is off by up to 2).
        base = dict(
            steer_axle="front",
            lidar_rays=629,
            lidar_angle_min=-3.14,
            lidar_angle_increment=0.01,
            lidar_mount_angle=math.pi,
            observation_order="carenv",
        )
    else:
        raise ValueError(f"unknown preset {preset!r}; expected one of {PRESETS}")
    base.update(overrides)
    try:
        return EnvConfig(**base)
    except ValidationError as err:
        raise ValueError(
            f"invalid charging-bay configuration: {one_line(err, EnvConfig)}"
        ) from None
