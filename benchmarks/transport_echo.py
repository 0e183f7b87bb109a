"""The other process of benchmarks/transport.py: one Zenoh peer, one inbox, one loop, as every
service runs (callbacks only enqueue); it counts and decodes what arrives, answers pings and act
queries, and reports back in text. Started with spawn (a fork of a process that opened a zenoh
session hangs, SPEC §4)."""

from __future__ import annotations

import logging
import queue
import time
from typing import Any

import numpy as np

from shared.transport.bus import Bus, session_config
from shared.transport.keys import Keys
from shared.transport.messages import ActReply, ActRequest, Decoder, Transitions, Weights, encode


def topics(prefix: str) -> dict[str, str]:
    """The benchmark's keys: the system's own where one exists, bench/* for the echo plumbing."""
    k = Keys("r0", prefix=prefix)
    return {
        "transitions": k.transitions("forward"),
        "weights": k.weights("forward"),
        "act": k.act("forward"),
        "ping": f"{prefix}/bench/ping",
        "pong": f"{prefix}/bench/pong",
        "report": f"{prefix}/bench/report",
        "stop": f"{prefix}/bench/stop",
    }


def echo(endpoint: str, prefix: str, ready: Any, level: int) -> None:
    """The other process: one inbox, one loop; reports back on `report` (msgpack-free: text)."""
    logging.basicConfig(level=level, format="%(asctime)s echo %(levelname)s %(message)s")
    keys = topics(prefix)
    bus = Bus("bench-echo", session_config("peer", connect=[endpoint]))
    try:
        inbox: queue.Queue = queue.Queue()
        for tag in ("transitions", "ping", "weights", "stop"):
            bus.subscribe(keys[tag], inbox, tag=tag, control=tag in ("ping", "stop"))
        bus.queryable(keys["act"], inbox, tag="act")
        pong = bus.publisher(keys["pong"], "control")
        report = bus.publisher(keys["report"], "control")
        if not (pong.wait_matching(20.0) and report.wait_matching(20.0)):
            raise RuntimeError("the main process never subscribed")
        ready.set()
        decoder, count, action = Decoder(), 0, np.array([0.1, -0.2], np.float32)
        while True:
            tag, _, item = inbox.get()
            if tag == "transitions":
                if item == b"end":
                    report.put(f"{count} {time.time_ns()} {decoder.total}".encode())
                    count = 0
                elif decoder(item, Transitions, source="transitions") is not None:
                    count += 1
            elif tag == "ping":
                pong.put(item)
            elif tag == "weights":
                msg = decoder(item, Weights, source="weights")
                done_ns = time.time_ns()
                report.put(f"{-1 if msg is None else msg.seq} {done_ns}".encode())
            elif tag == "act":
                req = decoder(item.payload, ActRequest, source="act")
                seq = -1 if req is None else req.seq
                item.reply(encode(ActReply(robot="r0", seq=seq, action=action, version=0)))
            elif tag == "stop":
                return
    finally:
        bus.close()
