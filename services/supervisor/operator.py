"""The operator's side of the supervisor: hard resets waiting for a person, stop and resume, and
the append-only audit log (SPEC §5). The tokens that authenticate an operator: shared/config/
operators.py; the HTTP side: web/.

    op = Operator(robot, audit, auto_ack=False)
    hr = op.request_hard_reset("forward_violation", step)   # the control loop, on HOLD
    op.wait_released(stop, tick)                            # returns once acked and not stopped
    op.ack(hr.id, "alice")                                  # the HTTP API, with a valid token

Thread-safe: the HTTP threads and the control loop meet here, under one lock and condition.
The clock is passed in (`clock`, `wall`), so tests drive time themselves.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

from shared.storage.audit import AuditLog

log = logging.getLogger("srrl.supervisor")


@dataclasses.dataclass
class HardReset:
    id: str
    robot: str
    cause: str
    step: int
    requested_at: float  # unix time
    state: str = "pending"  # pending | done
    acked_at: float | None = None
    acked_by: str | None = None
    waited_s: float | None = None  # robot held waiting for a human
    _requested_mono: float = dataclasses.field(default=0.0, repr=False)

    def public(self) -> dict[str, Any]:
        return {k: v for k, v in dataclasses.asdict(self).items() if not k.startswith("_")}


class Conflict(RuntimeError):
    """A request that the current state refuses (resume while a hard reset is pending)."""


class Operator:
    def __init__(
        self,
        robot: str,
        audit: AuditLog,
        auto_ack: bool,
        clock: Callable[[], float] = time.monotonic,
        wall: Callable[[], float] = time.time,
    ):
        self.robot, self.audit, self.auto_ack = robot, audit, auto_ack
        self.clock, self.wall = clock, wall
        self._cond = threading.Condition()
        self.resets: dict[str, HardReset] = {}
        self.stopped: dict[str, Any] | None = None  # {"reason", "by", "at"} while stopped
        self.held_s = 0.0  # total time held waiting for a human (hard resets)
        self.stopped_s = 0.0  # total time held by the Stop button
        self._stopped_mono = 0.0

    def restore(self) -> int:
        """A restarted supervisor: rebuild the hard resets (pending ones stay pending and still
        need a token), the Stop and the time held from the audit log. Returns the entries read."""
        entries = self.audit.entries()
        with self._cond:
            now, wall = self.clock(), self.wall()
            for e in entries:
                event = e.get("event")
                if event == "hard_reset_requested" and e.get("robot") == self.robot:
                    at = float(e["at"])
                    self.resets[e["id"]] = HardReset(
                        e["id"], self.robot, e["cause"], int(e["step"]), at,
                        _requested_mono=now - max(0.0, wall - at),
                    )  # fmt: skip
                elif event == "hard_reset_acked" and e.get("id") in self.resets:
                    hr = self.resets[e["id"]]
                    hr.state, hr.acked_at, hr.acked_by = "done", e["at"], e["by"]
                    hr.waited_s = float(e.get("waited_s") or 0.0)
                    self.held_s += hr.waited_s
                elif event == "stop" and self.stopped is None:  # (a 2nd Stop changes nothing)
                    self.stopped = {"reason": e.get("reason"), "by": e.get("by"), "at": e["at"]}
                    self._stopped_mono = now - max(0.0, wall - float(e["at"]))
                elif event == "resume" and self.stopped is not None:  # its time stopped too
                    self.stopped_s += max(0.0, float(e["at"]) - float(self.stopped["at"]))
                    self.stopped = None
        return len(entries)

    def last_request(self) -> HardReset | None:
        with self._cond:
            return next(reversed(self.resets.values()), None)

    # --- the control loop's side ----------------------------------------------------------------
    def request_hard_reset(self, cause: str, step: int) -> HardReset:
        with self._cond:
            hr = HardReset(
                f"{self.robot}-{len(self.resets) + 1}",
                self.robot,
                cause,
                step,
                self.wall(),
                _requested_mono=self.clock(),
            )
            self.resets[hr.id] = hr
            self.audit.append(
                event="hard_reset_requested",
                id=hr.id,
                robot=self.robot,
                cause=cause,
                step=step,
                at=hr.requested_at,
            )
            if self.auto_ack:
                self._ack(hr, "auto-ack", auto=True)
            self._cond.notify_all()
            return hr

    def wait_released(
        self,
        hr: HardReset | None,
        stop: threading.Event,
        tick: Callable[[], None],
        period: float = 0.05,
    ) -> bool:
        """Block until `hr` is acked (if given) and the robot is not stopped; False on `stop`.
        `tick` runs every `period` outside the lock (heartbeat, status)."""
        while not stop.is_set():
            with self._cond:
                pending = hr is not None and hr.state != "done"
                if not pending and self.stopped is None:
                    return True
                self._cond.wait(period)
            tick()
        return False

    # --- the HTTP API's side --------------------------------------------------------------------
    def ack(self, reset_id: str, who: str) -> tuple[bool, HardReset]:
        """(changed, entry); KeyError for an unknown id. A second ack changes nothing."""
        with self._cond:
            hr = self.resets[reset_id]
            if hr.state == "done":
                return False, hr
            self._ack(hr, who, auto=False)
            self._cond.notify_all()
            return True, hr

    def _ack(self, hr: HardReset, who: str, auto: bool) -> None:
        hr.state, hr.acked_at, hr.acked_by = "done", self.wall(), who
        hr.waited_s = self.clock() - hr._requested_mono
        self.held_s += hr.waited_s
        self.audit.append(
            event="hard_reset_acked",
            id=hr.id,
            robot=self.robot,
            by=who,
            auto=auto,
            at=hr.acked_at,
            waited_s=hr.waited_s,
        )
        log.info("hard reset %s acknowledged by %s after %.1f s", hr.id, who, hr.waited_s)

    def stop(self, reason: str, who: str) -> dict[str, Any]:
        """Hold the robot; the Stop that holds it is recorded (fsync'ed). Another Stop while it is
        held changes nothing and is not recorded: Stop needs no token, so a client pressing it in
        a loop must not grow the audit log by an fsync'ed line a press."""
        with self._cond:
            if self.stopped is None:
                self.stopped = {"reason": reason, "by": who, "at": self.wall()}
                self._stopped_mono = self.clock()
                self.audit.append(event="stop", robot=self.robot, by=who, reason=reason,
                                  at=self.stopped["at"])  # fmt: skip
                self._cond.notify_all()
            return dict(self.stopped)

    def resume(self, who: str) -> None:
        with self._cond:
            pending = [h.id for h in self.resets.values() if h.state == "pending"]
            if pending:
                raise Conflict(f"hard reset {', '.join(pending)} pending: acknowledge it first")
            if self.stopped is None:
                return  # nothing held: nothing changes, nothing recorded (as a repeated Stop)
            self.stopped_s += self.clock() - self._stopped_mono
            self.stopped = None
            self.audit.append(event="resume", robot=self.robot, by=who, at=self.wall())
            self._cond.notify_all()

    # --- reading --------------------------------------------------------------------------------
    def pending(self) -> list[dict[str, Any]]:
        with self._cond:
            return [h.public() for h in self.resets.values() if h.state == "pending"]

    def listing(self) -> list[dict[str, Any]]:
        with self._cond:
            return [h.public() for h in self.resets.values()]

    def snapshot(self) -> dict[str, Any]:
        with self._cond:
            now = self.clock()
            waiting = sum(
                now - h._requested_mono for h in self.resets.values() if h.state == "pending"
            )
            return {
                "pending_hard_resets": [
                    h.public() for h in self.resets.values() if h.state == "pending"
                ],
                "stopped": None if self.stopped is None else dict(self.stopped),
                "held_s": self.held_s + waiting,
                "stopped_s": self.stopped_s + (now - self._stopped_mono if self.stopped else 0),
                "auto_ack": self.auto_ack,
            }
