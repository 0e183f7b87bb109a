"""TLS with mutual authentication and the router's access control (shared/transport/tls.py), for
real:
`srrl certs` makes the certificates, `srrl router --tls` runs in its own process, and clients
with each kind's certificate connect over tls/localhost."""

from __future__ import annotations

import queue
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from shared.transport.bus import Bus, session_config
from shared.transport.tls import kind_of, link_config, make_certs

pytestmark = pytest.mark.xdist_group("tls")  # its module fixture, built once

SRRL = str(Path(sys.executable).with_name("srrl"))


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    return make_certs(tmp_path_factory.mktemp("certs"))


@pytest.fixture()
def router(certs):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    endpoint = f"tls/localhost:{port}"
    proc = subprocess.Popen([SRRL, "router", "--listen", endpoint, "--tls", str(certs)])
    try:
        deadline = time.monotonic() + 30
        while True:  # listening once a TCP connect succeeds
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            assert time.monotonic() < deadline and proc.poll() is None, "router did not start"
            time.sleep(0.1)
        yield endpoint
    finally:
        proc.terminate()
        proc.wait(10)


def client(endpoint: str, kind: str, folder: Path) -> Bus:
    return Bus(kind, session_config("client", connect=[endpoint], tls=link_config(folder, kind)))


def received(inbox: queue.Queue, wait: float = 1.0) -> list[bytes]:
    time.sleep(wait)
    out = []
    while not inbox.empty():
        out.append(inbox.get_nowait()[2])
    return out


@pytest.mark.timeout(120)
def test_only_the_supervisor_commands_and_only_learners_send_weights(router, certs):
    # Receivers in sessions of their own: a session's own puts reach its own subscribers
    # without the router (the ACL filters what crosses the router, i.e. between processes).
    kinds = ("sim", "actor", "supervisor", "learner")
    rx = {k: client(router, k, certs) for k in ("sim", "actor", "learner")}
    buses = {f"rx-{k}": b for k, b in rx.items()}
    buses.update({k: client(router, k, certs) for k in kinds})
    try:
        cmds = rx["sim"].subscribe("srrl/r0/cmd", control=True)
        weights = rx["actor"].subscribe("srrl/learner/forward/weights")
        senders = {
            (who, what): buses[who].publisher(key, "control")
            for who in kinds
            for what, key in (("cmd", "srrl/r0/cmd"), ("weights", "srrl/learner/forward/weights"))
        }
        assert all(p.wait_matching(10) for p in senders.values())
        for (who, what), pub in senders.items():
            pub.put(f"{what} from {who}".encode())
        assert received(cmds) == [b"cmd from supervisor"]
        assert received(weights, 0.2) == [b"weights from learner"]
        learner_in = buses["rx-learner"].subscribe("srrl/learner/forward/transitions")
        feeders = {w: buses[w].publisher("srrl/learner/forward/transitions") for w in kinds}
        assert all(p.wait_matching(10) for p in feeders.values())
        for who, pub in feeders.items():
            pub.put(f"transitions from {who}".encode())
        assert received(learner_in) == [b"transitions from supervisor"]
    finally:
        for bus in buses.values():
            bus.close()


@pytest.mark.timeout(120)
def test_only_actors_answer_for_actions_and_only_learners_for_weights(router, certs):
    # An impostor's queryable gets no query through the router and its replies are refused:
    # the asker hears the real answerer only.
    kinds = ("supervisor", "sim", "actor", "learner")
    buses = {k: client(router, k, certs) for k in kinds}
    try:
        for key, real in (("srrl/r0/actor/forward/act", "actor"),
                          ("srrl/learner/forward/weights", "learner")):  # fmt: skip
            inboxes = {}
            for who in ("sim", "actor", "learner"):
                inboxes[who] = queue.Queue()
                buses[who].queryable(key, inboxes[who], who)
            time.sleep(0.5)  # the declarations reach the router
            pending = buses["supervisor"].ask(key, b"?", timeout=2.0)
            time.sleep(1.0)
            for who, inbox in inboxes.items():
                while not inbox.empty():
                    inbox.get_nowait()[2].reply(f"answer from {who}".encode())
            assert pending.wait() == f"answer from {real}".encode(), key
    finally:
        for bus in buses.values():
            bus.close()


@pytest.mark.timeout(120)
def test_no_kind_sends_heartbeats_or_liveliness_in_another_kinds_name(router, certs):
    buses = {k: client(router, k, certs) for k in ("supervisor", "sim", "actor", "learner")}
    try:
        beats = buses["supervisor"].subscribe("srrl/heartbeat/*")
        seen: queue.Queue = queue.Queue()
        buses["supervisor"].watch_alive("srrl/alive/*", lambda key, up: seen.put((key, up)))
        for who in ("sim", "actor", "learner"):  # each pretends to be the forward learner
            pub = buses[who].publisher("srrl/heartbeat/learner-forward", "control")
            assert pub.wait_matching(10)
            pub.put(f"beat from {who}".encode())
            buses[who]._entities.append(
                buses[who].session.liveliness().declare_token(f"srrl/alive/learner-{who}")
            )
        assert received(beats) == [b"beat from learner"]
        alive = {key for key, up in (seen.get_nowait() for _ in range(seen.qsize())) if up}
        assert alive == {"srrl/alive/learner-learner"}
    finally:
        for bus in buses.values():
            bus.close()


@pytest.mark.timeout(120)
def test_a_client_without_a_certificate_of_our_ca_cannot_connect(router, tmp_path):
    foreign = make_certs(tmp_path / "foreign", kinds=("actor",))
    with pytest.raises(Exception, match="Unable to connect"):
        client(router, "actor", foreign).close()
    with pytest.raises(Exception, match="Unable to connect"):  # no TLS at all
        Bus("x", session_config("client", connect=[router.replace("tls/", "tcp/")])).close()


def test_tls_configuration_is_checked_before_anything_starts(certs, tmp_path):
    assert kind_of("learner-forward") == "learner" and kind_of("sim-r0") == "sim"
    with pytest.raises(ValueError, match="no certificate kind"):
        kind_of("rogue-1")
    with pytest.raises(ValueError, match="srrl certs"):
        link_config(tmp_path, "sim")
    with pytest.raises(ValueError, match="tls/HOST:PORT"):
        session_config("client", connect=["tcp/localhost:7447"], tls=link_config(certs, "sim"))
