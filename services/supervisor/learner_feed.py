"""Transitions from the supervisor to the learners: numbered, kept in the outbox, never lost.

    feed.add(transition, cost, version, executed)   # a row of the step in progress
    feed.train(role, role_steps)                    # the step's role learns from it
    feed.end_step(publish_now)                      # one message per role, into the outbox
    feed.settle()                                   # lockstep: wait for the learners' acks
    feed.publish_due()                              # realtime: publish what is due

Every message gets the next seq of its role and goes into the outbox (shared/storage/outbox.py)
before it is sent. Lockstep: it goes as a query; the learner answers after the step's updates
with its weights version (the next action asks the actor for it: `expected`) and with the newest
seq in its checkpoint (the outbox forgets up to there). The answer is awaited only where the
caller calls `settle` (before the next action or score request), so the supervisor's bookkeeping
overlaps the updates. No answer (the learner died or is stuck): wait until it is alive again and
resend. The answer "gap" (it restarted from an older checkpoint): resend everything after its
last seq, in order, then this one: its replay then holds every executed step once, in order,
and its updates are the same as without the restart.

Realtime: published from the outbox by `publish_due`, which the supervisor calls right after
each step command and after each decision (the robot never waits for a learner). With no learner
subscribed the messages wait there; a learner that restarted from an older checkpoint reports
the seqs it lacks in its heartbeat (`Peers`), and is sent them again, in order.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

import numpy as np

from shared.srrl import ROLES, Role, Transition
from shared.storage.outbox import Outbox
from shared.transport.keys import service_name
from shared.transport.messages import (
    MAX_BATCH,
    SCHEMA_VERSION,
    Examples,
    LearnerAck,
    Transitions,
    TransitionsBatch,
    encode,
    schema_of,
)

from .robot_link import Stopped
from .wiring import Link, Wiring

log = logging.getLogger("srrl.supervisor")
LOCKSTEP_TIMEOUT_S = 600.0  # one step's updates; a dead learner is noticed by liveliness first
CATCH_UP = 50  # realtime: messages published per control step while a learner catches up
REWIND_GUARD_S = 1.5  # realtime: a heartbeat is up to 0.5 s old: do not rewind twice for one gap
STALL_S = 3.0  # realtime: a learner behind that long without storing anything is sent it again


class LearnerFeed(Link):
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
        self._inflight.append((role, msg.seq, raw, self._ask(role, raw)))  # we go on meanwhile

    # --- lockstep: queries and their acks -------------------------------------------------------
    def _ask(self, role: str, raw: bytes) -> Any:
        return self.bus.ask(self.keys.transitions(role), raw, LOCKSTEP_TIMEOUT_S)

    def settle(self) -> None:
        """Lockstep: wait for the acks of what was sent (resent until acknowledged)."""
        while self._inflight:
            role, seq, raw, pending = self._inflight[0]
            ack = self._acked(role, seq, raw, pending)
            self._inflight.pop(0)
            self._note(role, ack)

    def _acked(self, role: str, seq: int, raw: bytes, pending: Any) -> LearnerAck:
        while True:
            ack = self._answer(role, seq, raw, pending)
            if ack.error is None:
                return ack
            if not ack.error.startswith("gap"):
                raise RuntimeError(f"{role} learner refused transitions {seq}: {ack.error}")
            last = ack.last_seq or 0
            try:
                missing = [(s, r) for s, r in self.outbox[role].since(last) if s < seq]
            except LookupError as err:
                raise RuntimeError(f"{role} learner cannot be caught up: {err}") from None
            log.warning(
                "%s learner restarted at seq %d: resending %d messages, then %d",
                *(role, last, len(missing), seq),
            )
            for s, r in missing:
                self.resent += 1
                self._note(role, self._acked(role, s, r, self._ask(role, r)))
            pending = self._ask(role, raw)

    def _answer(self, role: str, seq: int, raw: bytes, pending: Any) -> LearnerAck:
        """The ack of `seq`; resent after the learner is back when none comes."""
        name = service_name("learner", role)
        while True:
            # Given up only when its liveliness token goes (killed): a learner busy with a long
            # step's updates sends no heartbeat meanwhile, and must not be resent to.
            answer = pending.wait(self.stop, give_up=lambda: not self.peers.token(name))
            if self.stop.is_set():
                raise Stopped()
            ack = None if answer is None else self.decoder(answer, LearnerAck, source=role)
            if ack is not None and ack.seq == seq:
                return ack
            self.missed += 1
            log.warning("%s learner did not acknowledge transitions %d: resending", role, seq)
            while True:  # after a pause (a restarted learner may not answer yet), once alive
                if self.stop.wait(0.5):
                    raise Stopped()
                if self.peers.alive(name):
                    break
            pending = self._ask(role, raw)

    def _note(self, role: str, ack: LearnerAck) -> None:
        self.expected[role] = ack.weights_version
        self.peers.learner_ack(role, ack)
        if ack.checkpoint_seq is not None:
            self.outbox[role].confirm(ack.checkpoint_seq)

    # --- realtime: publishing from the outbox ---------------------------------------------------
    def publish_due(self) -> None:
        """Realtime: publish from the outbox, in order, what the learner has not been sent
        (BLOCK: nothing is dropped on the way). With no learner subscribed nothing goes out
        and nothing is lost: it waits in the outbox. A learner that restarted from an older
        checkpoint reports the seqs it lacks (its heartbeat: `last_seq`, `gap`): publishing
        goes back there, at most CATCH_UP messages per call (the robot's loop must not
        stall), until it has caught up. Lockstep sends by query (`end_step`), never here."""
        if self.lockstep:
            return
        for role in ROLES:
            self._follow_learner(role)
            box, pub = self.outbox[role], self.pubs[role]
            if self.next_out[role] > box.last or not pub.matching:
                continue
            first = self.next_out[role]
            due = list(range(first, min(box.last, first + CATCH_UP - 1) + 1))
            for i in range(0, len(due), MAX_BATCH):  # held: confirms never pass next_out
                pub.put(self._batch(role, due[i : i + MAX_BATCH]))
                self.next_out[role] = due[min(i + MAX_BATCH, len(due)) - 1] + 1
            self.resent += max(0, min(self.next_out[role] - 1, self._published[role]) - first + 1)
            self._published[role] = max(self._published[role], self.next_out[role] - 1)

    def _batch(self, role: str, seqs: list[int]) -> bytes:
        """One message, or several due together as one TransitionsBatch (each kept as the
        outbox holds it: a resend keeps its seq)."""
        box = self.outbox[role]
        if len(seqs) == 1:
            return box.get(seqs[0])
        items = {str(s): bytes(box.get(s)) for s in seqs}
        return encode(TransitionsBatch(robot=self.keys.robot, seq=seqs[0], role=role, items=items))

    def learner_stats(self, role: str) -> dict[str, int]:
        """What the role's learner's heartbeat says of this robot's transitions: `last_seq`,
        `checkpoint_seq`, `gap` (a fleet's learner reports each robot's: `last_seq/r1`, …);
        empty before its first heartbeat."""
        stats, robot = self.peers.stats(service_name("learner", role)), self.keys.robot
        if "updates" not in stats:
            return {}
        return {k: int(stats.get(f"{k}/{robot}", 0)) for k in ("last_seq", "checkpoint_seq", "gap")}

    def _follow_learner(self, role: str) -> None:
        """Confirm what its checkpoint holds; go back when it reports a gap, or when it has
        stayed behind without moving for STALL_S (restarted after the last message went out:
        it sees no later seq, so it cannot report a gap)."""
        stats, now = self.learner_stats(role), time.monotonic()
        if "checkpoint_seq" in stats:
            self.outbox[role].confirm(min(int(stats["checkpoint_seq"]), self.next_out[role] - 1))
        last = int(stats.get("last_seq", 0))
        if last != self._last_seen[role][0]:
            self._last_seen[role] = (last, now)
        behind = last + 1 < self.next_out[role]
        if not behind:
            self._behind_since[role] = None
        elif self._behind_since[role] is None:
            self._behind_since[role] = now  # the clock starts when it falls behind
        since = max(self._last_seen[role][1], self._behind_since[role] or now)
        stalled = behind and now - since > STALL_S
        if not (behind and (stats.get("gap") or stalled)):
            return
        if now - self._rewound_at[role] < REWIND_GUARD_S or "last_seq" not in stats:
            return
        self._rewound_at[role] = now
        log.warning(
            "%s learner lacks transitions from seq %d (a restart?): publishing from there",
            *(role, last + 1),
        )
        if last < self.outbox[role].confirmed:
            log.error(
                "%s learner cannot be caught up: it is back at seq %d, but the outbox forgot up "
                "to %d (confirmed as checkpointed)",
                *(role, last, self.outbox[role].confirmed),
            )
            return
        self.next_out[role] = last + 1

    def drain(self, timeout: float, stopping: bool = False) -> bool:
        """Realtime, at the end of a run: publish what is left and wait (bounded) until every
        learner's heartbeat says it holds it (else a learner stopped right after could miss
        the last messages). `stopping`: also after a SIGTERM or Ctrl-C (`srrl up` stops the
        learners after the supervisor). True when they all do."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and (stopping or not self.stop.is_set()):
            self.publish_due()
            behind = [
                r
                for r in ROLES
                if self.outbox[r].last
                and self.learner_stats(r).get("last_seq", 0) < self.outbox[r].last
            ]
            if not behind:
                return True
            time.sleep(0.1)
        log.warning("learners did not confirm the last transitions within %.0f s", timeout)
        return False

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
        return {"seq": dict(self.seq), "expected": dict(self.expected)}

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
