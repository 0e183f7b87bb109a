"""What the SRRL state machine counts and reports (SPEC §3 "Counted and reported"; Tables 2, 3).

`Counters` is plain data: the machine (shared/srrl/machine.py) is its only writer; trainers,
the supervisor and its page read it, and `snapshot()` flattens it into JSON-ready numbers. Time
held waiting for a human needs a clock, so the supervisor measures it, not this module.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from enum import StrEnum
from typing import Any

DELTAS = ("delta_x", "delta_y", "delta_theta", "delta_v")  # final deviations (Tables 2 and 3)
WINDOW = 100  # SPEC §3: soft-reset share "among the last 100 requested resets"

Event = tuple[Any, ...]  # ("abort", step), ("hard_reset", cause, step), ...: see `Counters.log`


class HardResetCause(StrEnum):
    """Why the robot must be reset by a human (Fig. 1's arrows into "hard reset")."""

    FORWARD_VIOLATION = "forward_violation"
    RESET_VIOLATION = "reset_violation"
    RESET_TIMEOUT = "reset_timeout"  # the reset agent's step limit (Fig. 1 caption)
    EPISODE_END = "episode_end"  # mode "external": every forward step limit is a hard reset


def _zero_causes() -> dict[str, int]:
    return {cause.value: 0 for cause in HardResetCause}


def _mean(values: list[float]) -> float | None:
    return sum(values) / len(values) if values else None


@dataclass
class Counters:
    """Running totals of one SRRL run; `step` in the event log counts executed steps so far.

    Event log kinds: ("abort", step) — an early abort (Eq. 8) requested a soft reset;
    ("forward_limit", step) — the forward step limit requested a soft reset; ("soft_reset", step)
    — the reset agent reached T; ("hard_reset", cause, step) — a hard reset was requested;
    ("hard_reset_done", step) — a human confirmed it.
    """

    forward_steps: int = 0
    reset_steps: int = 0
    forward_episodes: int = 0  # finished forward episodes: len(forward_returns)
    forward_returns: list[float] = field(default_factory=list)
    forward_violations: int = 0
    reset_violations: int = 0
    reset_violations_after_takeover: int = 0  # of those, within the takeover window (machine)
    hard_resets: int = 0  # requested (counted when requested, not when done)
    hard_resets_by_cause: dict[str, int] = field(default_factory=_zero_causes)
    resets_requested: int = 0  # soft resets requested: step limit or early abort
    soft_reset_successes: int = 0
    soft_reset_outcomes: deque[bool] = field(default_factory=lambda: deque(maxlen=WINDOW))
    rejected_actions: int = 0  # ABORT verdicts: actions never executed
    forward_final_deviations: list[dict[str, float]] = field(default_factory=list)
    log: list[Event] = field(default_factory=list)

    @property
    def executed_steps(self) -> int:
        """Steps the robot actually executed, both roles together."""
        return self.forward_steps + self.reset_steps

    @property
    def soft_reset_share_last100(self) -> float | None:
        """Successes / finished requested resets among the last 100 finished; None before any."""
        n = len(self.soft_reset_outcomes)
        return sum(self.soft_reset_outcomes) / n if n else None

    @property
    def steps_per_hard_reset(self) -> float:
        """Executed steps per hard reset (Table 2); the step count itself before the first."""
        return self.executed_steps / max(1, self.hard_resets)

    def end_forward_episode(self, episode_return: float, info: Mapping[str, Any] | None) -> None:
        """Record a finished forward episode and the deviations its last step's info holds."""
        self.forward_episodes += 1
        self.forward_returns.append(float(episode_return))
        if info is not None:
            deviation = {k: float(info[k]) for k in DELTAS if k in info}
            if deviation:
                self.forward_final_deviations.append(deviation)

    def request_soft_reset(self, kind: str) -> None:
        """A soft reset begins (kind "abort" or "forward_limit")."""
        self.resets_requested += 1
        self.log.append((kind, self.executed_steps))

    def finish_soft_reset(self) -> None:
        """The reset agent reached T: the requested reset finished as a success."""
        self.soft_reset_successes += 1
        self.soft_reset_outcomes.append(True)
        self.log.append(("soft_reset", self.executed_steps))

    def request_hard_reset(self, cause: HardResetCause) -> None:
        """A hard reset is requested; one from the reset role finishes its requested reset."""
        self.hard_resets += 1
        self.hard_resets_by_cause[cause.value] += 1
        if cause in (HardResetCause.RESET_VIOLATION, HardResetCause.RESET_TIMEOUT):
            self.soft_reset_outcomes.append(False)
        self.log.append(("hard_reset", cause.value, self.executed_steps))

    def state_dict(self) -> dict[str, Any]:
        """Plain data (lists, dicts, tuples, numbers): the supervisor's checkpoint. The lists are
        shallow copies (a C-level copy, fast even late in a long run): their items are never
        changed once appended, so the copy stays right while the machine goes on."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        for name, value in out.items():
            if isinstance(value, list | dict | deque):
                out[name] = dict(value) if isinstance(value, dict) else list(value)
        return out

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for f in fields(self):
            setattr(self, f.name, state[f.name])
        self.soft_reset_outcomes = deque(state["soft_reset_outcomes"], maxlen=WINDOW)
        self.log = [tuple(e) for e in state["log"]]
        self.hard_resets_by_cause = {**_zero_causes(), **state["hard_resets_by_cause"]}

    def snapshot(self) -> dict[str, float | int | None]:
        """Flat JSON-ready numbers; None where nothing has happened yet (no NaN on the wire)."""
        last = self.forward_returns[-WINDOW:]
        out: dict[str, float | int | None] = {
            "forward_steps": self.forward_steps,
            "reset_steps": self.reset_steps,
            "executed_steps": self.executed_steps,
            "forward_episodes": self.forward_episodes,
            "forward_return_last": self.forward_returns[-1] if self.forward_returns else None,
            "forward_return_mean_last100": _mean(last),
            "forward_violations": self.forward_violations,
            "reset_violations": self.reset_violations,
            "reset_violations_after_takeover": self.reset_violations_after_takeover,
            "hard_resets": self.hard_resets,
            **{f"hard_resets_{k}": v for k, v in self.hard_resets_by_cause.items()},
            "resets_requested": self.resets_requested,
            "soft_reset_successes": self.soft_reset_successes,
            "soft_reset_share_last100": self.soft_reset_share_last100,
            "rejected_actions": self.rejected_actions,
            "steps_per_hard_reset": self.steps_per_hard_reset,
        }
        recent = self.forward_final_deviations[-WINDOW:]
        for k in DELTAS:
            values = [d[k] for d in recent if k in d]
            out[f"final_{k}_last"] = values[-1] if values else None
            out[f"final_{k}_mean_last100"] = _mean(values)
        return out
