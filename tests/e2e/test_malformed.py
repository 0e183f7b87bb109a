"""Garbage on every key a process listens to is counted and dropped; the run goes on; a SIGTERM
then stops every process within 10 s.

Any client of the router can publish on any key (SPEC §4), so each decoder must assume garbage:
wrong schema version, wrong shape, wrong dtype, NaN, truncated bytes, oversize, not msgpack.
"""

from __future__ import annotations

import time

import msgpack
import numpy as np
import pytest

from shared.transport.bus import Bus, session_config
from shared.transport.keys import Keys
from shared.transport.messages import MAX_MESSAGE_BYTES, ActRequest, Command, Transitions, encode

from .helpers import SRRL, free_port, get_json, kill_group, start, stop, wait_for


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


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_garbage_is_dropped_and_counted_the_run_goes_on_and_sigterm_stops_it(tmp_path):
    """Garbage on every key: each process counts and drops it, and the run goes on; then a
    SIGTERM stops every process within 10 s, exit 0, each saying so in its log."""
    endpoint, port, out = f"tcp/127.0.0.1:{free_port()}", free_port(), tmp_path / "run"
    cmd = [SRRL, "up", "--listen", endpoint, "--max-steps", "100000", "--profile", "small"]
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
        cmd_msg = encode(Command(robot="r0", seq=10**9, kind="step", action=act))
        rows = [np.zeros((1, 302), np.float32), np.zeros((1, 2), np.float32)]
        one = np.zeros(1, np.float32)
        tr = encode(
            Transitions(
                robot="r0",
                seq=10**9,
                obs=rows[0],
                action=rows[1],
                reward=one,
                next_obs=rows[0],
                done=one,
                cost=one,
                policy_version=np.zeros(1, np.int64),
                role="forward",
                train=True,
                role_steps=0,
            )
        )
        act_req = encode(ActRequest(robot="r0", seq=1, role="forward", obs=obs))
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
        wait_for(lambda: (get_json(url) or {}).get("steps", 0) > steps_then + 50, 60, "50 more")
        t0 = time.monotonic()
        assert stop(proc, timeout=10.0) == 0, (tmp_path / "up.log").read_text()[-2000:]
        assert time.monotonic() - t0 < 10.0
    finally:
        if bus is not None:
            bus.close()
        kill_group(proc)
    log = (tmp_path / "up.log").read_text()
    assert "did not stop in time" not in log, log[-2000:]
    for name in ("supervisor-r0", "sim-r0", "learner-forward", "actor-reset-r0"):
        text = (out / "logs" / f"{name}.log").read_text()
        assert "stopped" in text, f"{name}: {text[-1500:]}"
