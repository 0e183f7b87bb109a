"""Transport speed over real Zenoh peers on loopback, between two processes, with the real codec.

Run: `python benchmarks/transport.py [--profile paper|small] [--transitions 20000] …`.
The main process (the supervisor/learner side) listens; an echo process (transport_echo.py)
started with spawn (a fork of a process that opened a zenoh session hangs, SPEC §4) connects and
serves one inbox from its main loop, the way every service does (callbacks only enqueue).
Measured:
(a) Transitions/s one way: one-row `Transitions` (obs 302, act 2), encoded per message, BLOCK;
    the echo process decodes each and counts what arrived (goal ≥ 20 000/s);
(b) one-way latency p50/p99: a ping-pong round trip of a small message, halved;
(c) the weight push: `Weights` of each role's actor (forward = DREDQ, reset = EBSAC with its target
    critics) from before `put` until decoded in the other process (time.time_ns: one host);
(d) `Bus.request` round trip p50/p99: ActRequest → ActReply answered by the other process's loop,
    with a realtime timeout (2 control periods: waited on Zenoh's reply channel) and a lockstep one
    (a callback enqueues, the wait polls).
`--busy K`: during (b) and (d), K processes spin at nice 10 (learners beside the robot). On a VM
an idle vCPU sleeps and is slow to wake: with the cores kept busy the wake-ups are the guest's.
"""

from __future__ import annotations

import argparse
import logging
import multiprocessing as mp
import os
import queue
import socket
import time
import uuid
from typing import Any

import numpy as np
from transport_echo import echo, topics

from shared.transport.bus import SHORT_QUERY_S, Bus, session_config
from shared.transport.messages import (
    ActReply,
    ActRequest,
    Transitions,
    Weights,
    decode,
    encode,
)

log = logging.getLogger("transport")
OBS_DIM, ACT_DIM = 302, 2
AGENTS = {"forward": "dredq", "reset": "ebsac"}


# --- the measurements ----------------------------------------------------------------------------
def transitions_message(seq: int, obs: np.ndarray) -> Transitions:
    return Transitions(
        robot="r0", seq=seq, obs=obs[None], action=np.zeros((1, ACT_DIM), np.float32),
        reward=np.zeros(1, np.float32), next_obs=obs[None], done=np.zeros(1, np.float32),
        cost=np.zeros(1, np.float32), policy_version=np.zeros(1, np.int64), role="forward",
        train=True, role_steps=seq,
    )  # fmt: skip


def get(inbox: queue.Queue, timeout: float) -> bytes:
    try:
        return inbox.get(timeout=timeout)[2]
    except queue.Empty:
        raise TimeoutError(f"no answer from the echo process in {timeout} s") from None


def bench_transitions(pub, reports: queue.Queue, n: int, pre_encoded: bool) -> dict[str, float]:
    """n messages as fast as `put` takes them, each encoded at send time (what the supervisor
    does) or cycled from 100 encoded beforehand (the transport and the receiver's decode only)."""
    obs = np.random.default_rng(0).uniform(-1, 1, OBS_DIM).astype(np.float32)
    ready = [encode(transitions_message(seq, obs)) for seq in range(100)] if pre_encoded else []
    start_ns = time.time_ns()
    for seq in range(n):
        pub.put(ready[seq % 100] if pre_encoded else encode(transitions_message(seq, obs)))
    sent_ns = time.time_ns()
    pub.put(b"end")
    count, last_ns, dropped = map(int, get(reports, 60.0).split())
    elapsed = (last_ns - start_ns) / 1e9
    return {"sent": n, "received": count, "dropped": dropped, "rate": count / elapsed,
            "send_rate": n / ((sent_ns - start_ns) / 1e9)}  # fmt: skip


def bench_codec(n: int = 2_000) -> tuple[float, float]:
    """µs to encode and to decode one 1-row Transitions, in this process (no transport)."""
    obs = np.random.default_rng(0).uniform(-1, 1, OBS_DIM).astype(np.float32)
    msg = transitions_message(0, obs)
    raw = encode(msg)
    t0 = time.perf_counter_ns()
    for _ in range(n):
        encode(msg)
    t1 = time.perf_counter_ns()
    for _ in range(n):
        decode(raw, Transitions)
    t2 = time.perf_counter_ns()
    return (t1 - t0) / n / 1e3, (t2 - t1) / n / 1e3


def bench_latency(pub, pongs: queue.Queue, n: int) -> np.ndarray:
    one_way = []
    for i in range(n + 50):  # the first 50 warm up
        t0 = time.perf_counter_ns()
        pub.put(i.to_bytes(8, "little"))
        if int.from_bytes(get(pongs, 5.0), "little") != i:
            raise RuntimeError("pong out of order")
        if i >= 50:
            one_way.append((time.perf_counter_ns() - t0) / 2)
    return np.array(one_way) / 1e6  # ms


def actor_tensors(role: str, profile: str) -> dict[str, np.ndarray]:
    """The tensors the learner of `role` pushes: its actor (+ target critics for reset)."""
    from shared.rl.agents import make_agent  # torch only here: the echo process never loads it
    from shared.rl.config import agent_config

    agent = make_agent(agent_config(AGENTS[role], profile), OBS_DIM, ACT_DIM, seed=0)
    state = agent.policy_state(with_critic_target=role == "reset")
    return {
        f"{net}.{name}": t.detach().cpu().numpy().astype(np.float32)
        for net, tensors in state.items()
        if net != "version"
        for name, t in tensors.items()
    }


def bench_weights(pub, reports: queue.Queue, role: str, profile: str, reps: int) -> dict:
    tensors = actor_tensors(role, profile)
    encode_ms, push_ms, size = [], [], 0
    for seq in range(reps + 1):  # the first warms up
        msg = Weights(robot="r0", seq=seq, role=role, version=seq, tensors=tensors,
                      config_digest="bench")  # fmt: skip
        t0 = time.perf_counter_ns()
        raw = encode(msg)
        t1, put_ns = time.perf_counter_ns(), time.time_ns()
        pub.put(raw)
        got_seq, done_ns = map(int, get(reports, 30.0).split())
        if got_seq != seq:
            raise RuntimeError(f"weights {seq} came back as {got_seq}")
        if seq:
            encode_ms.append((t1 - t0) / 1e6)
            push_ms.append((done_ns - put_ns) / 1e6)
        size = len(raw)
    return {
        "role": role,
        "agent": AGENTS[role],
        "tensors": len(tensors),
        "mb": size / 1e6,
        "encode": np.median(encode_ms),
        "push": np.median(push_ms),
        "push_max": max(push_ms),
    }


def spin(nice: int, niced: Any) -> None:
    """A busy process (a learner's torch thread) at `nice`, until its parent is gone (even a
    SIGKILLed benchmark leaves none behind)."""
    parent = os.getppid()
    os.nice(nice)
    niced.set()
    while os.getppid() == parent:
        for _ in range(100_000):
            pass


def bench_queries(bus: Bus, key: str, n: int, timeout: float) -> np.ndarray:
    obs = np.random.default_rng(1).uniform(-1, 1, OBS_DIM).astype(np.float32)
    times, first = [], encode(ActRequest(robot="r0", seq=0, role="forward", obs=obs))
    deadline = time.monotonic() + 20.0
    while bus.request(key, first, timeout=1.0) is None:  # the queryable takes a moment to show
        if time.monotonic() > deadline:
            raise TimeoutError("the echo process's queryable was never reached")
    for seq in range(n + 20):
        raw = encode(ActRequest(robot="r0", seq=seq, role="forward", obs=obs))
        t0 = time.perf_counter_ns()
        reply = bus.request(key, raw, timeout=timeout)
        elapsed = time.perf_counter_ns() - t0
        if reply is None or decode(reply, ActReply).seq != seq:
            raise RuntimeError(f"query {seq} got no proper reply")
        if seq >= 20:
            times.append(elapsed / 1e6)
    return np.array(times)


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--profile",
        choices=("paper", "small"),
        default="paper",
        help="agent sizes of the pushed weights (default paper)",
    )
    parser.add_argument("--transitions", type=int, default=20_000, help="messages in (a)")
    parser.add_argument("--pings", type=int, default=2_000, help="round trips in (b)")
    parser.add_argument("--weights", type=int, default=10, help="pushes per role in (c)")
    parser.add_argument("--queries", type=int, default=1_000, help="requests in (d)")
    parser.add_argument("--busy", type=int, default=0, help="spinning processes in (b), (d)")
    parser.add_argument("--log-level", default="INFO")
    args = parser.parse_args()
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(levelname)s %(message)s")

    prefix, endpoint = f"bench-{uuid.uuid4().hex[:8]}", free_endpoint()
    keys = topics(prefix)
    ctx = mp.get_context("spawn")
    ready = ctx.Event()
    child = ctx.Process(target=echo, args=(endpoint, prefix, ready, logging.getLogger().level))
    bus = Bus("bench-main", session_config("peer", listen=[endpoint]))
    hogs: list = []
    try:
        pongs = bus.subscribe(keys["pong"], control=True)
        reports = bus.subscribe(keys["report"], control=True)
        pubs = {tag: bus.publisher(keys[tag], kind) for tag, kind in
                [("transitions", "data"), ("ping", "control"), ("weights", "weights"),
                 ("stop", "control")]}  # fmt: skip
        child.start()
        if not ready.wait(30.0) or not all(p.wait_matching(10.0) for p in pubs.values()):
            raise TimeoutError("the echo process did not come up")

        log.info("(a) %d transitions one way", args.transitions)
        tr = bench_transitions(pubs["transitions"], reports, args.transitions, False)
        tr_raw = bench_transitions(pubs["transitions"], reports, args.transitions, True)
        enc_us, dec_us = bench_codec()
        log.info("(c) weight pushes, profile %s", args.profile)
        weights = [bench_weights(pubs["weights"], reports, role, args.profile, args.weights)
                   for role in AGENTS]  # fmt: skip
        niced = [ctx.Event() for _ in range(args.busy)]
        hogs.extend(ctx.Process(target=spin, args=(10, e), daemon=True) for e in niced)
        for hog in hogs:
            hog.start()
        if not all(e.wait(60.0) for e in niced):  # (they import at nice 0 first)
            raise TimeoutError("the busy processes did not start")
        log.info("(b) %d ping-pongs, %d busy processes", args.pings, args.busy)
        lat = bench_latency(pubs["ping"], pongs, args.pings)
        log.info("(d) 2 × %d act queries", args.queries)
        queries = {t: bench_queries(bus, keys["act"], args.queries, t) for t in (0.1, 2.0)}
        pubs["stop"].put(b"stop")
    finally:
        for hog in hogs:
            hog.terminate()
            hog.join(5.0)
        child.join(5.0)
        if child.is_alive():
            log.warning("the echo process did not stop: terminating it")
            child.terminate()
            child.join(5.0)
        bus.close()

    busy = f", {args.busy} busy" if args.busy else ""
    print(f"\n| measure (loopback, 2 processes{busy}, profile {args.profile}) | result |")
    print("|---|---|")
    for label, t in (("encoded per message", tr), ("pre-encoded", tr_raw)):
        ok = "✓" if t["rate"] >= 20_000 and t["received"] == t["sent"] else "✗"
        print(f"| (a) Transitions one way, 1 row, BLOCK, {label} | {t['rate']:,.0f}/s decoded "
              f"{ok} (sent {t['send_rate']:,.0f}/s; {t['received']}/{t['sent']} arrived, "
              f"{t['dropped']} dropped) |")  # fmt: skip
    print(f"| (a) codec, in one process, 1-row Transitions | encode {enc_us:.1f} µs, "
          f"decode {dec_us:.1f} µs |")  # fmt: skip
    print(f"| (b) one-way latency (ping-pong / 2) | p50 {np.percentile(lat, 50):.3f} ms, "
          f"p99 {np.percentile(lat, 99):.3f} ms |")  # fmt: skip
    for w in weights:
        print(f"| (c) weights push, {w['role']} ({w['agent']}, {w['tensors']} tensors, "
              f"{w['mb']:.2f} MB) | put→decoded p50 {w['push']:.2f} ms (max "
              f"{w['push_max']:.2f}); encode {w['encode']:.2f} ms |")  # fmt: skip
    for t, q in queries.items():
        how = "realtime, reply channel" if t <= SHORT_QUERY_S else "lockstep, polled"
        print(f"| (d) ActRequest → ActReply (Bus.request, {t:g} s: {how}) | p50 "
              f"{np.percentile(q, 50):.3f} ms, p99 {np.percentile(q, 99):.3f} ms |")  # fmt: skip


if __name__ == "__main__":
    main()
