"""What the SRRL state machine (machine.py) is configured with, takes and gives: its
configuration (SPEC §3's numbers), the roles, an abort check's verdict, one executed step, the
transition stored for a role, and the step's outcome. Pure data, validated where it is made."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, Literal

from .counters import HardResetCause

Mode = Literal["srrl", "external"]


class Role(StrEnum):
    """Who controls the robot (Fig. 1): the task agent, the reset agent, or nobody."""

    FORWARD = "forward"
    RESET = "reset"
    HOLD = "hold"  # hard reset requested: the robot must not move until `hard_reset_done`


ROLES = (Role.FORWARD.value, Role.RESET.value)  # the roles that act and learn (an actor and a
# learner process each in the services)


class Verdict(StrEnum):
    """The early-abort decision on the forward agent's proposed action (Eq. 8)."""

    EXECUTE = "execute"
    RETRY = "retry"  # below Q_min once: add N(0, abort_noise_std²) noise, clip, score again
    ABORT = "abort"  # below Q_min after the retry: not executed, RESET takes over


@dataclass(frozen=True)
class MachineConfig:
    """SPEC §3's numbers; mode "external" is the baseline SAC with external resets."""

    forward_step_limit: int = 300
    """Forward episode length; reaching it requests a soft reset (a hard one in "external")."""
    reset_step_limit: int = 300
    """Reset episode length; reaching it without reaching T is a hard reset (Fig. 1 caption)."""
    early_abort: bool = True
    """Let the reset agent's critic veto forward actions (Eq. 8)."""
    abort_min_reset_steps: int = 5000
    """Executed reset-agent steps before its critic is trusted (public code: learning_starts)."""
    abort_min_forward_steps: int = 15
    """Forward steps in the current episode before an abort is possible."""
    q_min: float = 0.1
    """Q_min of Eq. 8 on the score R(s, a) = (mean_i Q̄_reset,i + 1)/(K_ex + 1)."""
    abort_noise_std: float = 0.1
    """σ of the retry's action noise; the caller draws it, the machine only carries it."""
    mode: Mode = "srrl"
    """"srrl": Fig. 1; "external": every forward episode end is a hard reset, no reset agent."""
    takeover_window: int = 50
    """A reset violation at a reset step < this is also counted as "after takeover": the forward
    agent probably caused it (public code: n_step_violation_causality = 50)."""

    def __post_init__(self) -> None:
        limits = ("forward_step_limit", "reset_step_limit")
        counts = ("abort_min_reset_steps", "abort_min_forward_steps", "takeover_window")
        for name in (*limits, *counts):
            value, lowest = getattr(self, name), int(name in limits)
            if isinstance(value, bool) or not isinstance(value, int) or value < lowest:
                raise ValueError(f"{name} must be an int ≥ {lowest}, got {value!r}")
        if not isinstance(self.early_abort, bool):
            raise ValueError(f"early_abort must be a bool, got {self.early_abort!r}")
        for name, lowest in (("q_min", -math.inf), ("abort_noise_std", 0.0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{name} must be a number, got {value!r}")
            if not (math.isfinite(value) and value >= lowest):
                raise ValueError(f"{name} must be finite and ≥ {lowest}, got {value!r}")
        if self.mode not in ("srrl", "external"):
            raise ValueError(f"mode must be 'srrl' or 'external', got {self.mode!r}")


@dataclass(frozen=True)
class StepEvent:
    """One executed step; `in_reset_set` says whether next_obs lies in T (Eq. 9)."""

    obs: Any
    action: Any
    reward: float  # the task reward; the bridging transition takes it (as the public code)
    next_obs: Any
    violation: bool  # a fatal safety-constraint violation ended the step
    in_reset_set: bool
    info: Mapping[str, Any] | None = None  # delta_x … delta_v are recorded at a forward end
    reset_reward: float | None = None  # the reset role's reward (LNT); None: `reward`


@dataclass(frozen=True)
class Transition:
    """A row for the replay buffer of `role`; done only for a violation (paper §4.3)."""

    role: Role
    obs: Any
    action: Any
    reward: float
    next_obs: Any
    done: bool


@dataclass(frozen=True)
class StepOutcome:
    """What one executed step produced: rows to store, who acts next, who trains."""

    transitions: tuple[Transition, ...]  # the executed step first, then a bridging row if any
    role: Role  # the role after this step
    hard_reset: HardResetCause | None  # set when this step requested a hard reset
    trains: Role  # only the learner of the role that executed the step trains (SPEC §3)
