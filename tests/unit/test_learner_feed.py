"""LearnerFeed (services/supervisor/learner_feed.py, feed_lockstep.py): lockstep acks, a restarted
feed, EBSAC's examples. Realtime publishing: test_feed_realtime.py."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from feed_helpers import FWD, LEARNER, feeds, step
from supervisor_fakes import (
    KEYS,
    NEVER,
    FakeBus,
    FakeLearners,
    FakePending,
    ack_bytes,
    row,
    seqs,
    up,
)

from services.supervisor import feed_lockstep
from services.supervisor.robot_link import Stopped
from shared.storage.outbox import read_index
from shared.transport.messages import Examples, Transitions, decode


@pytest.fixture
def make(tmp_path):
    yield from feeds(tmp_path)


# --- lockstep -----------------------------------------------------------------------------------
def test_lockstep_one_query_per_role_with_executed_and_bridging_rows(make, tmp_path):
    bus = FakeBus()
    learners = FakeLearners(bus)
    feed, _, peers = make(True, bus)
    feed.add(row("forward", 1), 0.5, 4, True)  # the executed step, the version that acted
    feed.add(row("forward", 2), 0.0, -1, False)  # a bridging row
    feed.add(row("reset", 3), 0.0, -1, False)
    feed.train("forward", 10)
    feed.end_step()
    assert [key for key, _, _ in bus.asked] == [FWD, KEYS.transitions("reset")]
    assert bus.asked[0][2] == feed_lockstep.LOCKSTEP_TIMEOUT_S
    fwd, rst = (decode(raw, Transitions) for _, raw, _ in bus.asked)
    assert (fwd.seq, fwd.role, fwd.train, fwd.role_steps) == (1, "forward", True, 10)
    assert list(fwd.policy_version) == [4, -1] and list(fwd.cost) == [0.5, 0.0]
    assert list(fwd.reward) == [0.25, 0.5] and list(fwd.obs[1]) == [2.0, 2.0, 2.0]
    assert (rst.seq, rst.train, rst.role_steps, list(rst.policy_version)) == (1, False, 0, [-1])
    feed.settle()
    assert feed.expected == {"forward": 1, "reset": 0} and learners.received["forward"] == [1]
    assert peers.learner("forward")["weights_version"] == 1
    assert read_index(tmp_path / "outbox" / "forward.idx") == [(1, 2, 1)]
    assert read_index(tmp_path / "outbox" / "reset.idx") == [(1, 1, 1)]
    assert feed.executed_steps() == 1 and feed.unsent() == 0
    feed.publish_due()  # lockstep sends by query only
    assert bus.pubs[FWD].sent == []


def test_lockstep_the_ack_is_awaited_at_settle_and_before_the_next_message(make):
    bus, ready, expected_when_asked = FakeBus(), threading.Event(), []

    def answer(raw):
        seq = decode(raw, Transitions).seq
        expected_when_asked.append(feed.expected["forward"])
        return FakePending(ack_bytes("forward", seq, 6 + seq, checkpoint_seq=seq - 1), ready)

    bus.answer[FWD] = answer
    feed, _, _ = make(True, bus)
    step(feed)
    assert feed.unsent() == 1 and feed.expected["forward"] == 0  # the updates run meanwhile
    threading.Timer(0.05, ready.set).start()
    t0 = time.monotonic()
    feed.settle()
    assert time.monotonic() - t0 >= 0.04 and feed.expected["forward"] == 7
    step(feed)
    step(feed)
    assert expected_when_asked == [0, 7, 8]  # each sent after the previous one's ack
    feed.settle()
    assert feed.expected["forward"] == 9 and feed.unsent() == 0
    box = feed.outbox["forward"]
    assert (box.confirmed, list(box.pending)) == (2, [3])  # checkpoint_seq of the last ack


def test_lockstep_an_ack_of_an_old_seq_is_resent_once_the_learner_is_back(make):
    bus, alive_when_asked = FakeBus(), []
    feed, _, peers = make(True, bus)
    answers = iter([ack_bytes("forward", 0, 1), ack_bytes("forward", 1, 5)])

    def answer(raw):
        alive_when_asked.append(peers.alive(LEARNER))
        return next(answers)

    bus.answer[FWD] = answer
    peers.on_alive(LEARNER, False)  # restarting: its token gone, nothing heard of it yet
    threading.Timer(0.1, up, (peers, LEARNER, 300)).start()
    step(feed)
    feed.settle()
    first, again = bus.asked_on(FWD)
    assert first == again and alive_when_asked == [False, True]
    assert feed.missed == 1 and feed.expected["forward"] == 5 and feed.resent == 0


def test_lockstep_a_learner_killed_while_updating_gets_the_message_again(make):
    bus, answers = FakeBus(), iter([FakePending(None, NEVER), ack_bytes("forward", 1, 2)])
    bus.answer[FWD] = lambda raw: next(answers)
    feed, _, peers = make(True, bus)
    step(feed)
    threading.Timer(0.05, peers.on_alive, (LEARNER, False)).start()  # killed: no answer
    threading.Timer(0.2, up, (peers, LEARNER, 301)).start()
    feed.settle()
    assert bus.asked_seqs(FWD) == [1, 1] and feed.missed == 1 and feed.expected["forward"] == 2


def test_lockstep_a_gap_resends_the_missing_seqs_in_order_then_the_message(make):
    bus, gapped = FakeBus(), []

    def answer(raw):
        seq = decode(raw, Transitions).seq
        if seq == 4 and not gapped:  # restarted from a checkpoint holding seq 1
            gapped.append(seq)
            return ack_bytes("forward", 4, 1, error="gap: expected 2", last_seq=1)
        return ack_bytes("forward", seq, 10 * seq, last_seq=seq)

    bus.answer[FWD] = answer
    feed, _, _ = make(True, bus)
    step(feed, 4)
    feed.settle()
    assert bus.asked_seqs(FWD) == [1, 2, 3, 4, 2, 3, 4]
    raws = bus.asked_on(FWD)
    assert raws[4:] == raws[1:4]  # the outbox's bytes, unchanged
    assert feed.resent == 2 and feed.expected["forward"] == 40 and feed.unsent() == 0


def test_lockstep_a_learner_restarted_after_acking_everything_is_caught_up_before_acting(make):
    """A fleet's robot whose messages were all acked when its learner died (another robot was
    stepping): nothing in flight tells the new learner what it lost, and the next action asked
    for the dead learner's version — which the new one could make only from the messages sent
    after that action. The lockstep fleet waited for good. Before acting, the feed resends
    from the new learner's last seq, and expects what its acks say."""
    bus = FakeBus()
    bus.answer[FWD] = lambda raw: ack_bytes("forward", (q := decode(raw, Transitions).seq),
                                            100 + q, last_seq=q)  # fmt: skip
    feed, _, peers = make(True, bus)
    step(feed, 5)
    feed.settle()
    assert feed.expected["forward"] == 105 and bus.asked_seqs(FWD) == [1, 2, 3, 4, 5]
    old_pid = peers.pid(LEARNER)
    feed.settle()  # the same learner: nothing resent
    assert bus.asked_seqs(FWD) == [1, 2, 3, 4, 5] and feed.acked_by["forward"] == old_pid
    bus.answer[FWD] = lambda raw: ack_bytes("forward", (q := decode(raw, Transitions).seq),
                                            10 + q, last_seq=q)  # fmt: skip
    up(peers, LEARNER, pid=999, last_seq=2)  # restarted from a checkpoint holding seq 2
    feed.settle()
    assert bus.asked_seqs(FWD) == [1, 2, 3, 4, 5, 3, 4, 5] and feed.resent == 3
    assert feed.expected["forward"] == 15 and feed.acked_by["forward"] == 999
    feed.settle()
    assert bus.asked_seqs(FWD)[-1] == 5 and len(bus.asked_seqs(FWD)) == 8  # once
    # restarted again (a container's learner: the same pid, another incarnation), noticed
    # while the next step is stored: what was sent is resent, the new message goes once
    up(peers, LEARNER, pid=999, last_seq=4, incarnation=2)
    step(feed)
    feed.settle()
    assert bus.asked_seqs(FWD)[8:] == [5, 6] and feed.acked_by["forward"] == 2


@pytest.mark.parametrize(
    ("error", "last_seq", "why"),
    [
        ("gap", 0, "forward learner cannot be caught up"),  # seq 1 is gone from the outbox
        ("schema 2 refused", None, "forward learner refused transitions 2: schema 2 refused"),
    ],
)
def test_lockstep_a_gap_it_cannot_fill_or_a_refusal_is_an_error(make, error, last_seq, why):
    def answer(raw):
        seq = decode(raw, Transitions).seq
        if seq == 1:  # its checkpoint holds seq 1: the outbox forgets it
            return ack_bytes("forward", 1, 1, checkpoint_seq=1)
        return ack_bytes("forward", seq, 1, error=error, last_seq=last_seq)

    bus = FakeBus()
    bus.answer[FWD] = answer
    feed, _, _ = make(True, bus)
    step(feed, 2)
    with pytest.raises(RuntimeError, match=why):
        feed.settle()
    assert bus.asked_seqs(FWD) == [1, 2] and feed.missed == 0


def test_lockstep_a_stop_while_waiting_for_an_ack_is_stopped(make):
    bus = FakeBus()
    bus.answer[FWD] = lambda raw: FakePending(None, NEVER)
    feed, _, _ = make(True, bus)
    step(feed)
    threading.Timer(0.05, feed.stop.set).start()
    with pytest.raises(Stopped):
        feed.settle()


def test_a_restarted_feed_numbers_on_from_the_outbox(make):
    feed, _, _ = make(False)
    step(feed, 2)
    state = feed.state_dict()
    step(feed)  # sent after the snapshot
    assert state == {"seq": {"forward": 2, "reset": 0}, "expected": {"forward": 0, "reset": 0},
                     "acked_by": {}}  # fmt: skip
    feed.close()
    again, bus, _ = make(False)
    again.load_state_dict({**state, "expected": {"forward": 4, "reset": 1},
                           "acked_by": {"forward": 7}})  # fmt: skip
    assert again.seq == {"forward": 3, "reset": 0} and again.expected == {"forward": 4, "reset": 1}
    assert again.acked_by == {"forward": 7}  # the learner that gave them: another one is caught up
    assert again.next_out == {"forward": 1, "reset": 1} and again.executed_steps() == 3
    step(again)
    again.publish_due()
    assert seqs(bus.pubs[FWD]) == [1, 2, 3, 4]  # the learner drops what it holds already


def test_send_examples_is_resent_until_acknowledged(make):
    bus, key = FakeBus(), KEYS.examples("reset")
    answers = iter([None, ack_bytes("reset", 1)])
    bus.answer[key] = lambda raw: next(answers)
    feed, _, _ = make(False, bus)
    examples = np.arange(6, dtype=np.float32).reshape(2, 3)
    feed.send_examples(examples)
    raws = bus.asked_on(key)
    assert len(raws) == 2 and raws[0] == raws[1] and bus.asked[0][2] == 10.0
    msg = decode(raws[0], Examples)
    assert (msg.robot, msg.seq) == ("r0", 1) and np.array_equal(msg.observations, examples)
    feed.stop.set()
    with pytest.raises(Stopped):
        feed.send_examples(examples)
    assert len(bus.asked_on(key)) == 2
