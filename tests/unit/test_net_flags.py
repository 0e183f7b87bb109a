"""The endpoint, port and name flags are usage errors at the command line (argparse, exit 2),
not processes that die and are restarted; `srrl certs` never replaces a CA unasked."""

from __future__ import annotations

import argparse
import shutil
import socket
import threading

import pytest

from shared import cli
from shared.runtime.flags import name_arg
from shared.runtime.net import endpoint_arg, page_port, page_url, port_arg


@pytest.mark.parametrize(
    "text",
    [
        "tcp/0.0.0.0:7447",
        "tls/gpu.lab:7447",
        "tcp/127.0.0.1:0",
        "tcp/[::]:7447",
        "tcp/gpu-host_1:7447",
        "tcp/0.0.0.0:7447#iface=eth0",  # what Zenoh takes (checked against zenoh.open)
        "tcp/h:7447?rel=1",
        "tcp/[fe80::1%eth0]:7447",
        "ws/127.0.0.1:8000",
        "unixsock-stream//tmp/zenoh.sock",
    ],
)
def test_endpoints_of_every_form_pass(text):
    assert endpoint_arg(text) == text


@pytest.mark.parametrize(
    "text", ["bogus", "tcp/host", "tcp/x:70000", "http://x:80", "tcp/:1", "tcp/a b:1", "/x"]
)
def test_bad_endpoints_are_usage_errors(text):
    with pytest.raises(argparse.ArgumentTypeError, match="PROTO/HOST:PORT"):
        endpoint_arg(text)


def test_ports_and_names():
    assert port_arg("0") == 0 and port_arg("65535") == 65535
    for text in ("99999", "-1", "http"):
        with pytest.raises(argparse.ArgumentTypeError, match=r"0 .* to 65535"):
            port_arg(text)
    with pytest.raises(argparse.ArgumentTypeError, match="robot id must be 1–64"):
        name_arg("robot id")("bad id/x")
    with pytest.raises(SystemExit) as exit_:
        cli.build_parser().parse_args(["up", "--listen", "bogus"])
    assert exit_.value.code == 2


def port_free(host: str, port: int) -> bool:
    """Does `page_port` take `port` on `host` (False: in use; a bad host raises)?"""
    try:
        return page_port(host, port) > 0
    except ValueError as err:
        if "is in use" in str(err):
            return False
        raise


def test_a_bad_http_host_is_named_not_taken_for_a_port_in_use():
    assert port_free("127.0.0.1", 0)
    with pytest.raises(ValueError, match=r"--http-host 999\.1\.1\.1: not a host"):
        port_free("999.1.1.1", 18091)
    with pytest.raises(ValueError, match="not an address of this machine"):
        port_free("192.0.2.1", 18091)  # TEST-NET-1: routable nowhere, never this machine's


@pytest.mark.parametrize("port", [0, 18091])
def test_a_bad_http_host_is_refused_whatever_the_port(tmp_path, caplog, port):
    """--http-port 0 (any free port) skipped the host check: the supervisor then failed after
    every process had started, with "is the port in use?"."""
    for host, said in [("nosuch.invalid", "not a host name"), ("192.0.2.1", "not an address")]:
        with pytest.raises(ValueError, match=f"--http-host {host}: {said}"):
            page_port(host, port)
    caplog.clear()
    argv = ["up", "--auto-ack", "--http-host", "nosuch.invalid", "--http-port", str(port)]
    argv += ["--max-steps", "9", "--profile", "small"]
    assert cli.main([*argv, "--out", str(tmp_path / "up")]) == 2
    assert "--http-host nosuch.invalid: not a host name" in caplog.text
    assert not (tmp_path / "up").exists()  # nothing started


def test_a_page_port_is_checked_on_every_address_of_its_host():
    """As uvicorn binds (asyncio's create_server): "" is 0.0.0.0 and, where there is IPv6, ::
    (IPv6-only); a port held on either is in use for "", and one held on 127.0.0.1 is free on
    ::. Port 0 gives a port free on every address."""
    port = page_port("", 0)
    assert port > 0 and port_free("", port)
    with socket.create_server(("0.0.0.0", 0)) as server:
        assert not port_free("", server.getsockname()[1])
    if _ipv6():
        with socket.create_server(("::", 0), family=socket.AF_INET6, dualstack_ipv6=False) as v6:
            assert not port_free("", v6.getsockname()[1])
        with socket.create_server(("127.0.0.1", 0)) as v4:
            assert port_free("::", v4.getsockname()[1])
    with socket.create_server(("127.0.0.1", 0)) as held:
        port = held.getsockname()[1]
        with pytest.raises(ValueError, match=f"port {port} is in use"):
            page_port("127.0.0.1", port)


def test_a_port_whose_last_server_left_connections_in_time_wait_is_free():
    """The same `srrl up --http-port P` again (e.g. --resume) right after a run: free."""
    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]
    client = socket.create_connection(("127.0.0.1", port))
    conn, _ = server.accept()
    conn.close()  # the server's side closes first: its end waits in TIME_WAIT
    client.close()
    assert not port_free("127.0.0.1", port)  # still listening
    server.close()
    assert port_free("127.0.0.1", port)


def test_an_empty_http_host_is_every_address_as_uvicorn_serves_it():
    """`--http-host ""` (uvicorn: every address; page_url: loopback) was checked as a name."""
    assert port_free("", 0)
    with socket.create_server(("0.0.0.0", 0)) as server:
        assert not port_free("", server.getsockname()[1])


@pytest.mark.skipif(shutil.which("openssl") is None, reason="srrl certs needs openssl")
def test_certs_refuse_to_replace_a_ca_unless_forced(tmp_path, caplog):
    folder = tmp_path / "certs"
    assert cli.main(["certs", str(folder)]) == 0
    ca = (folder / "ca.pem").read_bytes()
    assert cli.main(["certs", str(folder)]) == 2
    assert "already holds a CA" in caplog.text and (folder / "ca.pem").read_bytes() == ca
    assert cli.main(["certs", str(folder), "--force"]) == 0
    assert (folder / "ca.pem").read_bytes() != ca


def test_a_client_whose_router_is_not_there_says_so():
    """zenoh.open fails at once for a client with no router: a ConnectionError naming the
    process, which the services turn into exit 75 (restart me: srrl up does)."""
    from shared.runtime.net import free_port
    from shared.transport.bus import Bus
    from shared.transport.bus_session import session_config

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with pytest.raises(ConnectionError, match=f"sim-r0: Unable to connect.*{endpoint}"):
        Bus("sim-r0", session_config("client", connect=[endpoint]))


def _ipv6() -> bool:
    try:
        with socket.socket(socket.AF_INET6) as s:
            s.bind(("::1", 0))
        return True
    except OSError:
        return False


@pytest.mark.skipif(not _ipv6(), reason="this machine has no IPv6 loopback")
def test_an_ipv6_http_host_is_bound_with_its_own_family():
    """`--http-host ::` (every IPv6 address) and `::1` were refused as "not a host name":
    the check bound an IPv4 socket."""
    assert port_free("::", 0) and port_free("::1", 0)
    with socket.socket(socket.AF_INET6) as s:
        s.bind(("::1", 0))
        s.listen()
        assert not port_free("::1", s.getsockname()[1])


def test_the_page_url_of_a_host():
    assert page_url("0.0.0.0", 8000, "/api/status") == "http://127.0.0.1:8000/api/status"
    assert page_url("::", 8000) == "http://[::1]:8000"
    assert page_url("fe80::1", 80, "/") == "http://[fe80::1]:80/"
    assert page_url("fe80::1%eth0", 80) == "http://[fe80::1%25eth0]:80"
    assert page_url("gpu.lab", 8000) == "http://gpu.lab:8000"


@pytest.mark.skipif(not _ipv6(), reason="this machine has no IPv6 loopback")
def test_the_status_server_serves_on_ipv6_and_names_its_url():
    from fastapi import FastAPI

    from services.supervisor.web.app import HttpServer
    from shared.runtime.net import fetch_json, free_port

    app = FastAPI()
    app.state.closing = threading.Event()
    app.get("/api/status")(lambda: {"ok": True})
    port = free_port()
    server = HttpServer(app, "::", port)
    server.start()
    try:
        assert server.url == f"http://[::1]:{port}"
        assert fetch_json(f"{server.url}/api/status", timeout=5.0) == {"ok": True}
    finally:
        server.stop()
