"""Small network helpers of the processes on one host, the tests and the benchmarks: a free
loopback port, whether a port can be bound, one JSON GET (`GET /api/status`), and the argparse
types of the endpoint and port flags (a bad one is a usage error, not a process that dies)."""

from __future__ import annotations

import argparse
import json
import re
import socket
import urllib.request
from typing import Any


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def port_free(host: str, port: int) -> bool:
    """Can `port` be bound on `host` (a name, an IPv4 or an IPv6 address: `::` is every IPv6
    one)? A host that is no address of this machine is an error (ValueError naming it), not a
    port in use. Bound as the server binds (uvicorn: SO_REUSEADDR), so that the last run's
    connections in TIME_WAIT do not make its port look taken for a minute."""
    try:
        family, kind, proto, _, address = socket.getaddrinfo(  # "": every address, as uvicorn
            host or None, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE
        )[0]
    except socket.gaierror as err:
        raise ValueError(f"--http-host {host}: not a host name or address ({err})") from None
    with socket.socket(family, kind, proto) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(address)
            return True
        except OSError as err:
            if err.errno == 99:  # EADDRNOTAVAIL: the address is not one of this machine's
                raise ValueError(f"--http-host {host}: not an address of this machine") from None
            return False


def page_url(host: str, port: int, path: str = "") -> str:
    """The URL a browser on this machine opens for a server bound to host:port: loopback for
    the wildcard addresses (`0.0.0.0`, `::`, empty), an IPv6 address in brackets."""
    if host in ("0.0.0.0", ""):
        host = "127.0.0.1"
    elif host == "::":
        host = "::1"
    if ":" in host:  # IPv6, its zone's % written as %25 (RFC 6874)
        host = f"[{host.replace('%', '%25')}]"
    return f"http://{host}:{port}{path}"


_ENDPOINT = re.compile(r"([a-z][a-z0-9-]*)/([^?#\s]+)([?#]\S*)?")  # PROTO/ADDRESS[?meta][#cfg]
_HOST_PORT = re.compile(r"(\[[^\]\s]+\]|[^\s/:\[\]]+):(\d+)")  # host:port, [v6%scope]:port
_IP_PROTOCOLS = ("tcp", "tls", "udp", "quic", "ws")


def endpoint_arg(text: str) -> str:
    """argparse type of --listen/--connect: a Zenoh endpoint, PROTO/ADDRESS with its `?`
    metadata and `#` configuration (`tcp/0.0.0.0:7447#iface=eth0`); for tcp, tls, udp, quic
    and ws the address is HOST:PORT with a port of 0 to 65535 (others, e.g. unixsock-stream
    or serial, are Zenoh's to check)."""
    match = _ENDPOINT.fullmatch(text)
    ok = match is not None
    if ok and match.group(1) in _IP_PROTOCOLS:
        host_port = _HOST_PORT.fullmatch(match.group(2))
        ok = host_port is not None and int(host_port.group(2)) <= 65535
    if not ok:
        raise argparse.ArgumentTypeError(
            f"{text!r}: an endpoint is PROTO/HOST:PORT, e.g. tcp/0.0.0.0:7447 or tls/gpu.lab:7447"
        )
    return text


def port_arg(text: str) -> int:
    """argparse type of a TCP port flag: 0 (any free one) to 65535."""
    try:
        port = int(text)
    except ValueError:
        port = -1
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r}: a port is 0 (any free one) to 65535")
    return port


def fetch_json(url: str, timeout: float = 1.0) -> Any | None:
    """The JSON body at `url`, or None when nothing answers (or not with JSON) in time."""
    try:
        with urllib.request.urlopen(url, timeout=timeout) as response:
            return json.loads(response.read())
    except (OSError, ValueError):
        return None
