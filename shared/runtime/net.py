"""Small network helpers of the processes on one host, the tests and the benchmarks: a free
loopback port, a page's port checked on every address of its host, one JSON GET (`GET
/api/status`), and the argparse types of the endpoint and port flags (a bad one is a usage
error, not a process that dies)."""

from __future__ import annotations

import argparse
import contextlib
import errno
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


def page_port(host: str, port: int) -> int:
    """The port a page will serve on at `host`, checked as its server will bind it: `port`, or
    for 0 one that is free on every address of `host`. ValueError when `host` is no name or
    address of this machine (named as such, not taken for a port in use) or the port is in use."""
    for _ in range(10 if port == 0 else 1):  # 0: another address may hold the first one's pick
        bound = _bind_all(host, port)
        if bound is not None:
            return bound
    if port == 0:
        raise ValueError(f"--http-host {host}: no port is free on every one of its addresses")
    raise ValueError(f"port {port} is in use: pass --http-port N (0: any free port)")


def http_port(host: str, port: int, page: bool) -> int:
    """The --http-port to use: the page's, checked (`page_port`), where a page serves; else
    (no page: a learner host, an --auto-ack evaluation) `port`, 0 a free one."""
    if page:
        return page_port(host, port)
    return port or free_port()


def _bind_all(host: str, port: int) -> int | None:
    """Bind `port` on every address of `host` (a name, an IPv4 or IPv6 address; "" every
    address) as asyncio's `create_server`, so uvicorn, binds them: a socket an address, with
    SO_REUSEADDR (the last run's connections in TIME_WAIT do not make its port look taken),
    IPv6 ones IPv6-only (`::` and `0.0.0.0` are two sockets), families this machine lacks
    skipped. Returns the port bound (for 0 the kernel's pick on the first address, the same on
    the others), None where an address has it in use."""
    try:
        infos = socket.getaddrinfo(
            host or None, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE
        )
    except socket.gaierror as err:
        raise ValueError(f"--http-host {host}: not a host name or address ({err})") from None
    bound = None
    with contextlib.ExitStack() as sockets:
        for family, kind, proto, address in dict.fromkeys((i[0], i[1], i[2], i[4]) for i in infos):
            try:
                s = sockets.enter_context(socket.socket(family, kind, proto))
            except OSError:
                continue  # (asyncio skips a family it cannot open too)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            if family == socket.AF_INET6:
                s.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_V6ONLY, 1)
            try:
                s.bind((address[0], bound or port, *address[2:]))
            except OSError as err:
                if err.errno == errno.EADDRNOTAVAIL:
                    raise ValueError(
                        f"--http-host {host}: not an address of this machine"
                    ) from None
                return None
            bound = s.getsockname()[1]
    if bound is None:
        raise ValueError(f"--http-host {host}: none of its addresses can be opened here")
    return bound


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
