"""The Zenoh bus (SPEC §4's measured facts applied here): with bus_session.py (how a session is
configured) and bus_queries.py (queries received and sent), the only modules that import zenoh.

    bus = Bus("learner-forward", session_config("peer", connect=["tcp/127.0.0.1:7447"]))
    inbox = bus.subscribe(keys.transitions("forward"))      # callbacks only enqueue
    pub = bus.publisher(keys.weights("forward"), "weights"); pub.wait_matching(5.0)
    reply = bus.request(keys.act("forward"), encode(msg), timeout=1.0)   # bytes or None
    bus.close()                                             # on every exit path

Inboxes are `queue.Queue`, never `queue.SimpleQueue`: CPython 3.11's SimpleQueue.get(timeout)
blocks for ever when a signal interrupts it near the end of its timeout (the remaining time goes
negative and is taken as "no timeout"): a service's main loop then never sees its SIGTERM (seen
in CI: a learner killed at the deadline, its final file lost). Queue waits on a lock that handles
signals correctly.

Sessions come from `session_config` alone (bus_session.py: peers on loopback, or clients of a
router across machines; the traffic classes); weights are received latest-wins (a ring of 1).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from .bus_queries import SHORT_QUERY_S, Pending, Query
from .bus_session import CLASSES, session_config

log = logging.getLogger(__name__)


class Publisher:
    def __init__(self, pub: Any):
        self._pub = pub

    def put(self, payload: bytes, attachment: bytes | None = None) -> None:
        """Publish `payload` (with `attachment`: rmw_zenoh's per-sample metadata)."""
        if attachment is None:
            self._pub.put(payload)
        else:
            self._pub.put(payload, attachment=attachment)

    @property
    def matching(self) -> bool:
        return bool(self._pub.matching_status.matching)  # the status object itself is truthy

    def wait_matching(self, timeout: float, stop: threading.Event | None = None) -> bool:
        """Messages published before a subscriber matches are lost: wait for one."""
        deadline = time.monotonic() + timeout
        while not self.matching:
            if time.monotonic() > deadline or (stop is not None and stop.is_set()):
                return False
            time.sleep(0.005)
        return True


class Bus:
    """One process's session: publishers, inboxes, queryables, requests, liveliness, heartbeat."""

    def __init__(self, name: str, config: zenoh.Config):
        self.name = name
        try:
            self.session = zenoh.open(config)
        except zenoh.ZError as err:  # a client whose router is not there (yet)
            if "Unable to connect" not in str(err):
                raise
            raise ConnectionError(f"{name}: {str(err).split('!')[0]}") from None
        self._entities: list[Any] = []
        self._closed = False

    def declare_alive(self, key: str) -> Any:
        """The liveliness token that says this process is up (and ready: `Beat` declares it
        with the first heartbeat, once the process's loop turns). Returned for `undeclare`."""
        token = self.session.liveliness().declare_token(key)
        self._entities.append(token)
        return token

    def undeclare(self, entity: Any) -> None:
        """A token or a publisher declared here, withdrawn now (and not again at `close`); as
        at `close`, a failure (a broken session) is logged, not raised."""
        raw = entity._pub if isinstance(entity, Publisher) else entity
        if raw in self._entities:
            self._entities.remove(raw)
            self._withdraw(raw)

    def _withdraw(self, entity: Any) -> None:
        try:
            entity.undeclare()
        except Exception as err:  # already gone with a broken session: closing matters more
            log.debug("%s: undeclare failed: %s", self.name, err)

    def publisher(self, key: str, kind: str = "data") -> Publisher:
        pub = self.session.declare_publisher(key, **CLASSES[kind])
        self._entities.append(pub)
        return Publisher(pub)

    def subscribe(
        self,
        key: str,
        inbox: queue.Queue | None = None,
        tag: Any = None,
        control: bool = False,
    ) -> queue.Queue:
        """Every sample on `key` goes into `inbox` as (tag, key, payload bytes). `control`:
        the callback runs on Zenoh's own thread (lower latency: the robot's commands and
        observations); otherwise Zenoh hands it to a Python thread, which keeps its receive
        path free for bursts (transitions: 27 000/s against 15 000/s measured)."""
        inbox = queue.Queue() if inbox is None else inbox

        def on_sample(sample: Any) -> None:
            inbox.put((tag, str(sample.key_expr), sample.payload.to_bytes()))

        handler = zenoh.handlers.Callback(on_sample, indirect=not control)
        self._entities.append(self.session.declare_subscriber(key, handler))
        return inbox

    def subscribe_samples(self, key: str, inbox: queue.Queue, tag: Any = None) -> queue.Queue:
        """Every sample on `key` (a key expression: wildcards allowed) goes into `inbox` as
        (tag, key, payload bytes, attachment bytes or None): a ROS 2 robot's topics."""

        def on_sample(sample: Any) -> None:
            extra = None if sample.attachment is None else sample.attachment.to_bytes()
            inbox.put((tag, str(sample.key_expr), sample.payload.to_bytes(), extra))

        self._entities.append(self.session.declare_subscriber(key, _direct(on_sample)))
        return inbox

    @property
    def zid(self) -> str:
        """This session's Zenoh id (hex): ROS 2's graph tokens name their session by it."""
        return str(self.session.info.zid())

    def tokens(self, key: str, timeout: float = 2.0) -> list[str]:
        """The liveliness tokens alive now under `key` (a ROS 2 graph, at start)."""
        found = []
        for reply in self.session.liveliness().get(key, timeout=timeout):
            if reply.ok is not None:
                found.append(str(reply.ok.key_expr))
        return found

    def subscribe_latest(
        self, key: str, wake: queue.Queue | None = None, tag: Any = None
    ) -> Callable[[], bytes | None]:
        """A ring of 1 (weights): returns a function giving the newest payload not yet taken,
        or None. With `wake`, each arrival also puts (tag, key, None) there, so that the main
        loop takes the weights at once (lockstep: before the action request that needs them)."""
        if wake is None:
            sub = self.session.declare_subscriber(key, zenoh.handlers.RingChannel(1))
            self._entities.append(sub)

            def latest() -> bytes | None:
                sample = sub.try_recv()
                return None if sample is None else sample.payload.to_bytes()

            return latest
        slot: list[bytes | None] = [None]
        lock = threading.Lock()

        def on_sample(sample: Any) -> None:
            raw = sample.payload.to_bytes()
            with lock:
                slot[0] = raw  # latest wins: an older copy not yet taken is dropped
            wake.put((tag, key, None))

        self._entities.append(self.session.declare_subscriber(key, _direct(on_sample)))

        def take() -> bytes | None:
            with lock:
                raw, slot[0] = slot[0], None
            return raw

        return take

    def queryable(self, key: str, inbox: queue.Queue, tag: Any = None) -> None:
        """Every query on `key` goes into `inbox` as (tag, key, Query)."""

        def on_query(query: Any) -> None:
            q = Query(query)
            inbox.put((tag, q.key, q))

        self._entities.append(self.session.declare_queryable(key, _direct(on_query)))

    def request(
        self, key: str, payload: bytes, timeout: float, stop: threading.Event | None = None
    ) -> bytes | None:
        """One query round trip: the first good reply's bytes, or None (no answer in time, or
        `stop` was set while waiting: a long lockstep wait must not delay a clean exit; a
        short one, ≤ SHORT_QUERY_S, ends at its timeout and does not look at `stop`)."""
        return self.ask(key, payload, timeout).wait(stop)

    def ask(self, key: str, payload: bytes, timeout: float) -> Pending:
        """Send a query now, collect its answer later (`Pending.wait`): the asker works on
        meanwhile (lockstep: the supervisor's bookkeeping while the learner updates)."""
        if timeout <= SHORT_QUERY_S:
            return Pending(self.name, key, self.session.get(key, payload=payload, timeout=timeout))
        pending = Pending(self.name, key)
        handler = zenoh.handlers.Callback(pending.replies.put, drop=pending.done, indirect=False)
        self.session.get(key, handler, payload=payload, timeout=timeout)
        return pending

    def watch_alive(self, key: str, on_change: Callable[[str, bool], None]) -> None:
        """Liveliness of every process matching `key` (with history: the ones already up)."""

        def on_sample(sample: Any) -> None:
            on_change(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        sub = self.session.liveliness().declare_subscriber(key, _direct(on_sample), history=True)
        self._entities.append(sub)

    def close(self) -> None:
        """Undeclare everything and close the session (an open one hangs the process at exit)."""
        if self._closed:
            return
        self._closed = True
        for entity in reversed(self._entities):
            self._withdraw(entity)
        self.session.close()

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *_: Any) -> None:
        self.close()


def _direct(callback: Callable[[Any], None]) -> Any:
    """Run a callback on Zenoh's own thread (no hand-off to a Python thread: ~0.1–0.25 ms less
    per query round trip, measured); ours only enqueue, so they never stall the session."""
    return zenoh.handlers.Callback(callback, indirect=False)


def run_router(
    listen: list[str],
    stop: threading.Event,
    tls: dict[str, Any] | None = None,
    access_control: dict[str, Any] | None = None,
) -> None:
    """A Python session in router mode (no zenohd binary is needed): routes for clients."""
    bus = Bus("router", session_config("router", listen, None, tls, access_control))
    try:
        log.info("zenoh router listening on %s", ", ".join(listen))
        while not stop.wait(0.5):
            pass
    finally:
        bus.close()
