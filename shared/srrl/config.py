"""The configuration of one SRRL run (SPEC §3): the standalone run's fields (env, length, seed,
cadence) and the machine's, the early abort's and LNT's; validated once."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from ..rl.config import TrainConfig
from .events import MachineConfig
from .lnt import DenseTarget, ResetReward


class SRRLRunConfig(TrainConfig):
    """One SRRL run: the standalone run's fields (env, length, seed, cadence) and SPEC §3's."""

    framework: Literal["srrl", "external"] = Field("srrl", description="srrl or external resets")
    env_id: str = Field("srrl/ChargingBay-v0", description="gymnasium id (needs info['pose'])")
    steps: int = Field(ge=1, description="executed environment steps in total")
    forward_step_limit: int = Field(300, ge=1, description="forward episode length")
    reset_step_limit: int = Field(300, ge=1, description="reset episode length")
    early_abort: bool = Field(True, description="the reset agent may abort forward actions")
    abort_min_reset_steps: int = Field(5000, ge=0, description="reset experience before aborts")
    abort_min_forward_steps: int = Field(15, ge=0, description="forward steps before aborts")
    q_min: float = Field(0.1, description="Q_min of Eq. 8 on the score R ∈ [0, 1]")
    abort_noise_std: float = Field(0.1, ge=0, description="σ of the single noisy retry")
    lnt_reset_reward: float = Field(
        0.05, description="LNT: reset reward inside T (sparse), h of the dense one"
    )
    reset_reward: ResetReward = Field(
        "sparse", description="LNT's reset reward: sparse (public default) or dense (§6.2)"
    )
    dense_target: DenseTarget = Field(
        "reset_set",
        description="dense LNT's target: reset_set, the centre of this episode's T (g + 18.5, "
        "0, 0; public code: valid_reset_interval_center), or spawn_area, `reset_target` (the "
        "paper's §6.2 wording: the centre of ρ0's spawn area)",
    )
    reset_target: tuple[float, float, float] = Field(
        (8.5, 0.0, 0.0), description="dense LNT with dense_target=spawn_area: the target pose"
    )
    lnt_max_return: float = Field(
        15.0,
        gt=0,
        description="LNT abort score (Q̄ + 1)/(K + 1): K, the largest reset return "
        "(public code: 300 steps × 0.05)",
    )
    takeover_window: int = Field(
        50, ge=0, description="reset violations this soon after taking over are counted apart"
    )
    trajectories_kept: int = Field(100, ge=1, description="trajectories per role for the plot")

    def machine_config(self) -> MachineConfig:
        return MachineConfig(
            forward_step_limit=self.forward_step_limit,
            reset_step_limit=self.reset_step_limit,
            early_abort=self.early_abort,
            abort_min_reset_steps=self.abort_min_reset_steps,
            abort_min_forward_steps=self.abort_min_forward_steps,
            q_min=self.q_min,
            abort_noise_std=self.abort_noise_std,
            mode=self.framework,
            takeover_window=self.takeover_window,
        )
