"""The Zenoh bus: the only module that imports zenoh (SPEC §4's measured facts applied here).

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

Sessions come from `session_config` alone: peers on loopback (multicast scouting off, endpoints
pinned, gossip meshes peers that connect to one pinned endpoint), or clients of a router across
machines. Transitions and control use BLOCK congestion control (DROP loses up to 30 % of a burst);
weights go out at low priority and are received latest-wins (a ring of 1).
"""

from __future__ import annotations

import json
import logging
import queue
import threading
import time
from collections.abc import Callable
from typing import Any, Literal

import zenoh

log = logging.getLogger(__name__)

Mode = Literal["peer", "client", "router"]
_CLASSES = {  # what each kind of traffic needs (SPEC §4)
    "data": dict(congestion_control=zenoh.CongestionControl.BLOCK, priority=zenoh.Priority.DATA),
    "control": dict(
        congestion_control=zenoh.CongestionControl.BLOCK,
        priority=zenoh.Priority.INTERACTIVE_HIGH,
        express=True,
    ),
    "weights": dict(
        congestion_control=zenoh.CongestionControl.BLOCK, priority=zenoh.Priority.DATA_LOW
    ),
    "heartbeat": dict(
        congestion_control=zenoh.CongestionControl.DROP, priority=zenoh.Priority.BACKGROUND
    ),
}


def session_config(
    mode: Mode,
    listen: list[str] | None = None,
    connect: list[str] | None = None,
    tls: dict[str, Any] | None = None,
    access_control: dict[str, Any] | None = None,
) -> zenoh.Config:
    """The one way a session is configured: `mode`, pinned endpoints, no multicast scouting;
    `tls`: `transport/link/tls` (shared/transport/tls.py, endpoints tls/HOST:PORT);
    `access_control`: the router's ACL."""
    if mode not in ("peer", "client", "router"):
        raise ValueError(f"zenoh mode must be peer, client or router, got {mode!r}")
    for endpoint in [*(listen or []), *(connect or [])]:
        if "/" not in endpoint:
            raise ValueError(f"endpoint must look like tcp/HOST:PORT, got {endpoint!r}")
    if mode == "client" and not connect:
        raise ValueError("a zenoh client needs --connect ENDPOINT (the router)")
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps(list(listen or [])))
    config.insert_json5("connect/endpoints", json.dumps(list(connect or [])))
    # No shared memory between local peers: by default every message over 3 KB goes through a
    # 16 MB pool of the sender's that each receiver maps, and a receiver keeps that mapping when
    # the sender dies (measured: +20 MB in an actor per learner SIGKILL, for good); a container's
    # /dev/shm (64 MB) would not hold the pools either. Loopback TCP carries weights fast enough.
    config.insert_json5("transport/shared_memory/enabled", "false")
    if mode != "client":  # keep trying the pinned endpoint while the other side starts
        config.insert_json5("connect/timeout_ms", "-1")
    if tls is not None:
        plain = [e for e in [*(listen or []), *(connect or [])] if not e.startswith("tls/")]
        if plain:
            raise ValueError(f"with TLS every endpoint must be tls/HOST:PORT, not {plain[0]}")
        config.insert_json5("transport/link/tls", json.dumps(tls))
    if access_control is not None:
        config.insert_json5("access_control", json.dumps(access_control))
    return config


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


class Query:
    """A received query, answered later from the main loop (callbacks only enqueue)."""

    def __init__(self, query: Any):
        self._query = query
        self.key = str(query.key_expr)
        self.payload = b"" if query.payload is None else query.payload.to_bytes()

    def reply(self, payload: bytes) -> None:
        try:
            self._query.reply(self._query.key_expr, payload)
        finally:
            self._query.drop()  # finalises the query: the asker stops waiting for more


SHORT_QUERY_S = 0.5  # a query with at most this timeout is waited for in Zenoh (see Pending)


class Pending:
    """A query in flight: `wait` gives the first good reply's bytes, or None.

    A short query (realtime: an action within 2 control periods) is waited for inside Zenoh, on
    its own reply channel: the GIL is released while waiting and Zenoh's receive thread hands
    the reply over without taking it, so the asker wakes without a Python hand-off (another
    thread of the asker holding the GIL cannot delay the reply). Its timeout bounds the wait,
    so `stop` and `give_up` are not polled. A long one (lockstep) is waited for 50 ms at a time
    (a callback enqueues), checking both."""

    def __init__(self, name: str, key: str, channel: Any = None):
        self.name, self.key = name, key
        self._channel = channel
        self.replies: Any = None if channel is not None else queue.Queue()  # (the callback's)
        self._answer: bytes | None = None
        self._finished = False

    def done(self) -> None:
        self.replies.put(None)  # the end of the replies: every queryable answered, or timeout

    def wait(
        self, stop: threading.Event | None = None, give_up: Callable[[], bool] | None = None
    ) -> bytes | None:
        """Wakes at once on a reply; checks `stop` and `give_up` (the answerer is gone) every
        50 ms and returns None when either says so (a short query: at its timeout)."""
        while not self._finished:
            if self._channel is not None:
                try:
                    reply = self._channel.recv()  # blocks in Zenoh, GIL released
                except zenoh.ZError:  # closed: every queryable answered, or the timeout
                    reply = None
            else:
                try:
                    reply = self.replies.get(timeout=0.05)
                except queue.Empty:
                    if (stop is not None and stop.is_set()) or (give_up is not None and give_up()):
                        return None
                    continue
            if reply is None:
                self._finished = True
            elif reply.ok is not None:
                self._answer, self._finished = reply.ok.payload.to_bytes(), True
            else:
                _log_reply_error(self.name, self.key, reply.err)
        return self._answer


class Bus:
    """One process's session: publishers, inboxes, queryables, requests, liveliness, heartbeat."""

    def __init__(self, name: str, config: zenoh.Config):
        self.name = name
        self.session = zenoh.open(config)
        self._entities: list[Any] = []
        self._closed = False

    def declare_alive(self, key: str) -> None:
        """The liveliness token that says this process is up (and ready: `Beat` declares it
        with the first heartbeat, once the process's loop turns)."""
        self._entities.append(self.session.liveliness().declare_token(key))

    def publisher(self, key: str, kind: str = "data") -> Publisher:
        pub = self.session.declare_publisher(key, **_CLASSES[kind])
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
            try:
                entity.undeclare()
            except Exception as err:  # already gone with a broken session: closing matters more
                log.debug("%s: undeclare failed: %s", self.name, err)
        self.session.close()

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *_: Any) -> None:
        self.close()


def _direct(callback: Callable[[Any], None]) -> Any:
    """Run a callback on Zenoh's own thread (no hand-off to a Python thread: ~0.1–0.25 ms less
    per query round trip, measured); ours only enqueue, so they never stall the session."""
    return zenoh.handlers.Callback(callback, indirect=False)


def _log_reply_error(name: str, key: str, err: Any) -> None:
    text = err.payload.to_bytes().decode(errors="replace") if err is not None else "?"
    level = logging.DEBUG if "timeout" in text.lower() else logging.WARNING
    log.log(level, "%s: error reply on %s: %s", name, key, text)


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
