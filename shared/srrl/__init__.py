"""The SRRL framework (paper §4.3, Fig. 1; SPEC §3): the state machine and what it counts."""

from .counters import Counters, HardResetCause
from .events import (
    ROLES,
    MachineConfig,
    Role,
    StepEvent,
    StepOutcome,
    Transition,
    Verdict,
)
from .machine import SRRLMachine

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
