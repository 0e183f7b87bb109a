"""`srrl eval`'s side of the robot-driver contract, one command at a time, as the supervisor's
RobotLink: the same commands, each resent with its seq until answered, a step within the
driver's deadman. The driver's heartbeat says who answers — (pid, epoch), taken after each
start from a heartbeat that came after its answer — so that a command unanswered because the
driver needs a new start (restarted; a ROS 2 driver's readings lost or its pose jumped: a new
epoch) raises `Restarted` at once instead of being resent in vain.
"""

from __future__ import annotations

import logging
import math
import queue
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from shared.runtime.driver import identity
from shared.runtime.service import Service
from shared.transport.messages import Command, Heartbeat, Observation, encode

log = logging.getLogger("srrl.eval")

ANSWER_S, TRIES = 0.5, 20  # a command unanswered this long is sent again, this many times
BEAT_WAIT_S = 1.5  # after a start's answer: how long the driver's next heartbeat is waited for
ALIVE_S = 3.0  # a driver heard from this recently is up: its start is asked for until answered


class Restarted(RuntimeError):
    """The robot's driver needs a new start: restarted, or its readings lost or its pose
    jumped (a ROS 2 driver's new epoch). The episode under way cannot go on."""


class Stopped(RuntimeError):
    """An operator pressed Stop on the page: no step is sent until Resume (the episode under
    way cannot go on either: it is abandoned). Not a `Restarted`: a handler of those must not
    swallow a Stop."""


class RobotClient:
    def __init__(self, svc: Service, seed: int, halted: Callable[[], bool] = lambda: False):
        self.svc, self.robot, self.seed = svc, svc.keys.robot, seed
        self.inbox = svc.bus.subscribe(svc.keys.obs(), control=True)
        self.pub = svc.bus.publisher(svc.keys.cmd(), "control")
        self.beat = svc.bus.subscribe_latest(svc.keys.heartbeat(f"sim-{self.robot}"))
        self.seen: tuple[int | None, int] = (None, 0)  # the driver's newest (pid, epoch)
        self.heard_at = -math.inf  # when its newest heartbeat was taken (monotonic)
        self.started_as: tuple[int | None, int] | None = None  # at the last start (None: unknown)
        self.seq = 0
        self.halted = halted  # the page's Stop is in force: a step raises Stopped
        self.stats: Callable[[], dict[str, Any]] = dict  # the heartbeat's, at every try of a send

    def driver(self) -> tuple[int | None, int]:
        """The driver's newest (pid, epoch), from its heartbeat (shared/runtime/driver.py)."""
        raw = self.beat()
        hb = None if raw is None else self.svc.decoder(raw, Heartbeat, source="driver heartbeat")
        if hb is not None:
            self.seen = identity(hb.pid, hb.stats)
            self.heard_at = time.monotonic()
        return self.seen

    def needs_start(self) -> bool:
        """The driver is not the one started last (another pid, another epoch)."""
        now = self.driver()
        if self.started_as is None:  # no heartbeat came after the start: the first one is it
            self.started_as = now if now[0] is not None else None
            return False
        return now != self.started_as

    def start(self) -> Observation:
        obs = self.send("start", seed=self.seed)
        self.driver()  # what came before the answer is taken: the next one came after it
        began, taken = time.monotonic(), self.heard_at
        while self.heard_at == taken and time.monotonic() - began < BEAT_WAIT_S:
            time.sleep(0.02)
            self.driver()
        self.started_as = self.seen if self.heard_at != taken else None
        return obs

    def send(self, kind: str, action: np.ndarray | None = None, **extra: Any) -> Observation:
        """The driver's answer to a new command; `Restarted` when it needs a new start (not for
        a start: one is asked for as long as the driver is up), `Stopped` for a step while the
        page's Stop is in force (a step resent too), RuntimeError when it does not answer TRIES
        times, KeyboardInterrupt when the evaluator is stopped."""
        if kind == "step" and self.halted():
            raise Stopped("stopped on the page")
        self.seq += 1
        a = None if action is None else np.asarray(action, np.float32).reshape(-1)
        raw = encode(Command(robot=self.robot, seq=self.seq, kind=kind, action=a, **extra))
        if not self.pub.matching:
            self.pub.wait_matching(30.0, self.svc.stop)
        tries = 0
        while True:
            if self.svc.stop.is_set():
                raise KeyboardInterrupt
            if kind == "step" and self.halted():  # (its driver's deadman holds the robot)
                raise Stopped("stopped on the page")
            self.pub.put(raw)
            self.svc.beat.tick(self.stats)  # (due ones only: also while resending, for minutes)
            obs = self._answer(ANSWER_S)
            if obs is not None:
                return obs
            tries += 1
            if kind != "start" and self.needs_start():
                raise Restarted(f"the robot's driver needs a new start (pid, epoch: "
                                f"{self.seen}, started as {self.started_as})")  # fmt: skip
            if tries < TRIES:
                continue
            if kind == "start":
                self.driver()  # heard from during the tries too (else it gave up after TRIES)
            if kind == "start" and time.monotonic() - self.heard_at < ALIVE_S:
                if tries % TRIES == 0:  # its readings stale (the driver answers none then)
                    log.warning("the robot's driver is up but has not answered start %d for "
                                "%.0f s (its log says why): asking on", self.seq,
                                tries * ANSWER_S)  # fmt: skip
                continue
            raise RuntimeError(f"the robot did not answer {kind} {self.seq} ({tries} tries)")

    def _answer(self, seconds: float) -> Observation | None:
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            try:
                _, key, reply = self.inbox.get(timeout=left)
            except queue.Empty:
                return None
            obs = self.svc.decoder(reply, Observation, source=key)
            if obs is not None and obs.seq == self.seq:
                return obs
        return None

    def hold_now(self) -> None:
        """A hold that waits for nothing (on the way out, stopped): the robot stands at once
        rather than at its driver's deadman."""
        if self.seq == 0:
            return
        self.seq += 1
        self.pub.put(encode(Command(robot=self.robot, seq=self.seq, kind="hold")))
