"""The robot side of the robot-driver contract (docs/robot-driver.md), for every driver (the
simulator, a ROS 2 robot): each command executed at most once (`Replies`), and the realtime
pacing — a fixed control grid and the deadman (`Pacer`). Pure: the time is passed in."""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import Any

from shared.transport.messages import Command, Observation, encode, is_finite_number, wire_info


class NotStarted(ValueError):
    """A command that needs a started robot, before its start: the first after this driver
    began (a driver restarted under a supervisor that holds the robot), or, on a ROS 2 robot,
    the first after an outage or a pose jump (a new epoch). Refused without a reply, as any bad
    command, but part of recovering: the driver's zeros hold the robot until the supervisor
    starts it, so drivers log it as a warning, not an error."""


def refusal_level(err: Exception) -> int:
    """The log level of a refused command: a warning for `NotStarted` (recovering), else an
    error (a bad command)."""
    return logging.WARNING if isinstance(err, NotStarted) else logging.ERROR


def identity(pid: int | None, stats: Mapping[str, Any]) -> tuple[int | None, int]:
    """Who answers for the robot, from its driver's heartbeat: (pid, epoch). A new pid is a new
    process; a new epoch the same one after an outage or a pose jump (a ROS 2 robot). Either
    way the robot must be started again. `stats` come off the wire, untrusted: an epoch that
    is not a finite number (a text, a bool) reads as 0."""
    epoch = stats.get("epoch", 0)
    return pid, int(epoch) if is_finite_number(epoch) else 0


class Replies:
    """The newest command executed and its Observation: a resend (a seq not newer) gets the
    same bytes again and is not executed twice. `start` begins a new numbering (a restarted
    supervisor numbers from 1 again)."""

    def __init__(self) -> None:
        self.last_seq = -1
        self.last_reply: bytes | None = None

    def resend_of(self, cmd: Command) -> bytes | None:
        if cmd.kind == "start":
            self.last_seq = -1
        if cmd.seq <= self.last_seq and self.last_reply is not None:
            return self.last_reply
        return None

    def executed(self, cmd: Command, robot: str, obs: Any, reward: float, terminated: bool,
                 info: dict[str, Any], examples: Any, deadman: int) -> bytes:  # fmt: skip
        """`cmd` was executed: its Observation (the env's info as plain values), encoded and
        kept for a resend."""
        reply = Observation(robot=robot, seq=cmd.seq, kind=cmd.kind, obs=obs, reward=float(reward),
                            terminated=bool(terminated), info=wire_info(info), examples=examples,
                            deadman=deadman)  # fmt: skip
        self.last_seq, self.last_reply = cmd.seq, encode(reply)
        return self.last_reply


class Pacer:
    """Realtime pacing of one robot, the time passed in (`now`, seconds on a monotonic clock).

    A step command is applied on the next tick of a fixed 1/dt grid (`due_in`). While the robot
    drives — after a step's observation went out — the deadman runs: no command within
    `deadline` seconds stops the robot (`missed`; on this simulator, time stands still). It
    does not run while the robot stands (after start, a hard reset, or a hold). Lockstep: no
    grid, no deadman."""

    POLL_S = 0.1  # the longest wait for a command while nothing is due

    def __init__(self, realtime: bool, dt: float, deadline: float):
        self.realtime, self.dt, self.deadline = realtime, dt, deadline
        self.driving_since: float | None = None  # the newest step's observation went out
        self._tick: float | None = None

    def wait_s(self, now: float) -> float:
        """How long to wait for the next command: until the deadline itself while driving."""
        if self.realtime and self.driving_since is not None:
            return min(max(self.driving_since + self.deadline - now, 0.0) + 1e-4, self.POLL_S)
        return self.POLL_S

    def missed(self, now: float) -> bool:
        """No command came in time while driving: the robot stops (a new window starts)."""
        late = self.driving_since is not None and now - self.driving_since > self.deadline
        if self.realtime and late:
            self.driving_since = now
            return True
        return False

    def due_in(self, kind: str, now: float) -> float:
        """Seconds until a `kind` command is applied (realtime steps: the next tick)."""
        if not (self.realtime and kind == "step"):
            self._tick = None
            return 0.0
        if self._tick is None:
            self._tick = now
            return 0.0
        self._tick += self.dt
        wait = self._tick - now
        if wait < -self.dt:  # more than a period late (the robot was stopped): a new grid
            self._tick = now
        return max(wait, 0.0)

    def answered(self, kind: str, now: float) -> None:
        """The observation of a `kind` command went out."""
        self.driving_since = now if kind == "step" else None
