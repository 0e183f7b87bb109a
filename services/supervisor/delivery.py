"""Transitions from the supervisor to the learners: numbered, kept in the outbox, never lost.

Every message gets the next seq of its role and goes into the outbox (outbox.py) before it is
sent. Lockstep: it goes as a query; the learner answers after the step's updates with its
weights version (the next action asks the actor for it) and with the newest seq in its
checkpoint (the outbox forgets up to there). The answer is awaited only before the next action,
score or delivery (`settle`), so the supervisor's bookkeeping overlaps the updates. No answer
(the learner died or is stuck): wait until it is alive again and resend. The answer "gap" (it
restarted from an older checkpoint): resend everything after its last seq, in order, then this
one: its replay then holds every executed step once, in order, and its updates are the same
as without the restart. Realtime: published from the outbox after the next command (the robot
never waits for a learner); with no learner subscribed the messages wait there, and a learner
that restarted from an older checkpoint is sent again, in order, what it lacks (it reports that
in its heartbeat). The outbox forgets what a learner's checkpoint holds (acks, heartbeats).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

from shared.bus import Bus
from shared.keys import Keys
from shared.wire import SCHEMA_VERSION, Decoder, LearnerAck, Transitions, encode, schema_of

from .outbox import Outbox

log = logging.getLogger("srrl.supervisor")
ROLES = ("forward", "reset")
LOCKSTEP_TIMEOUT_S = 600.0  # one step's updates; a dead learner is noticed by liveliness first
CATCH_UP = 50  # realtime: messages published per control step while a learner catches up
REWIND_GUARD_S = 1.5  # realtime: a heartbeat is up to 0.5 s old: do not rewind twice for one gap
STALL_S = 3.0  # realtime: a learner behind that long without storing anything is sent it again


class Stopped(RuntimeError):
    """The supervisor was asked to stop while waiting."""


class Delivery:
    def __init__(
        self,
        bus: Bus,
        keys: Keys,
        lockstep: bool,
        stop: Any,
        decoder: Decoder,
        board: Any,
        outbox_dir: Path,
    ):
        self.bus, self.keys, self.lockstep, self.stop = bus, keys, lockstep, stop
        self.decoder, self.board = decoder, board
        self.pubs = {r: bus.publisher(keys.transitions(r), "data") for r in ROLES}
        self.outbox = {r: Outbox(outbox_dir, r) for r in ROLES}
        for box in self.outbox.values():  # a run resumed by a newer srrl: refuse, lose nothing
            old = {str(schema_of(raw)) for raw in box.pending.values()} - {str(SCHEMA_VERSION)}
            if old:
                schemas = ", ".join(sorted(old))
                for b in self.outbox.values():
                    b.close()
                raise RuntimeError(
                    f"{box.folder} holds {box.role} transitions of wire schema {schemas} "
                    f"that the learner has not checkpointed yet; this srrl sends schema "
                    f"{SCHEMA_VERSION}: finish the run with the srrl that started it"
                )
        self.seq = {r: 0 for r in ROLES}
        self.expected = {r: 0 for r in ROLES}  # weights versions the actors must hold
        self.missed = 0  # acks that did not come, resends
        self.resent = 0  # messages resent after a learner restart
        self.next_out = {r: 1 for r in ROLES}  # realtime: the next seq to publish
        self._rewound_at = {r: 0.0 for r in ROLES}
        self._last_seen = {r: (0, time.monotonic()) for r in ROLES}  # learner's last_seq, since
        self._behind_since: dict[str, float | None] = {r: None for r in ROLES}
        self._inflight: list[tuple[str, int, bytes, Any]] = []  # lockstep: not yet acked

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

    def executed_steps(self) -> int:
        """Steps the robot executed in this run, both roles, per the outboxes."""
        return sum(box.executed for box in self.outbox.values())

    def next_seq(self, role: str) -> int:
        self.seq[role] += 1
        return self.seq[role]

    def send(self, role: str, msg: Transitions, bridges: int, flush_now: bool) -> None:
        """`msg` (numbered by `next_seq`); `bridges`: how many of its rows were not executed
        steps (for the outbox index)."""
        raw, rows = encode(msg), msg.obs.shape[0]
        self.outbox[role].append(msg.seq, raw, rows, bridges)
        if not self.lockstep:  # published right after the next command: the robot never waits
            if flush_now:
                self.send_deferred()
            return
        self.settle()  # the previous step's acks first: the learner takes them in order
        self._inflight.append((role, msg.seq, raw, self._ask(role, raw)))  # we go on meanwhile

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
            box = self.outbox.get(role)
            if box is None:
                raise RuntimeError(f"{role} learner restarted at seq {last} and there is no outbox")
            try:
                missing = [(s, r) for s, r in box.since(last) if s < seq]
            except LookupError as err:
                raise RuntimeError(f"{role} learner cannot be caught up: {err}") from None
            log.warning(
                "%s learner restarted at seq %d: resending %d messages, then %d",
                role,
                last,
                len(missing),
                seq,
            )
            for s, r in missing:
                self.resent += 1
                self._note(role, self._acked(role, s, r, self._ask(role, r)))
            pending = self._ask(role, raw)

    def _answer(self, role: str, seq: int, raw: bytes, pending: Any) -> LearnerAck:
        """The ack of `seq`; resent after the learner is back when none comes."""
        name = f"learner-{role}"
        while True:
            # Given up only when its liveliness token goes (killed): a learner busy with a long
            # step's updates sends no heartbeat meanwhile, and must not be resent to.
            answer = pending.wait(self.stop, give_up=lambda: not self.board.token(name))
            if self.stop.is_set():
                raise Stopped()
            ack = None if answer is None else self.decoder(answer, LearnerAck, source=role)
            if ack is not None and ack.seq == seq:
                return ack
            self.missed += 1
            log.warning("%s learner did not acknowledge transitions %d: resending", role, seq)
            while True:  # once it is alive (again)
                if self.stop.wait(0.5):
                    raise Stopped()
                if self.board.alive(name):
                    break
            pending = self._ask(role, raw)

    def _note(self, role: str, ack: LearnerAck) -> None:
        self.expected[role] = ack.weights_version
        self.board.learner_ack(role, ack)
        if role in self.outbox and ack.checkpoint_seq is not None:
            self.outbox[role].confirm(ack.checkpoint_seq)

    def send_deferred(self) -> None:
        """Realtime: publish from the outbox, in order, what the learner has not been sent
        (BLOCK: nothing is dropped on the way). With no learner subscribed nothing goes out
        and nothing is lost: it waits in the outbox. A learner that restarted from an older
        checkpoint reports the seqs it lacks (its heartbeat: `last_seq`, `gap`): publishing
        goes back there, at most CATCH_UP messages per control step (the robot's loop must
        not stall), until it has caught up. Lockstep sends by query (`send`), never here."""
        if self.lockstep:
            return
        for role in ROLES:
            self._follow_learner(role)
            box, pub = self.outbox[role], self.pubs[role]
            if self.next_out[role] > box.last or not pub.matching:
                continue
            first = self.next_out[role]
            for seq in range(first, min(box.last, first + CATCH_UP - 1) + 1):
                try:
                    raw = box.get(seq)
                except LookupError as err:  # cannot happen: confirms stop below next_out
                    log.error("%s", err)
                    self.next_out[role] = seq + 1
                    continue
                pub.put(raw)
                self.next_out[role] = seq + 1
            if self.next_out[role] - first > 1:
                self.resent += self.next_out[role] - first - 1

    def _follow_learner(self, role: str) -> None:
        """Confirm what its checkpoint holds; go back when it reports a gap, or when it has
        stayed behind without moving for STALL_S (restarted after the last message went out:
        it sees no later seq, so it cannot report a gap)."""
        stats, now = self.board.stats(f"learner-{role}"), time.monotonic()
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
            role,
            last + 1,
        )
        if last < self.outbox[role].confirmed:
            log.error(
                "%s learner cannot be caught up: it is back at seq %d, but the outbox forgot up "
                "to %d (confirmed as checkpointed)",
                role,
                last,
                self.outbox[role].confirmed,
            )
            return
        self.next_out[role] = last + 1

    def drain(self, timeout: float, stopping: bool = False) -> bool:
        """Realtime, at the end of a run: publish what is left and wait (bounded) until every
        learner's heartbeat says it holds it (else a learner stopped right after could miss
        the last messages). `stopping`: also after a SIGTERM or Ctrl-C (`srrl up` stops the
        learners after the supervisor: the last step's transitions, published only at the
        next command, still reach them). True when they all do."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and (stopping or not self.stop.is_set()):
            self.send_deferred()
            behind = [
                r
                for r in ROLES
                if self.outbox[r].last
                and int(self.board.stats(f"learner-{r}").get("last_seq", 0)) < self.outbox[r].last
            ]
            if not behind:
                return True
            time.sleep(0.1)
        log.warning("learners did not confirm the last transitions within %.0f s", timeout)
        return False

    def unsent(self) -> int:
        """Messages in the outbox not yet sent (realtime: no learner, or it is catching up)."""
        if self.lockstep:
            return len(self._inflight)
        return sum(self.outbox[r].last - self.next_out[r] + 1 for r in ROLES)

    def close(self) -> None:
        for box in self.outbox.values():
            box.close()
