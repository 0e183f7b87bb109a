"""The LearnerFeed tests' shared parts (test_learner_feed.py, test_feed_realtime.py): a feed on
fake wiring, and executed steps handed to it."""

from __future__ import annotations

import threading

from supervisor_fakes import KEYS, FakeBus, all_up, row

from services.supervisor.learner_feed import LearnerFeed
from services.supervisor.wiring import Wiring
from shared.transport.messages import Decoder

FWD, LEARNER = KEYS.transitions("forward"), "learner-forward"


def feeds(tmp_path):
    """The body of a `make` fixture: `make(lockstep, bus, peers, matching)` builds a feed (and
    its fakes) whose outbox lies in `tmp_path`; every feed built is closed at the end."""
    built = []

    def build(lockstep, bus=None, peers=None, matching=True):
        bus, peers = bus or FakeBus(), peers or all_up()
        bus.matching[FWD] = matching  # a learner subscribed to the forward transitions
        stop = threading.Event()
        feed = LearnerFeed(Wiring(bus, KEYS, peers, Decoder(), stop, lockstep), tmp_path / "outbox")
        built.append(feed)
        return feed, bus, peers

    yield build
    for feed in built:
        feed.close()


def step(feed, n=1, publish_now=False):
    """`n` executed forward steps (each trains), as the backend hands them to the feed."""
    for _ in range(n):
        i = feed.seq["forward"]
        feed.add(row("forward", i), 0.0, 3, True)
        feed.train("forward", i + 1)
        feed.end_step(publish_now)
