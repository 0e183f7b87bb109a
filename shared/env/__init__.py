"""The charging-bay simulator; importing this package registers `srrl/ChargingBay-v0`.

`ChargingBayEnv` (pymunk) loads on first use, and the lidar imports numba (with scipy, ~0.4 s of
CPU) at its first scan: a process that only reads configurations (most `srrl` commands) loads
neither, and one that builds the env for its spaces only (a learner, an actor, the supervisor)
loads pymunk but not numba."""

from typing import Any

import gymnasium as gym

from .config import PRESETS, EnvConfig, make_config

ENV_ID = "srrl/ChargingBay-v0"

if ENV_ID not in gym.registry:
    gym.register(ENV_ID, entry_point="shared.env.charging_bay:ChargingBayEnv")

__all__ = ["ENV_ID", "PRESETS", "ChargingBayEnv", "EnvConfig", "make_config"]


def __getattr__(name: str) -> Any:
    if name == "ChargingBayEnv":
        from .charging_bay import ChargingBayEnv

        return ChargingBayEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), "ChargingBayEnv"})
