"""LearnerFeed's realtime half (services/supervisor/feed_realtime.py): publishing from the outbox,
following each learner's heartbeat, the drain at the end of a run."""

from __future__ import annotations

import time

import pytest
from feed_helpers import FWD, LEARNER, feeds, step
from supervisor_fakes import KEYS, beat, seqs

from services.supervisor import feed_realtime
from services.supervisor.feed_realtime import CATCH_UP


@pytest.fixture
def make(tmp_path):
    yield from feeds(tmp_path)


# --- realtime -----------------------------------------------------------------------------------
def test_realtime_publishes_from_the_outbox_in_order(make):
    feed, bus, _ = make(False)
    pub = bus.pubs[FWD]
    step(feed, 3)
    assert pub.sent == [] and feed.unsent() == 3 and pub.kind == "data"
    feed.publish_due()
    feed.publish_due()  # nothing new: nothing twice
    assert seqs(pub) == [1, 2, 3] and feed.unsent() == 0 and bus.asked == []
    step(feed, publish_now=True)  # before the robot is started
    assert seqs(pub) == [1, 2, 3, 4] and bus.pubs[KEYS.transitions("reset")].sent == []


def test_realtime_nothing_goes_out_or_is_lost_without_a_learner(make):
    feed, bus, _ = make(False, matching=False)
    pub = bus.pubs[FWD]
    for _ in range(3):
        step(feed)
        feed.publish_due()
    assert pub.sent == [] and feed.unsent() == 3
    assert [s for s, _ in feed.outbox["forward"].since(0)] == [1, 2, 3]
    pub.matching = True
    feed.publish_due()
    assert seqs(pub) == [1, 2, 3]


def test_realtime_catches_up_at_most_catch_up_messages_per_call(make):
    feed, bus, _ = make(False, matching=False)
    step(feed, CATCH_UP + 5)
    bus.pubs[FWD].matching = True
    feed.publish_due()
    assert seqs(bus.pubs[FWD]) == list(range(1, CATCH_UP + 1))
    feed.publish_due()
    assert seqs(bus.pubs[FWD]) == list(range(1, CATCH_UP + 6)) and feed.unsent() == 0
    assert feed.resent == 0  # a backlog sent for the first time is no resend


def test_realtime_a_gap_in_a_heartbeat_rewinds_publishing_once_per_guard(make, monkeypatch):
    feed, bus, peers = make(False)
    step(feed, 4, publish_now=True)
    beat(peers, LEARNER, last_seq=1, gap=1)
    feed.publish_due()
    assert seqs(bus.pubs[FWD]) == [1, 2, 3, 4, 2, 3, 4]
    feed.publish_due()  # the same (old) heartbeat again: not rewound twice for one gap
    assert len(seqs(bus.pubs[FWD])) == 7
    monkeypatch.setattr(feed_realtime, "REWIND_GUARD_S", 0)
    feed.publish_due()
    assert seqs(bus.pubs[FWD])[7:] == [2, 3, 4]
    beat(peers, LEARNER, last_seq=4, gap=1)  # caught up: a stale gap flag changes nothing
    feed.publish_due()
    assert len(seqs(bus.pubs[FWD])) == 10


def test_realtime_a_learner_behind_that_does_not_move_is_rewound(make, monkeypatch):
    feed, bus, peers = make(False)
    step(feed, 3, publish_now=True)
    beat(peers, LEARNER, last_seq=1)  # restarted after seq 3 went out: it reports no gap
    feed.publish_due()
    feed.publish_due()
    assert seqs(bus.pubs[FWD]) == [1, 2, 3]  # not yet STALL_S behind
    monkeypatch.setattr(feed_realtime, "STALL_S", 0)
    monkeypatch.setattr(feed_realtime, "REWIND_GUARD_S", 0)
    feed.publish_due()
    assert seqs(bus.pubs[FWD]) == [1, 2, 3, 2, 3]
    beat(peers, LEARNER, last_seq=2)  # it moved: its clock starts again
    feed.publish_due()
    assert len(seqs(bus.pubs[FWD])) == 5
    feed.publish_due()
    assert seqs(bus.pubs[FWD])[5:] == [3]


def test_realtime_the_heartbeat_checkpoint_seq_confirms_the_outbox(make, monkeypatch):
    feed, bus, peers = make(False, matching=False)
    box = feed.outbox["forward"]
    step(feed, 3)
    beat(peers, LEARNER, checkpoint_seq=9)
    feed.publish_due()
    assert box.confirmed == 0 and list(box.pending) == [1, 2, 3]  # never past what went out
    bus.pubs[FWD].matching = True
    feed.publish_due()
    beat(peers, LEARNER, last_seq=3, checkpoint_seq=2)
    feed.publish_due()
    assert (box.confirmed, list(box.pending)) == (2, [3])
    monkeypatch.setattr(feed_realtime, "REWIND_GUARD_S", 0)
    beat(peers, LEARNER, last_seq=0, gap=1)  # behind its own checkpoint: cannot be rewound
    feed.publish_due()
    assert seqs(bus.pubs[FWD]) == [1, 2, 3] and feed.next_out["forward"] == 4


def test_drain_waits_for_the_learners_heartbeats(make):
    feed, bus, peers = make(False)
    step(feed, 2)
    beat(peers, LEARNER, last_seq=1)
    t0 = time.monotonic()
    assert not feed.drain(0.3)
    assert 0.25 < time.monotonic() - t0 < 1.5 and seqs(bus.pubs[FWD]) == [1, 2]
    beat(peers, LEARNER, last_seq=2)
    assert feed.drain(5.0)  # the reset learner was sent nothing: not waited for
    feed.stop.set()
    beat(peers, LEARNER, last_seq=1)
    t0 = time.monotonic()
    assert not feed.drain(5.0) and time.monotonic() - t0 < 0.1  # stopped: no wait
    beat(peers, LEARNER, last_seq=2)
    assert feed.drain(5.0, stopping=True)


def test_only_messages_sent_before_count_as_resent(make, monkeypatch):
    monkeypatch.setattr(feed_realtime, "REWIND_GUARD_S", 0.0)
    feed, bus, peers = make(False)
    step(feed, 4)
    feed.publish_due()
    beat(peers, LEARNER, last_seq=1, gap=1)  # restarted: it lacks 2, 3 and 4
    step(feed)
    feed.publish_due()
    assert seqs(bus.pubs[FWD]) == [1, 2, 3, 4, 2, 3, 4, 5] and feed.resent == 3
