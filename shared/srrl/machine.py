"""The SRRL state machine (paper §4.3, Fig. 1; SPEC §3): who acts, where each step is stored.

Pure: no clock, no I/O, no arrays. Observations and actions are opaque objects passed through.
One loop drives it, in-process (the trainer) or distributed (the supervisor):

    m = SRRLMachine(MachineConfig()); m.start(obs)
    while training:
        if m.role is Role.HOLD:  # a human resets the robot to ρ0; a pending bridge row comes back
            bridge = m.hard_reset_done(obs := wait_for_human())
            continue
        action = policy[m.role](obs)
        if m.abort_check_needed(in_T(obs)):  # Eq. 8's preconditions
            verdict = m.judge(R(obs, action), retried=False, action=action)
            if verdict is Verdict.RETRY:  # add N(0, σ²) noise, clip, score again
                action = clip(action + noise)
                verdict = m.judge(R(obs, action), retried=True, action=action)
            if verdict is Verdict.ABORT:  # not executed: RESET acts next, from obs
                continue
        out = m.step(StepEvent(obs, action, reward, next_obs, violation, in_T(next_obs), info))
        # out.transitions → buffers by role; out.trains trains; obs = next_obs
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, Literal

from .counters import Counters, HardResetCause
from .events import MachineConfig, Role, StepEvent, StepOutcome, Transition, Verdict

_Check = Literal["idle", "scoring", "retrying"]


class SRRLMachine:
    """Fig. 1 as a state machine; `counters` is updated in place and may be read at any time."""

    def __init__(self, config: MachineConfig) -> None:
        if not isinstance(config, MachineConfig):
            raise TypeError(f"config must be a MachineConfig, got {type(config).__name__}")
        self.config = config
        self.counters = Counters()
        self._role = Role.HOLD  # before start() the robot must not move either
        self._started = False
        self._obs: Any = None  # the current state, where the next action is taken
        self._episode_steps = 0  # executed steps in the current forward or reset episode
        self._episode_return = 0.0
        self._last_info: Mapping[str, Any] | None = None  # of the last forward step
        self._last_reward = 0.0
        self._pending: tuple[Any, Any] | None = None  # aborted (s, a) awaiting its s′
        self._check: _Check = "idle"

    @property
    def role(self) -> Role:
        return self._role

    @property
    def obs(self) -> Any:
        """The state the next action is taken in (the aborted s of a bridging transition)."""
        return self._obs

    @property
    def episode_steps(self) -> int:
        """Executed steps in the current forward or reset episode."""
        return self._episode_steps

    def start(self, obs: Any) -> None:
        """The initial env reset is done: the first forward episode begins (no hard reset)."""
        if self._started:
            raise RuntimeError("start() called twice; use hard_reset_done() after a hard reset")
        self._started = True
        self._begin(Role.FORWARD, obs)

    def abort_check_needed(self, in_reset_set: bool) -> bool:
        """Whether the forward agent's next action must be scored (Eq. 8, as the public code)."""
        c, in_t = self.config, _flag("in_reset_set", in_reset_set)
        needed = (
            c.mode == "srrl"
            and c.early_abort
            and self._role is Role.FORWARD
            and self.counters.reset_steps >= c.abort_min_reset_steps
            and self._episode_steps >= c.abort_min_forward_steps
            and not in_t
        )
        self._check = "scoring" if needed else "idle"
        return needed

    def judge(self, score: float, retried: bool, action: Any) -> Verdict:
        """Judge the reset agent's score R of `action`, the action about to be executed."""
        expected: _Check = "retrying" if retried else "scoring"
        if self._check != expected:
            raise RuntimeError(
                f"judge(retried={retried}) in role {self._role.value} with check state "
                f"{self._check!r}: call abort_check_needed() first and retry only after RETRY"
            )
        if _finite("score", score) >= self.config.q_min:
            self._check = "idle"
            return Verdict.EXECUTE
        if not retried:
            self._check = "retrying"
            return Verdict.RETRY
        # Eq. 8: (s, a) ∈ E — the action is never executed; RESET takes over from s.
        self.counters.rejected_actions += 1
        self._pending = (self._obs, action)
        self.counters.end_forward_episode(self._episode_return, self._last_info)
        self.counters.request_soft_reset("abort")
        self._begin(Role.RESET, self._obs)
        return Verdict.ABORT

    def step(self, event: StepEvent) -> StepOutcome:
        """Route one executed step and move along Fig. 1's edges."""
        if not self._started or self._role is Role.HOLD:
            raise RuntimeError(f"step() in role {self._role.value}: the robot must not move")
        if self._check != "idle":
            raise RuntimeError(f"step() while the early-abort check is {self._check!r}: judge it")
        if not isinstance(event, StepEvent):
            raise TypeError(f"step() takes a StepEvent, got {type(event).__name__}")
        violation = _flag("StepEvent.violation", event.violation)
        in_t = _flag("StepEvent.in_reset_set", event.in_reset_set)
        task_reward = _finite("StepEvent.reward", event.reward)
        actor, reward = self._role, task_reward
        if actor is Role.RESET and event.reset_reward is not None:
            reward = _finite("StepEvent.reset_reward", event.reset_reward)
        # §4.3: done only for a violation — reaching T is not terminal for the reset agent.
        rows = [Transition(actor, event.obs, event.action, reward, event.next_obs, violation)]
        self._episode_steps += 1
        self._last_reward = task_reward
        self._obs = event.next_obs
        if actor is Role.FORWARD:
            cause = self._forward_step(task_reward, violation, event.info)
        else:
            cause = self._reset_step(violation, in_t, rows)
        if cause is not None:
            self.counters.request_hard_reset(cause)
            self._role = Role.HOLD
        return StepOutcome(tuple(rows), self._role, cause, actor)

    def _forward_step(
        self, reward: float, violation: bool, info: Mapping[str, Any] | None
    ) -> HardResetCause | None:
        """Fig. 1, forward side: violation → hard reset; step limit → soft reset."""
        k = self.counters
        k.forward_steps += 1
        self._episode_return += reward
        self._last_info = info
        at_limit = self._episode_steps >= self.config.forward_step_limit
        if not (violation or at_limit):
            return None
        k.end_forward_episode(self._episode_return, self._last_info)
        if violation:
            k.forward_violations += 1
            return HardResetCause.FORWARD_VIOLATION
        if self.config.mode == "external":  # the baseline: every episode end is a hard reset
            return HardResetCause.EPISODE_END
        k.request_soft_reset("forward_limit")
        self._begin(Role.RESET, self._obs)
        return None

    def _reset_step(
        self, violation: bool, in_t: bool, rows: list[Transition]
    ) -> HardResetCause | None:
        """Fig. 1, reset side: violation or step limit → hard reset; T → FORWARD from here."""
        k = self.counters
        k.reset_steps += 1
        if violation:  # a violation wins over reaching T at the same step (as the public code)
            k.reset_violations += 1
            # Public code: `episode_length < n_step_violation_causality`, after the increment.
            soon = self._episode_steps < self.config.takeover_window
            k.reset_violations_after_takeover += int(soon)
            return HardResetCause.RESET_VIOLATION
        if in_t:  # checked before the limit: reaching T at the last step is a success
            k.finish_soft_reset()
            rows.extend(self._bridge(self._obs))
            self._begin(Role.FORWARD, self._obs)
            return None
        if self._episode_steps >= self.config.reset_step_limit:
            return HardResetCause.RESET_TIMEOUT
        return None

    def hard_reset_done(self, obs: Any) -> Transition | None:
        """A human reset the robot to ρ0: FORWARD starts; returns a pending bridging row."""
        if not self._started or self._role is not Role.HOLD:
            raise RuntimeError(f"hard_reset_done() in role {self._role.value}: none was requested")
        self.counters.log.append(("hard_reset_done", self.counters.executed_steps))
        bridge = self._bridge(obs)
        self._begin(Role.FORWARD, obs)
        return bridge[0] if bridge else None

    def _bridge(self, next_obs: Any) -> list[Transition]:
        """The aborted (s, a) with s′ where FORWARD resumes, done = 0 (SPEC §3; public code)."""
        if self._pending is None:
            return []
        s, a = self._pending
        self._pending = None
        return [Transition(Role.FORWARD, s, a, self._last_reward, next_obs, False)]

    # --- state as plain data (a checkpoint that needs no pickle: shared/storage/checkpoint.py)
    _STATE = ("_started", "_obs", "_episode_steps", "_episode_return")

    def state_dict(self) -> dict[str, Any]:
        """Everything but the config (which the owner rebuilds): numbers, arrays, dicts."""
        out = {name.lstrip("_"): getattr(self, name) for name in self._STATE}
        last = self._last_info
        out.update(
            role=self._role.value,
            last_info=None if last is None else dict(last),
            last_reward=self._last_reward,
            pending=None if self._pending is None else list(self._pending),
            check=self._check,
            counters=self.counters.state_dict(),
        )
        return out

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for name in self._STATE:
            setattr(self, name, state[name.lstrip("_")])
        self._role, self._check = Role(state["role"]), state["check"]
        self._last_reward = float(state["last_reward"])
        self._pending = None if state["pending"] is None else tuple(state["pending"])
        self.counters.load_state_dict(state["counters"])

    def _begin(self, role: Role, obs: Any) -> None:
        self._role, self._obs = role, obs
        self._episode_steps, self._episode_return = 0, 0.0
        self._last_info = None
        self._check = "idle"


def _flag(name: str, value: Any) -> bool:
    """A bool or numpy bool; None and other types are refused rather than read as False."""
    if type(value).__name__ not in ("bool", "bool_"):
        raise TypeError(f"{name} must be a bool, got {value!r}")
    return bool(value)


def _finite(name: str, value: Any) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return x
