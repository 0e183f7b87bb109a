"""A fleet in lockstep: the robots step in a fixed round-robin, so that a seeded run is
reproducible (each robot's `episode` and `counters` lines the same in two runs).

Robot i of the order r0 … rN-1 may execute its step k+1 when every robot before it has executed
k+1 steps and every robot after it k (a finished robot is passed over): r0, r1, …, rN-1, r0, …
Each supervisor announces its count (`Turn`, on srrl/<robot>/turn) after its step's
transitions are acknowledged by the learners, with the weights versions those acks gave; the next
robot asks the actors for at least those versions. Nobody else steps meanwhile, so the learners
take every robot's transitions in the same order and the fleet's actor answers with the same
weights and the same draws, run after run. The rule never deadlocks: the robot with the fewest
steps (the first of them in the order) may always step.

A robot held for a person or by Stop holds the round (lockstep is a simulation's mode; a real
robot runs in realtime, where no robot waits for another). Announcements are repeated every
0.5 s while a robot waits, so a lost one or a restarted supervisor costs at most that.
"""

from __future__ import annotations

import logging
import queue
import time
from collections.abc import Callable
from typing import Any

from shared.transport.messages import Turn, encode

from .robot_link import Stopped
from .wiring import Link, Wiring

log = logging.getLogger("srrl.supervisor")
REPEAT_S = 0.5
TICK_S = 0.05


def may_step(order: list[str], me: str, steps: int, known: dict[str, Turn],
             max_steps: int | None = None) -> bool:  # fmt: skip
    """Whether robot `me`, with `steps` executed, may execute its next one (pure). A robot
    that said it is done, or reached `max_steps` (every robot's run has the same length), is
    passed over."""
    mine = order.index(me)
    for j, robot in enumerate(order):
        if robot == me:
            continue
        turn = known.get(robot)
        if turn is None:
            return False  # not heard of yet: every robot is in the round from its start
        done = turn.done or (max_steps is not None and turn.seq >= max_steps)
        if not done and turn.seq < (steps + 1 if j < mine else steps):
            return False
    return True


def last_to_step(order: list[str], known: dict[str, Turn]) -> Turn | None:
    """The announcement of the step executed last in the round (its versions are the newest)."""
    stepped = [t for t in known.values() if t.seq > 0 and t.robot in order]
    return max(stepped, key=lambda t: (t.seq, order.index(t.robot)), default=None)


class Turns(Link):
    def __init__(self, wiring: Wiring, order: list[str], feed: Any, max_steps: int | None = None,
                 finished: Callable[[str], bool] = lambda robot: False):  # fmt: skip
        super().__init__(wiring)
        if self.keys.robot not in order:
            raise ValueError(f"robot {self.keys.robot} is not in the fleet {order}")
        self.order, self.me, self.feed = list(order), self.keys.robot, feed
        self.max_steps = max_steps
        self.finished = finished  # whether a robot's run is over (its summary): one that ended
        # before this supervisor (re)started announces nothing any more
        self.inbox = self.bus.subscribe(self.keys.turns(), tag="turn")
        self.pub = self.bus.publisher(self.keys.turn(), "data")
        self.known: dict[str, Turn] = {}
        self._said: tuple[int, bool] | None = None
        self._said_at = 0.0
        self.waited_s = 0.0

    def _drain(self, timeout: float = 0.0) -> None:
        """Take the announcements that came (waiting up to `timeout` for the first)."""
        while True:
            try:
                _, key, raw = self.inbox.get(timeout=timeout)
            except queue.Empty:
                return
            timeout = 0.0
            turn = self.decoder(raw, Turn, source=key)
            if turn is not None and turn.robot in self.order and turn.robot != self.me:
                self.known[turn.robot] = turn  # the newest: a restarted robot may count lower

    def _look_for_finished(self) -> None:
        for robot in self.order:
            turn = self.known.get(robot)
            if robot != self.me and (turn is None or not turn.done) and self.finished(robot):
                self.known[robot] = Turn(robot=robot, seq=turn.seq if turn else 0,
                                         forward_version=0, reset_version=0, done=True)  # fmt: skip

    def announce(self, steps: int, done: bool = False) -> None:
        v = self.feed.expected
        msg = Turn(robot=self.me, seq=steps, forward_version=v["forward"],
                   reset_version=v["reset"], done=done)  # fmt: skip
        if self.pub.matching or len(self.order) == 1:
            self.pub.put(encode(msg))
        self._said, self._said_at = (steps, done), time.monotonic()

    def wait(self, steps: int, tick: Callable[[], None], interrupted: Callable[[], bool]) -> bool:
        """Until it is this robot's turn (True), or the operator's Stop came meanwhile (False:
        the caller holds the robot first). Stopped on shutdown."""
        t0 = ticked = time.monotonic()
        self._drain()
        while True:
            if self._said != (steps, False) or time.monotonic() - self._said_at > REPEAT_S:
                self.announce(steps)
                self._look_for_finished()
            if may_step(self.order, self.me, steps, self.known, self.max_steps):
                break
            if interrupted():
                return False
            if self.stop.is_set():
                raise Stopped()
            if time.monotonic() - ticked > TICK_S:  # the page and heartbeat meanwhile
                tick()
                ticked = time.monotonic()
            self._drain(0.005)
        self.waited_s += time.monotonic() - t0
        last = last_to_step(self.order, self.known)
        if last is not None:  # the actors must hold the weights that step's updates made
            e = self.feed.expected
            e["forward"] = max(e["forward"], last.forward_version)
            e["reset"] = max(e["reset"], last.reset_version)
        return True

    def finish(self, steps: int) -> None:
        """The run is over for this robot: said a few times (no one waits for it again)."""
        for _ in range(3):
            self.announce(steps, done=True)
            if self.stop.wait(0.2):
                return

    def stepped(self, steps: int) -> None:
        """After an executed step: its acks (the learners' updates done), then the count."""
        self.feed.settle()
        self.announce(steps)
