"""The SRRL framework (paper §4.3, Fig. 1; SPEC §3): the state machine and what it counts."""

from .counters import Counters, HardResetCause
from .machine import (
    ROLES,
    MachineConfig,
    Role,
    SRRLMachine,
    StepEvent,
    StepOutcome,
    Transition,
    Verdict,
)

__all__ = [
    "ROLES",
    "Counters",
    "HardResetCause",
    "MachineConfig",
    "Role",
    "SRRLMachine",
    "StepEvent",
    "StepOutcome",
    "Transition",
    "Verdict",
]
