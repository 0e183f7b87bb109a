"""The supervisor's control loop: the shared SRRL loop, gated by the operator.

Before each decision: a Stop holds the robot until an operator resumes; a hard reset requested by
the machine (role HOLD) holds it until the operator acknowledges (or at once with --auto-ack) —
only then does the loop ask the robot for its state and go on from it. While held, no action is
asked for and no step is sent: nothing moves, whatever an actor would send. No answer from an
actor or the robot holds the robot too (fail safe) until every process it needs is back.
After each decision the status board, the latency histogram and the heartbeat are brought up to
date; while the robot is held, the transitions due go out too (realtime; when it drives they go
out behind each step command).
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np

from shared.srrl import Role
from shared.srrl.loop import SRRLLoop
from shared.storage.metrics import StepLines

from .backend import NoReply, RemoteBackend, Stopped
from .operator import HardReset, Operator
from .peers import Peers
from .web.metrics import Metrics
from .web.view import StatusBoard

log = logging.getLogger("srrl.supervisor")
PUBLISH_S = 0.1  # the board's counters and percentiles: at most 10 times a second


class Control:
    def __init__(
        self,
        loop: SRRLLoop,
        backend: RemoteBackend,
        peers: Peers,
        board: StatusBoard,
        op: Operator,
        beat: Any,
        lines: StepLines,
        prom: Metrics,
        decoders: tuple[Any, ...],
        stop: Any,
        snaps: Any,
        turns: Any = None,
    ):
        self.loop, self.backend, self.robot = loop, backend, backend.robot
        self.peers, self.board, self.op, self.beat, self.lines = peers, board, op, beat, lines
        self.prom, self.decoders, self.stop, self.snaps = prom, decoders, stop, snaps
        self._latency_seen = 0
        self._published_at = 0.0
        # Hard resets asked of the operator (after a restart: the audit's), at most as many as
        # the machine counted: a request made after the checkpoint this run restarted from (its
        # write failed) is waited for before anything moves (`run`), and the machine's next
        # hard reset is asked anew, not taken for it.
        self._hard_resets_seen = min(len(op.resets), loop.machine.counters.hard_resets)
        self.turns = turns  # a fleet in lockstep: the round-robin (turns.py); else None

    def run(self, max_steps: int) -> None:
        loop, c = self.loop, self.loop.machine.counters
        while loop.steps < max_steps and not self.stop.is_set():
            stopped = self.op.stopped
            if stopped is not None:
                log.info("stopped by %s: %s", stopped["by"], stopped["reason"])
                if not self._held_until_released(None):
                    break
                log.info("resumed")
                continue
            if loop.machine.role is Role.HOLD and not self._hard_reset():
                break
            hr = self.op.last_request()
            if loop.machine.role is not Role.HOLD and hr is not None and hr.state != "done":
                log.warning(
                    "hard reset %s was requested after the checkpoint this run went on from: "
                    "the robot is held until an operator acknowledges it",
                    hr.id,
                )
                if not self._held_until_released(hr):
                    break
                continue
            before = loop.steps
            try:
                if self.turns is not None:
                    released = lambda: self.op.stopped is not None  # noqa: E731
                    if not self.turns.wait(loop.steps, self.while_held, released):
                        continue  # the operator's Stop: held above, then the turn again
                loop.step()
                if self.turns is not None and loop.steps != before:
                    self.turns.stepped(loop.steps)  # its acks first (a shutdown may cut them)
                elif loop.steps != before and loop.steps % self.lines.run.log_every == 0:
                    # Lockstep: the step's acks (its updates done) before its `update` line
                    # counts them, as the in-process trainer's does; else the line is one
                    # step's updates behind. (Realtime: nothing in flight; not waited for.)
                    self.backend.feed.settle()
            except NoReply as err:  # fail safe: stop the robot, ask again next period
                log.warning("%s: holding the robot", err)
                self.resume_from(self.robot.hold())
                if not self._wait_back():
                    break
            except Stopped:
                break
            if loop.steps != before:
                self.lines.after_step(loop.steps, self.peers.total_updates(), max_steps)
                self.board.record(loop.steps, c.snapshot)  # called only when a point is due
                self.snaps.tick()
            self.publish()
        if self.stop.is_set():
            log.info("stopped at step %d", loop.steps)
            return
        if loop.machine.role is Role.HOLD:
            self._hard_reset_at_end()
        if self.turns is not None:
            self.turns.finish(loop.steps)  # the round goes on without it

    def _held_until_released(self, hr: HardReset | None) -> bool:
        """Hold the robot until the operator releases it (`hr` acknowledged, if given, and no
        Stop), then go on from its state at that moment: someone may have moved it meanwhile.
        False on shutdown."""
        held = self.robot.hold()
        if not self.op.wait_released(hr, self.stop, self.while_held):
            return False
        now = self.robot.hold()
        self.resume_from(now if now is not None else held)
        return True

    def _wait_back(self) -> bool:
        """After a failed request the robot is held: go on once every process is alive again
        (a killed actor or sim restarted by `srrl up` or compose), at once if all are; the
        request is then made again. False on shutdown."""
        said = False
        while missing := self._needed_missing():
            if not said:
                log.warning("holding the robot until %s are back", ", ".join(missing))
                said = True
            self.while_held()
            if self.stop.wait(0.1):
                return False
        if said:
            log.info("every process is back: going on")
        if self.robot.restarted():  # (it may be back before its absence was seen)
            log.warning("the robot's driver needs a new start (it was restarted, its "
                        "readings were lost, or its pose jumped): starting it again")  # fmt: skip
            self.resume_from(self.robot.restart())
        elif said:
            self.resume_from(self.robot.hold())  # its state now (it may have moved)
        return True

    def _needed_missing(self) -> list[str]:
        """Who is needed and not alive; in realtime the robot does not wait for a learner."""
        missing = self.peers.missing()
        if not self.backend.lockstep:
            missing = [n for n in missing if not n.startswith("learner-")]
        return missing

    def resume_from(self, held: Any) -> None:
        """Go on from the state the robot reports after a hold (it may have changed: a real
        robot brakes; a person may have moved it), unless a hard reset will report it anyway."""
        if held is not None and self.loop.machine.role is not Role.HOLD:
            self.loop.obs, self.loop.info = np.array(held.obs), held.info

    def _hard_reset(self) -> bool:
        """The machine asked for a hard reset: hold, wait for the human; False on shutdown."""
        c, held = self.loop.machine.counters, False
        if c.hard_resets == self._hard_resets_seen:
            hr = self.op.last_request()  # requested before a restart of the supervisor?
            if hr is None or hr.state == "done":
                return True  # acknowledged already; the robot's report failed: ask it again
            cause = hr.cause
            log.warning("hard reset %s (%s) was requested before a restart", hr.id, cause)
        else:
            hr, cause, held = self._request_hard_reset()
        if hr.state != "done":
            if not held:
                self.robot.hold()
            log.warning(
                "hard reset %s (%s) requested: the robot is held until an operator acknowledges it",
                hr.id,
                cause,
            )
        self.publish(force=True)
        if not self.op.wait_released(hr, self.stop, self.while_held):
            return False
        self._hard_reset_line(hr, cause)
        return True

    def _request_hard_reset(self) -> tuple[HardReset, str, bool]:
        """The machine's newest hard reset, asked of the operator: (entry, cause, held)."""
        c = self.loop.machine.counters
        self._hard_resets_seen = c.hard_resets
        cause = next(e[1] for e in reversed(c.log) if e[0] == "hard_reset")
        # Stop the robot first (held, it stands: its deadman does not run while the state is
        # written), then HOLD on disk before the request: a restart cannot skip the human.
        held = self.robot.hold() is not None
        self.snaps.now()
        return self.op.request_hard_reset(cause, self.loop.steps), cause, held

    def _hard_reset_at_end(self) -> None:
        """The last step ended in a hard reset: the machine counted it (as the in-process
        trainer does, so summary.json says it), so it is asked for too — the audit log, the API
        and metrics.jsonl count the same resets, and the robot, left where it stopped, needs it
        before it drives again. Not waited for: the run is over. With --auto-ack it is done
        at once as every other; else it stays pending for a person, and a run that goes on
        from this folder waits for its ack as after any restart."""
        if self.loop.machine.counters.hard_resets == self._hard_resets_seen:
            return  # asked for already (before a restart)
        hr, cause, _ = self._request_hard_reset()
        if hr.state == "done":
            self._hard_reset_line(hr, cause)
        else:
            log.warning(
                "hard reset %s (%s) requested at the last step: the robot needs it before it "
                "drives again",
                hr.id,
                cause,
            )
        self.publish(force=True)

    def _hard_reset_line(self, hr: HardReset, cause: str) -> None:
        self.lines.metrics.write(
            "hard_reset",
            self.loop.steps,
            id=hr.id,
            cause=cause,
            waited_s=hr.waited_s,
            by=hr.acked_by,
            auto=hr.acked_by == "auto-ack",
        )

    def while_held(self) -> None:
        """Every 50-100 ms while the robot is held: what a step would have done meanwhile —
        the transitions due go out (realtime), the status and the heartbeat are brought up."""
        self.backend.feed.publish_due()
        self.publish()

    def publish(self, force: bool = False) -> None:
        """After every decision: the status board, the latency histogram and the heartbeat —
        steps and mode at once, the rest (counters, percentiles) at most 10 times a second."""
        loop, b, robot, c = self.loop, self.backend, self.robot, self.loop.machine.counters
        fresh = min(robot.latency_total - self._latency_seen, len(robot.latency_ms))
        for ms in robot.latency_ms[len(robot.latency_ms) - fresh :]:
            self.prom.latency.observe(ms / 1e3)
        self._latency_seen = robot.latency_total
        self.board.update_loop(steps=loop.steps, mode=loop.machine.role.value)
        self.board.trace(loop.obs, loop.info, loop.machine.role.value)
        now = time.monotonic()
        if not force and now - self._published_at < PUBLISH_S:
            return
        self._published_at = now
        lat = robot.latency_ms[-1000:]
        p50, p99 = np.percentile(lat, [50, 99]) if lat else (None, None)
        self.board.update_loop(
            hard_resets=c.hard_resets,
            hard_resets_by_cause=dict(c.hard_resets_by_cause),
            counters=c.snapshot(),
            missed_replies=b.missed,
            unsent_transitions=b.feed.unsent(),
            deadman=robot.deadman,
            checkpoint_failures=self.snaps.failures,
            latency_ms_p50=None if p50 is None else float(p50),
            latency_ms_p99=None if p99 is None else float(p99),
        )
        dropped = sum(d.total for d in self.decoders)
        self.board.set_dropped({"supervisor": dropped} if dropped else {})
        self.beat.tick({"steps": loop.steps})
