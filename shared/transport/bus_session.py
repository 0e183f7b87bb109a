"""How a bus session is configured (SPEC §4's measured facts): the traffic classes each kind of
message is published with, and `session_config`, the one way a Zenoh session is configured.
Sessions are peers on loopback (multicast scouting off, endpoints pinned, gossip meshes peers
that connect to one pinned endpoint), or clients of a router across machines. Transitions and
control use BLOCK congestion control (DROP loses up to 30 % of a burst); weights go out at low
priority and are received latest-wins (a ring of 1, bus.py). Part of the bus: with bus.py and
bus_queries.py the only modules that import zenoh."""

from __future__ import annotations

import json
from typing import Any, Literal

import zenoh

Mode = Literal["peer", "client", "router"]
CLASSES = {  # what each kind of traffic needs (SPEC §4)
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
