"""Realtime: the transitions are published from the outbox (`publish_due`, which the supervisor
calls right after each step command and after each decision: the robot never waits for a
learner). With no learner subscribed the messages wait there; a learner that restarted from an
older checkpoint reports the seqs it lacks in its heartbeat (`Peers`), and is sent them again,
in order.

A part of `LearnerFeed` (learner_feed.py), which holds the state it uses."""

from __future__ import annotations

import logging
import time

from shared.srrl import ROLES
from shared.transport.keys import service_name
from shared.transport.messages import MAX_BATCH, TransitionsBatch, encode

log = logging.getLogger("srrl.supervisor")
CATCH_UP = 50  # realtime: messages published per control step while a learner catches up
REWIND_GUARD_S = 1.5  # realtime: a heartbeat is up to 0.5 s old: do not rewind twice for one gap
STALL_S = 3.0  # realtime: a learner behind that long without storing anything is sent it again


class RealtimePublishing:
    """Publishing from the outbox and following each learner's heartbeat (`LearnerFeed`'s
    realtime half)."""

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
