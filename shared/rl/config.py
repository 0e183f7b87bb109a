"""Typed configurations, validated once: the agents (SPEC §2; profiles `paper` and `small`) and
a training run (`TrainConfig`: which env, how long, which seed, how often to report)."""

from __future__ import annotations

import re
from typing import Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from ..env.config import one_line

_DEVICE = re.compile(r"auto|cpu|mps|(cuda|xpu)(:\d+)?")


class SACConfig(BaseModel):
    """SAC and its ensemble variants (REDQ: N = 10, M = 2, UTD 10; LNT: SAC on a reset reward)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    agent: str = Field("sac", description="agent name (sac, redq, lnt, dsac, dredq, wcsac, ebsac)")
    gamma: float = Field(0.99, gt=0, le=1, description="discount γ")
    tau: float = Field(0.005, gt=0, le=1, description="Polyak rate of the target critics")
    batch_size: int = Field(128, ge=1, description="minibatch size")
    actor_lr: float = Field(3e-4, gt=0, description="actor learning rate")
    critic_lr: float = Field(3e-4, gt=0, description="critic learning rate")
    alpha_lr: float = Field(3e-4, gt=0, description="entropy temperature learning rate")
    init_alpha: float = Field(1.0, gt=0, description="initial entropy temperature α")
    autotune_alpha: bool = Field(True, description="learn log α toward the target entropy")
    target_entropy: float | None = Field(None, description="None: −|A|")
    replay_size: int = Field(300_000, ge=1, description="replay buffer capacity")
    warmup_steps: int = Field(5_000, ge=0, description="uniform random actions before learning")
    utd: int = Field(1, ge=1, description="L: updates per environment step")
    n_critics: int = Field(2, ge=1, description="N: critics in the ensemble")
    target_subset: int = Field(2, ge=1, description="M: critics whose min forms the target")
    actor_reduce: Literal["mean", "min"] = Field(
        "min", description="how the actor combines the critics (public code: min for N = 2)"
    )
    hidden: tuple[int, ...] = Field((256, 256), description="actor and critic MLP widths")
    optimizer: Literal["adabelief", "adam"] = Field(
        "adabelief", description="actor/critic optimiser"
    )
    alpha_optimizer: Literal["adabelief", "adam"] = Field("adam", description="α optimiser")
    td_loss: Literal["huber", "mse"] = Field("huber", description="TD loss of scalar critics")
    huber_delta: float = Field(1.0, gt=0, description="δ of the Huber TD loss")
    init: Literal["public", "torch"] = Field(
        "public", description="weight init: the public code's per-layer schemes, or torch's"
    )
    log_std_min: float = Field(-5.0, description="actor log-std clip, low")
    log_std_max: float = Field(2.0, description="actor log-std clip, high")
    device: str = Field(
        "auto",
        description="auto (CUDA if present), cpu, cuda, cuda:1, mps, xpu (checked where it runs)",
    )
    compile: bool = Field(
        False,
        description="capture the whole update as one torch.compile graph (~2x on a CPU; the "
        "first update compiles, tens of seconds)",
    )
    amp: Literal["off", "bf16", "tf32"] = Field(
        "off",
        description="bf16: autocast inside the distributional critics' big layers; tf32: on CUDA "
        "the update's fp32 matmuls on tensor cores in TF32, the public JAX code's default on "
        "A100/H100 (elsewhere fp32: an actor or an evaluation on a CPU host)",
    )

    @field_validator("device")
    @classmethod
    def _device(cls, name: str) -> str:
        # The spelling only: whether the device exists is known where the agent runs (base.py).
        if not _DEVICE.fullmatch(name):
            raise ValueError(f"device {name!r}: expected auto, cpu, cuda, cuda:N, mps or xpu[:N]")
        return name

    @model_validator(mode="after")
    def _check(self) -> SACConfig:
        if self.target_subset > self.n_critics:
            raise ValueError(
                f"target_subset M={self.target_subset} exceeds n_critics N={self.n_critics}"
            )
        if self.log_std_min >= self.log_std_max:
            raise ValueError("log_std_min must be < log_std_max")
        if self.compile and (self.optimizer, self.alpha_optimizer) != ("adabelief", "adam"):
            raise ValueError(
                "compile: the captured update has optimizer adabelief and alpha_optimizer adam"
            )
        return self


class DREDQConfig(SACConfig):
    """DREDQ (Algorithm 1): N IQN critics, element-wise min over M, CVaR actor. DSAC: N = M = 2."""

    agent: str = Field(
        "dredq", description="agent name (sac, redq, lnt, dsac, dredq, wcsac, ebsac)"
    )
    n_critics: int = Field(10, ge=1, description="N: critics in the ensemble")
    utd: int = Field(10, ge=1, description="L: updates per environment step")
    actor_reduce: Literal["mean", "min"] = Field(
        "mean", description="how the actor combines the critics (public code: min for N = 2)"
    )
    critic_hidden: int = Field(256, ge=1, description="first critic layer width (ψ)")
    embedding_dim: int = Field(512, ge=1, description="E: ψ and cosine-embedding width")
    merge_hidden: int = Field(256, ge=1, description="width of W4 after ψ ⊙ e(τ)")
    n_quantiles: int = Field(32, ge=1, description="H: fractions for Z(s, a)")
    n_target_quantiles: int = Field(32, ge=1, description="H′: fractions for the target")
    n_actor_quantiles: int = Field(32, ge=1, description="K: fractions for the actor's risk")
    kappa: float = Field(0.01, gt=0, description="κ of the quantile Huber loss (Eq. 4)")
    risk_measure: Literal["cvar", "wang", "cpw", "neutral"] = Field(
        "cvar", description="distortion risk measure of the actor (Eq. 5–6)"
    )
    risk_param: float = Field(0.25, description="η for cvar (0, 1]; Wang shift; CPW exponent")


class WCSACConfig(DREDQConfig):
    """WCSAC (Yang et al. 2021): SAC reward critics + an IQN safety critic, CVaR cost constraint."""

    agent: str = Field(
        "wcsac", description="agent name (sac, redq, lnt, dsac, dredq, wcsac, ebsac)"
    )
    n_critics: int = Field(2, ge=1, description="N: critics in the ensemble")
    utd: int = Field(1, ge=1, description="L: updates per environment step")
    actor_reduce: Literal["mean", "min"] = Field(
        "min", description="how the actor combines the critics (public code: min for N = 2)"
    )
    risk_param: float = Field(0.5, gt=0, le=1, description="risk level of the cost CVaR")
    kappa: float = Field(1.0, gt=0, description="κ of the cost critic's quantile Huber loss")
    cost_limit: float = Field(1.0, ge=0, description="d: allowed expected episode cost")
    cost_gamma: float = Field(0.99, gt=0, le=1, description="discount of the cost")
    episode_steps: int = Field(300, ge=1, description="T of the per-step cost limit")
    lagrange_lr: float = Field(6e-4, gt=0, description="learning rate of the multiplier")
    init_lagrange: float = Field(0.5, gt=0, description="initial safety multiplier λ")
    damp_scale: float = Field(10.0, ge=0, description="damping of λ in the actor loss")
    lagrange_clip: float = Field(100.0, gt=0, description="λ is clipped to this in the actor")


class EBSACConfig(SACConfig):
    """EBSAC (Eq. 7): SAC without reward; critics regress to K on success examples."""

    agent: str = Field(
        "ebsac", description="agent name (sac, redq, lnt, dsac, dredq, wcsac, ebsac)"
    )
    success_target: float = Field(1.0, gt=0, description="K_ex: critic target on S*")
    violation_value: float = Field(-1.0, description="c on a safety violation")
    n_examples: int = Field(200, ge=1, description="|S*|, drawn once from ρ0")


def _variants() -> dict[str, tuple[type[SACConfig], dict[str, Any]]]:
    return {
        "sac": (SACConfig, {}),
        "lnt": (SACConfig, {"agent": "lnt"}),
        "redq": (SACConfig, {"agent": "redq", "n_critics": 10, "utd": 10, "actor_reduce": "mean"}),
        "dredq": (DREDQConfig, {}),
        "dsac": (DREDQConfig, {"agent": "dsac", "n_critics": 2, "utd": 1, "actor_reduce": "min"}),
        "wcsac": (WCSACConfig, {}),
        "ebsac": (EBSACConfig, {}),
    }


AGENTS = tuple(_variants())
PROFILES = ("paper", "small")

# `small`: the algorithm unchanged, the sizes cut so DREDQ/EBSAC train at ≥ 20 updates/s on 2 CPUs.
_SMALL_QUANTILES = dict(  # the distributional critics' sizes in `small`
    embedding_dim=64,
    n_quantiles=8,
    n_target_quantiles=8,
    n_actor_quantiles=8,
    hidden=(128, 128),
    critic_hidden=128,
    merge_hidden=64,
)
_SMALL = {
    "dredq": dict(_SMALL_QUANTILES, n_critics=4, utd=1),
    "dsac": _SMALL_QUANTILES,
    "wcsac": _SMALL_QUANTILES,
    "redq": dict(n_critics=5, utd=1, hidden=(128, 128)),
    "ebsac": dict(hidden=(128, 128)),
    "sac": dict(hidden=(128, 128)),
    "lnt": dict(hidden=(128, 128)),
}


def agent_config(agent: str, profile: str = "paper", **overrides: Any) -> SACConfig:
    """The named agent's configuration in a profile, with `overrides` (field names) applied."""
    variants = _variants()
    if agent not in variants:
        raise ValueError(f"unknown agent {agent!r}; expected one of {AGENTS}")
    if profile not in PROFILES:
        raise ValueError(f"unknown profile {profile!r}; expected one of {PROFILES}")
    cls, fields = variants[agent]
    values = {**fields, **(_SMALL.get(agent, {}) if profile == "small" else {}), **overrides}
    values["agent"] = agent
    try:
        return cls(**values)
    except ValidationError as err:
        raise ValueError(f"invalid {agent} configuration: {one_line(err, cls)}") from None


def describe(config: SACConfig) -> list[tuple[str, Any, str]]:
    """(field, value, meaning) rows for `srrl config show`."""
    fields = type(config).model_fields
    return [(k, getattr(config, k), fields[k].description or "") for k in fields]


# The run fields that set only the reporting cadence: `--set` routes them to the run, not the agent.
TRAINER_KEYS = ("eval_every", "eval_episodes", "checkpoint_every", "log_every", "stop_at_return")


class TrainConfig(BaseModel):
    """One training run: which env, how long, which seed, and how often to report."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    env_id: str = Field(description="gymnasium id, e.g. Pendulum-v1 or srrl/ChargingBay-v0")
    env_kwargs: dict[str, Any] = Field(default_factory=dict, description="gymnasium.make kwargs")
    steps: int = Field(ge=1, description="environment steps in total")
    seed: int = Field(0, ge=0, description="seeds the agent, replay, env and warm-up actions")
    eval_every: int = Field(5000, ge=1, description="steps between deterministic evaluations")
    eval_episodes: int = Field(5, ge=1, description="episodes per evaluation")
    checkpoint_every: int = Field(10000, ge=1, description="steps between checkpoints")
    log_every: int = Field(1000, ge=1, description="steps between progress lines")
    stop_at_return: float | None = Field(
        None,
        allow_inf_nan=False,
        description="stop early once an eval's return_mean reaches this bar (as SB3's "
        "StopTrainingOnRewardThreshold); None: train all `steps`",
    )
