"""Garbage on every key a process listens to is counted and dropped; the run goes on.

Any client of the router can publish on any key (SPEC §4), so each decoder must assume garbage:
wrong schema version, wrong shape, wrong dtype, NaN, truncated bytes, oversize, not msgpack.
"""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from shared.transport.bus import Bus, session_config
from shared.transport.keys import Keys
from shared.transport.messages import MAX_MESSAGE_BYTES, ActRequest, Command, Transitions, encode

from .helpers import SRRL, free_port, get_json, kill_group, start, wait_for


def garbage(valid: bytes) -> list[bytes]:
    body = msgpack.unpackb(valid)
    out = [valid[: len(valid) // 2], b"\xc1\xff not msgpack", msgpack.packb([1, 2, 3])]
    out.append(msgpack.packb({**body, "v": 99}))
    for name, value in body.items():
        if isinstance(value, dict) and "dtype" in value:
            shape = [*value["shape"], 1]
            out.append(msgpack.packb({**body, name: {**value, "shape": shape}}))
            out.append(msgpack.packb({**body, name: {**value, "dtype": "int64"}}))
            nan = np.full(value["shape"], np.nan, np.float32).tobytes()
            out.append(msgpack.packb({**body, name: {**value, "data": nan}}))
            break
    out.append(b"\x00" * (MAX_MESSAGE_BYTES + 1))
    return out


@pytest.mark.timeout(240)
def test_processes_drop_and_count_malformed_messages_and_keep_working(tmp_path):
    endpoint, port, out = f"tcp/127.0.0.1:{free_port()}", free_port(), tmp_path / "run"
    cmd = [SRRL, "up", "--listen", endpoint, "--max-steps", "400", "--profile", "small"]
    proc = start(
        [*cmd, "--auto-ack", "--out", str(out), "--http-port", str(port)], tmp_path / "up.log"
    )
    url = f"http://127.0.0.1:{port}/api/status"
    bus = None
    try:
        wait_for(lambda: (get_json(url) or {}).get("steps", 0) > 20, 120, "the run to start")
        bus = Bus("intruder", session_config("client", connect=[endpoint]))
        keys = Keys("r0")
        obs, act = np.zeros(302, np.float32), np.zeros(2, np.float32)
        cmd_msg = encode(Command("r0", 10**9, "step", act))
        rows = [np.zeros((1, 302), np.float32), np.zeros((1, 2), np.float32)]
        tr = encode(
            Transitions(
                "r0",
                10**9,
                rows[0],
                rows[1],
                np.zeros(1, np.float32),
                rows[0],
                np.zeros(1, np.float32),
                np.zeros(1, np.float32),
                np.zeros(1, np.int64),
                "forward",
                True,
                0,
            )
        )
        act_req = encode(ActRequest("r0", 1, "forward", obs))
        for key, valid in (
            (keys.cmd(), cmd_msg),
            (keys.transitions("forward"), tr),
            (keys.obs(), cmd_msg),
            (keys.heartbeat("evil"), cmd_msg),
        ):
            pub = bus.publisher(key, "data")
            pub.wait_matching(5.0)
            for raw in garbage(valid):
                pub.put(raw)
        for raw in garbage(act_req):
            bus.request(keys.act("forward"), raw, timeout=2.0)

        def dropped() -> dict | None:
            d = (get_json(url) or {}).get("dropped_messages", {}).get("by_source", {})
            want = {"sim-r0", "learner-forward", "actor-forward-r0", "supervisor"}
            return d if want <= set(d) else None

        by_source = wait_for(dropped, 30, "every process to report its dropped messages")
        assert all(n > 0 for n in by_source.values())
        steps_then = get_json(url)["steps"]
        assert proc.wait(timeout=180) == 0, (tmp_path / "up.log").read_text()[-3000:]
        assert steps_then < 400  # the run went on after the garbage, to its end
    finally:
        if bus is not None:
            bus.close()
        kill_group(proc)
