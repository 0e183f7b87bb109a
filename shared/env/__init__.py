"""The charging-bay simulator; importing this package registers `srrl/ChargingBay-v0`.

The simulator itself (`ChargingBayEnv`: pymunk, and numba for the lidar, ~0.4 s to import) loads
on first use, so that a process that only reads configurations (a learner, an actor, the
supervisor, most `srrl` commands) does not import what only the simulator needs."""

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
