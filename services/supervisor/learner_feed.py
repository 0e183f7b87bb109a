"""Transitions from the supervisor to the learners: numbered, kept in the outbox, never lost.

    feed.add(transition, cost, version, executed)   # a row of the step in progress
    feed.train(role, role_steps)                    # the step's role learns from it
    feed.end_step(publish_now)                      # one message per role, into the outbox
    feed.settle()                                   # lockstep: wait for the learners' acks
    feed.publish_due()                              # realtime: publish what is due

Every message gets the next seq of its role and goes into the outbox (shared/storage/outbox.py)
before it is sent. Lockstep: it goes as a query, acknowledged after the learner's updates
(feed_lockstep.py). Realtime: it is published from the outbox, and a learner that restarted is
sent again what it lacks (feed_realtime.py).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

import numpy as np

from shared.srrl import ROLES, Role, Transition
from shared.storage.outbox import Outbox
from shared.transport.messages import (
    SCHEMA_VERSION,
    Examples,
    LearnerAck,
    Transitions,
    encode,
    schema_of,
)

from .feed_lockstep import LockstepAcks
from .feed_realtime import RealtimePublishing
from .robot_link import Stopped
from .wiring import Link, Wiring

log = logging.getLogger("srrl.supervisor")


class LearnerFeed(LockstepAcks, RealtimePublishing, Link):
    def __init__(self, wiring: Wiring, outbox_dir: Path):
        super().__init__(wiring)
        bus, keys = self.bus, self.keys
        self.pubs = {r: bus.publisher(keys.transitions(r), "data") for r in ROLES}
        self.outbox = {r: Outbox(outbox_dir, r) for r in ROLES}
        try:
            for box in self.outbox.values():
                _refuse_other_schemas(box)
        except ValueError:
            self.close()
            raise
        self.seq = {r: 0 for r in ROLES}
        self.expected = {r: 0 for r in ROLES}  # weights versions the actors must hold (lockstep)
        self.acked_by: dict[str, int | None] = {}  # the learner process whose acks gave them
        self.asked = {r: 0 for r in ROLES}  # lockstep: the newest seq sent to the learner
        self.missed = 0  # acks that did not come, resends
        self.resent = 0  # messages resent after a learner restart
        self.next_out = {r: 1 for r in ROLES}  # realtime: the next seq to publish
        self._published = {r: 0 for r in ROLES}  # realtime: the highest seq ever published
        self._rows: dict[str, list[tuple[Transition, float, int, bool]]] = {r: [] for r in ROLES}
        self._train: dict[str, int | None] = {r: None for r in ROLES}
        self._rewound_at = {r: 0.0 for r in ROLES}
        self._last_seen = {r: (0, time.monotonic()) for r in ROLES}  # learner's last_seq, since
        self._behind_since: dict[str, float | None] = {r: None for r in ROLES}
        self._inflight: list[tuple[str, int, bytes, Any]] = []  # lockstep: not yet acked

    # --- the step in progress -------------------------------------------------------------------
    def add(self, t: Transition, cost: float, version: int, executed: bool) -> None:
        """A row for its role's learner: `version` is the weights that acted (-1: none, a
        bridging row or the warm-up), `executed` whether the row is the step just executed."""
        self._rows[Role(t.role).value].append((t, cost, version, executed))

    def train(self, role: str, role_steps: int) -> None:
        """The executed step's role learns from it (its L updates, past its warm-up)."""
        self._train[role] = role_steps

    def end_step(self, publish_now: bool = False) -> None:
        """One Transitions message per role that got rows, numbered and sent (realtime: into
        the outbox, published now only if `publish_now`)."""
        try:
            for role in ROLES:
                if self._rows[role]:
                    self._send_rows(role, self._rows[role], self._train[role], publish_now)
        finally:
            self._rows = {r: [] for r in ROLES}
            self._train = {r: None for r in ROLES}

    def _send_rows(self, role: str, rows: list, role_steps: int | None, publish_now: bool) -> None:
        ts = [t for t, *_ in rows]
        self.seq[role] += 1
        msg = Transitions(
            robot=self.keys.robot,
            seq=self.seq[role],
            obs=np.stack([np.asarray(t.obs, np.float32) for t in ts]),
            action=np.stack([np.asarray(t.action, np.float32) for t in ts]),
            reward=np.array([t.reward for t in ts], np.float32),
            next_obs=np.stack([np.asarray(t.next_obs, np.float32) for t in ts]),
            done=np.array([float(t.done) for t in ts], np.float32),
            cost=np.array([c for _, c, _, _ in rows], np.float32),
            policy_version=np.array([v for _, _, v, _ in rows], np.int64),
            role=role,
            train=role_steps is not None,
            role_steps=role_steps or 0,
        )
        bridges = sum(not executed for *_, executed in rows)
        raw = encode(msg)
        self.outbox[role].append(msg.seq, raw, len(rows), bridges)
        if not self.lockstep:
            if publish_now:
                self.publish_due()
            return
        self.settle()  # the previous step's acks first: the learner takes them in order
        self._inflight.append((role, msg.seq, raw, self._ask(role, msg.seq, raw)))  # we go on

    def send_examples(self, observations: np.ndarray) -> None:
        """EBSAC's S* to the reset learner, once per run (again after a supervisor's restart:
        a learner that holds S* already ignores it); resent until acknowledged."""
        msg = Examples(
            robot=self.keys.robot, seq=1, observations=np.asarray(observations, np.float32)
        )
        while True:
            if self.stop.is_set():
                raise Stopped()
            answer = self.bus.request(self.keys.examples("reset"), encode(msg), 10.0, self.stop)
            ack = None if answer is None else self.decoder(answer, LearnerAck, source="examples")
            if ack is not None:
                return
            log.warning("the reset learner did not acknowledge S*: resending")
            time.sleep(0.5)

    # --- accounting and a supervisor's restart --------------------------------------------------
    def unsent(self) -> int:
        """Messages not yet sent (realtime: no learner, or it is catching up) or not yet acked
        (lockstep)."""
        if self.lockstep:
            return len(self._inflight)
        return sum(self.outbox[r].last - self.next_out[r] + 1 for r in ROLES)

    def executed_steps(self) -> int:
        """Steps the robot executed in this run, both roles, per the outboxes."""
        return sum(box.executed for box in self.outbox.values())

    def state_dict(self) -> dict[str, Any]:
        return {"seq": dict(self.seq), "expected": dict(self.expected),
                "acked_by": dict(self.acked_by)}  # fmt: skip

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """A restarted supervisor: number on from the outbox (it may hold messages sent after
        the snapshot); realtime publishes again from the oldest message not confirmed (the
        learner drops what it holds already)."""
        for r in ROLES:
            box = self.outbox[r]
            self.seq[r] = max(int(state["seq"][r]), box.last)
            self.expected[r] = int(state["expected"][r])
            self.next_out[r] = next(iter(box.pending), box.last + 1)
            self._published[r] = box.last  # (the previous supervisor may have sent them all)
        # (a learner restarted while this supervisor was down: caught up before the next action)
        self.acked_by = dict(state.get("acked_by", {}))
        self.asked = {r: self.outbox[r].last for r in ROLES}  # (the last one may have sent all)

    def close(self) -> None:
        for box in self.outbox.values():
            box.close()


def _refuse_other_schemas(box: Outbox) -> None:
    """A run resumed by another srrl whose outbox holds messages the learner has not
    checkpointed: refuse (a configuration error: exit 2, not restarted), lose nothing."""
    old = {str(schema_of(raw)) for raw in box.pending.values()} - {str(SCHEMA_VERSION)}
    if old:
        raise ValueError(
            f"{box.folder} holds {box.role} transitions of wire schema {', '.join(sorted(old))} "
            f"that the learner has not checkpointed yet; this srrl sends schema "
            f"{SCHEMA_VERSION}: finish the run with the srrl that started it"
        )
