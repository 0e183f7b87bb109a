"""Lockstep: each step's transitions go to its learner as a query, and the step's acks are
awaited (`settle`) only before the next action or score request, so the supervisor's
bookkeeping overlaps the updates. The learner answers after the step's updates, with its weights
version (the next action asks the actor for it: `expected`) and the newest seq in its
checkpoint (the outbox forgets up to there). No answer (the learner died or is stuck): wait
until it is alive again and resend. The answer "gap" (it restarted from an older checkpoint):
resend everything after its last seq, in order, then this one: its replay then holds every
executed step once, in order, and its updates are the same as without the restart.

A part of `LearnerFeed` (learner_feed.py), which holds the state it uses."""

from __future__ import annotations

import logging
from typing import Any

from shared.transport.keys import service_name
from shared.transport.messages import LearnerAck

from .robot_link import Stopped

log = logging.getLogger("srrl.supervisor")
LOCKSTEP_TIMEOUT_S = 600.0  # one step's updates; a dead learner is noticed by liveliness first


class LockstepAcks:
    """The query and its ack (`LearnerFeed`'s lockstep half)."""

    def _ask(self, role: str, seq: int, raw: bytes) -> Any:
        self.asked[role] = max(self.asked[role], seq)  # the newest sent (`_catch_up`)
        return self.bus.ask(self.keys.transitions(role), raw, LOCKSTEP_TIMEOUT_S)

    def settle(self) -> None:
        """Lockstep: wait for the acks of what was sent (resent until acknowledged), and catch
        up a learner that restarted after acknowledging them (`_catch_up`)."""
        while self._inflight:
            role, seq, raw, pending = self._inflight[0]
            ack = self._acked(role, seq, raw, pending)
            self._inflight.pop(0)
            self._note(role, ack)
        for role in list(self.acked_by):
            self._catch_up(role)

    def _catch_up(self, role: str) -> None:
        """A learner restarted since it acknowledged our last message lost what its checkpoint
        did not hold, and nothing of ours in flight tells it so (in a fleet another robot was
        stepping when it died). The versions it acked are gone with it: the next action would
        wait for weights it cannot make without our messages, which we send only after that
        action — and the round waits for us. So resend from its last seq of ours (its heartbeat)
        before asking: its acks are then the versions to expect."""
        now = self._learner(role)
        if now is None or now == self.acked_by[role]:
            return
        held = self.learner_stats(role).get("last_seq")
        if held is None:  # its first heartbeat is not here yet: the next request looks again
            return
        try:  # (only what was sent: a message being stored now goes out after this)
            missing = [(s, r) for s, r in self.outbox[role].since(held) if s <= self.asked[role]]
        except LookupError as err:  # its heartbeat older than its checkpoints: a message's ack
            log.warning("%s learner: %s; its next ack says where it is", role, err)  # tells
            self.acked_by[role] = now
            return
        if missing:
            log.warning("%s learner restarted at seq %d: resending %d messages before acting",
                        role, held, len(missing))  # fmt: skip
        for s, r in missing:
            self.resent += 1
            self._note(role, self._acked(role, s, r, self._ask(role, s, r)))
        self.acked_by[role] = now

    def _learner(self, role: str) -> int | None:
        """Which learner process of `role` its heartbeat names: its incarnation (start, ns),
        else its pid (None before its first heartbeat)."""
        name = service_name("learner", role)
        stats = self.peers.stats(name)
        return int(stats["incarnation"]) if "incarnation" in stats else self.peers.pid(name)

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
                self._note(role, self._acked(role, s, r, self._ask(role, s, r)))
            pending = self._ask(role, seq, raw)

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
            pending = self._ask(role, seq, raw)

    def _note(self, role: str, ack: LearnerAck) -> None:
        self.expected[role] = ack.weights_version
        self.acked_by[role] = self._learner(role)  # whose versions they are
        self.peers.learner_ack(role, ack)
        if ack.checkpoint_seq is not None:
            self.outbox[role].confirm(ack.checkpoint_seq)
