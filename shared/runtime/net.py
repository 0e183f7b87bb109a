"""Small network helpers of the processes on one host, the tests and the benchmarks: a free
loopback port, whether a port can be bound, and one JSON GET (`GET /api/status`)."""

from __future__ import annotations

import json
import socket
import urllib.request
from typing import Any


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def port_free(host: str, port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind((host, port))
            return True
        except OSError:
            return False


def fetch_json(url: str, timeout: float = 1.0) -> Any | None:
    """The JSON body at `url`, or None when nothing answers (or not with JSON) in time."""
    try:
        with urllib.request.urlopen(url, timeout=timeout) as response:
            return json.loads(response.read())
    except (OSError, ValueError):
        return None
