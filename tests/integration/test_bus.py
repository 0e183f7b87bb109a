"""The Zenoh bus (shared/transport/bus.py) between real sessions on loopback, two or three in
one process.

Multicast scouting is off (`session_config`), endpoints are pinned to free TCP ports, every test
uses its own key prefix, and every Bus is closed in a `finally` (an open session hangs pytest at
exit, SPEC §4). Waits poll for a condition with a deadline; nothing relies on a fixed sleep.
"""

from __future__ import annotations

import contextlib
import queue
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from shared.runtime.net import free_port
from shared.transport.bus import SHORT_QUERY_S, Bus, Query, session_config
from shared.transport.keys import Keys
from shared.transport.messages import ActReply, ActRequest, Decoder, Transitions, decode, encode

pytestmark = pytest.mark.timeout(60)


def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def keys() -> Keys:
    return Keys("r0", prefix=f"test-{uuid.uuid4().hex[:12]}")


@contextlib.contextmanager
def peers(n: int = 2, alive: list[str | None] | None = None) -> Iterator[list[Bus]]:
    """n peer Buses: the first listens, the others connect to it; all closed on exit."""
    alive = alive or [None] * n
    listen = endpoint()
    buses: list[Bus] = []
    try:
        buses.append(Bus("peer-0", session_config("peer", listen=[listen])))
        for i in range(1, n):
            buses.append(Bus(f"peer-{i}", session_config("peer", connect=[listen])))
        for bus, key in zip(buses, alive, strict=True):
            if key is not None:
                bus.declare_alive(key)
        yield buses
    finally:
        for bus in reversed(buses):
            bus.close()


def wait_for(condition: Callable[[], bool], timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)
    return True


def drain(inbox: queue.SimpleQueue, n: int, timeout: float = 20.0) -> list:
    """Up to n items from `inbox`, waiting at most `timeout` seconds in all."""
    out, deadline = [], time.monotonic() + timeout
    while len(out) < n:
        try:
            out.append(inbox.get(timeout=max(0.0, deadline - time.monotonic())))
        except queue.Empty:
            break
    return out


def transitions(seq: int) -> bytes:
    obs = np.full((1, 302), seq % 7, np.float32)
    return encode(
        Transitions(robot="r0", seq=seq, obs=obs, action=np.zeros((1, 2), np.float32),
                    reward=np.zeros(1, np.float32), next_obs=obs, done=np.zeros(1, np.float32),
                    cost=np.zeros(1, np.float32), policy_version=np.zeros(1, np.int64),
                    role="forward", train=False, role_steps=seq)
    )  # fmt: skip


def test_session_config_refuses_bad_settings():
    with pytest.raises(ValueError, match="mode"):
        session_config("server")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="endpoint"):
        session_config("peer", listen=["127.0.0.1:7447"])
    with pytest.raises(ValueError, match="client"):
        session_config("client")


def test_no_shared_memory_between_local_peers():
    # A receiver kept a dead sender's 16 MB shared-memory pool mapped for good (+20 MB per
    # learner SIGKILL in the soak's actors): every session keeps to the sockets.
    for mode in ("peer", "client", "router"):
        connect = ["tcp/127.0.0.1:7447"] if mode == "client" else None
        config = session_config(mode, connect=connect)
        assert config.get_json("transport/shared_memory/enabled") == "false"


def test_pub_sub_block_delivers_every_message(keys):
    n = 2000
    with peers(2) as (a, b):
        inbox = a.subscribe(keys.transitions("forward"), tag="t")
        pub = b.publisher(keys.transitions("forward"), "data")
        assert pub.wait_matching(10.0), "the subscriber never matched"
        for seq in range(n):
            pub.put(transitions(seq))
        got = drain(inbox, n)
        decoder = Decoder()
        seqs = [decoder(payload, Transitions).seq for _, _, payload in got]
        assert len(got) == n, f"{len(got)} of {n} delivered"
        assert seqs == list(range(n)), "BLOCK must keep order and lose nothing"
        assert {(tag, key) for tag, key, _ in got} == {("t", keys.transitions("forward"))}
        assert decoder.total == 0


@pytest.mark.parametrize("timeout", [0.4, 2.0], ids=["short-waited-in-zenoh", "long-polled"])
def test_query_answered_from_the_main_loop(keys, timeout):
    # short (≤ SHORT_QUERY_S, realtime's actions): the reply channel is waited on in Zenoh;
    # long (lockstep): a callback enqueues and the wait polls stop/give_up
    assert (timeout <= SHORT_QUERY_S) == (timeout == 0.4)
    key = keys.act("forward")
    with peers(2) as (actor, supervisor):
        inbox: queue.SimpleQueue = queue.SimpleQueue()
        actor.queryable(key, inbox, tag="act")
        obs = np.linspace(-1, 1, 302, dtype=np.float32)

        def ask(seq: int, timeout: float = 2.0) -> bytes | None:
            req = ActRequest(robot="r0", seq=seq, role="forward", obs=obs, min_version=0)
            return supervisor.request(key, encode(req), timeout=timeout)

        def asker() -> list[ActReply]:
            # the queryable's declaration takes a moment to reach the other session
            deadline = time.monotonic() + 10.0
            while (first := ask(0, timeout=0.5)) is None:
                assert time.monotonic() < deadline, "the queryable was never reached"
            nobody = keys.act("reset")  # no queryable: only the way of waiting is looked at
            short = supervisor.ask(nobody, b"", timeout)._channel is not None
            assert short == (timeout <= SHORT_QUERY_S), "the wrong way of waiting"
            replies = [first] + [ask(seq, timeout) for seq in range(1, 20)]
            return [decode(r, ActReply) for r in replies]  # type: ignore[arg-type]

        with ThreadPoolExecutor(1) as pool:
            future = pool.submit(asker)
            served = 0
            while not future.done():  # the main loop: take a query, answer it
                try:
                    tag, qkey, q = inbox.get(timeout=0.05)
                except queue.Empty:
                    continue
                assert tag == "act" and qkey == key and isinstance(q, Query)
                req = decode(q.payload, ActRequest)
                np.testing.assert_array_equal(req.obs, obs)
                action = np.array([req.seq / 100, -0.5], np.float32)
                q.reply(encode(ActReply(robot="r0", seq=req.seq, action=action, version=3)))
                served += 1
            replies = future.result()
        assert [r.seq for r in replies] == list(range(20))
        assert all(r.version == 3 and r.action[0] == np.float32(r.seq / 100) for r in replies)
        assert served >= 20


def test_short_request_to_a_silent_queryable_gives_none(keys):
    # the reply channel closes at the query's timeout: the wait ends, with no answer
    with peers(2) as (a, b):
        inbox: queue.Queue = queue.Queue()
        a.queryable(keys.act("forward"), inbox)  # takes the queries, never answers
        deadline = time.monotonic() + 10.0
        while inbox.empty():
            assert b.request(keys.act("forward"), b"", timeout=0.3) is None
            assert time.monotonic() < deadline, "the queryable was never reached"


def test_request_without_a_queryable_gives_none_in_time(keys):
    with peers(2) as (_, b):
        start = time.monotonic()
        assert b.request(keys.act("reset"), b"", timeout=0.3) is None
        assert time.monotonic() - start < 3.0


def test_subscribe_latest_keeps_only_the_newest(keys):
    key, n = keys.weights("forward"), 50

    def last(k: int) -> bytes:
        return f"weights-{k - 1}".encode()

    with peers(2) as (actor, learner):
        latest = actor.subscribe_latest(key)
        counted = actor.subscribe(key)  # a FIFO on the same key tells when all n have arrived
        assert latest() is None
        pub = learner.publisher(key, "weights")
        assert pub.wait_matching(10.0)
        for seq in range(n):
            pub.put(f"weights-{seq}".encode())
        assert len(drain(counted, n)) == n
        # the FIFO and the ring get each sample in one dispatch, in either order: at most the
        # one before the last can be taken before the last lands
        taken: list[bytes] = []
        assert wait_for(lambda: bool(taken.append(latest()) or taken[-1] == last(n)))
        taken = [t for t in taken if t is not None]
        assert taken in ([last(n)], [last(n - 1), last(n)]), taken
        assert latest() is None  # one slot: taken
        pub.put(b"weights-new")
        got: list[bytes] = []
        assert wait_for(lambda: bool(got.append(latest()) or got[-1]))
        assert got[-1] == b"weights-new"


def test_liveliness_sees_tokens_come_and_go(keys):
    events: list[tuple[str, bool]] = []
    lock = threading.Lock()

    def on_change(key: str, alive: bool) -> None:
        with lock:
            events.append((key, alive))

    def seen(key: str, alive: bool) -> bool:
        with lock:
            return (key, alive) in events

    early = keys.alive("sim-r0")
    with peers(2, alive=[None, early]) as (supervisor, sim):
        supervisor.watch_alive(keys.alive_all(), on_change)
        assert wait_for(lambda: seen(early, True)), f"history missed {early}: {events}"
        sim.close()  # closing a Bus withdraws its token (close is idempotent: the fixture too)
        assert wait_for(lambda: seen(early, False)), f"{early} never went away: {events}"
        assert Keys.service_of(early) == "sim-r0"


def test_liveliness_of_a_connected_peer_joining_later(keys):
    events: list[tuple[str, bool]] = []
    token, listen = keys.alive("learner-forward"), endpoint()
    supervisor = Bus("supervisor", session_config("peer", listen=[listen]))
    try:
        supervisor.watch_alive(keys.alive_all(), lambda k, up: events.append((k, up)))
        learner = Bus("learner", session_config("peer", connect=[listen]))
        try:
            learner.declare_alive(token)
            assert wait_for(lambda: (token, True) in events), events
        finally:
            learner.close()
        assert wait_for(lambda: (token, False) in events), events
        assert events == [(token, True), (token, False)]
    finally:
        supervisor.close()


def test_clients_through_a_router(keys):
    listen = endpoint()
    buses: list[Bus] = []
    try:
        buses.append(Bus("router", session_config("router", listen=[listen])))
        sim = Bus("sim", session_config("client", connect=[listen]))
        buses.append(sim)
        sim.declare_alive(keys.alive("sim-r0"))
        sup = Bus("supervisor", session_config("client", connect=[listen]))
        buses.append(sup)

        inbox = sup.subscribe(keys.obs())
        pub = sim.publisher(keys.obs(), "control")
        assert pub.wait_matching(10.0), "no match through the router"
        for i in range(100):
            pub.put(b"obs-%d" % i)
        assert [p for _, _, p in drain(inbox, 100)] == [b"obs-%d" % i for i in range(100)]

        queries: queue.SimpleQueue = queue.SimpleQueue()
        sim.queryable(keys.cmd(), queries)
        stop = threading.Event()

        def serve() -> None:
            while not stop.is_set():
                try:
                    _, _, q = queries.get(timeout=0.05)
                except queue.Empty:
                    continue
                q.reply(b"ack:" + q.payload)

        server = threading.Thread(target=serve, daemon=True)
        server.start()
        try:
            reply, deadline = None, time.monotonic() + 10.0
            while reply is None and time.monotonic() < deadline:
                reply = sup.request(keys.cmd(), b"hold", timeout=0.5)
            assert reply == b"ack:hold"
        finally:
            stop.set()
            server.join(2.0)

        seen: list[tuple[str, bool]] = []
        sup.watch_alive(keys.alive_all(), lambda k, up: seen.append((k, up)))
        assert wait_for(lambda: (keys.alive("sim-r0"), True) in seen), seen
    finally:
        for bus in reversed(buses):
            bus.close()


def test_a_token_and_a_publisher_withdrawn_leave_the_graph_and_close_still_works():
    """The ROS 2 driver's publisher of cmd_vel changes type with the base: its old token and
    publisher go, the new ones are what the other side sees; close undeclares the rest once."""
    prefix = f"test-{uuid.uuid4().hex[:12]}"
    with peers(2) as (a, b):
        old, new = a.declare_alive(f"{prefix}/old"), a.declare_alive(f"{prefix}/new")
        both = sorted([f"{prefix}/new", f"{prefix}/old"])
        assert wait_for(lambda: sorted(b.tokens(f"{prefix}/*", 1.0)) == both)
        pub = a.publisher(f"{prefix}/data")
        a.undeclare(old)
        a.undeclare(pub)
        assert wait_for(lambda: b.tokens(f"{prefix}/*", 1.0) == [f"{prefix}/new"])
        assert new is not None
