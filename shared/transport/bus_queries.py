"""The query half of the bus: a query received (`Query`, answered later from a service's main
loop) and a query sent (`Pending`, its first good reply waited for). Part of the bus: with bus.py
and bus_session.py the only modules that import zenoh."""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable
from typing import Any

import zenoh

log = logging.getLogger("shared.transport.bus")


class Query:
    """A received query, answered later from the main loop (callbacks only enqueue)."""

    def __init__(self, query: Any):
        self._query = query
        self.key = str(query.key_expr)
        self.payload = b"" if query.payload is None else query.payload.to_bytes()

    def reply(self, payload: bytes) -> None:
        try:
            self._query.reply(self._query.key_expr, payload)
        finally:
            self._query.drop()  # finalises the query: the asker stops waiting for more


SHORT_QUERY_S = 0.5  # a query with at most this timeout is waited for in Zenoh (see Pending)


class Pending:
    """A query in flight: `wait` gives the first good reply's bytes, or None.

    A short query (realtime: an action within 2 control periods) is waited for inside Zenoh, on
    its own reply channel: the GIL is released while waiting and Zenoh's receive thread hands
    the reply over without taking it, so the asker wakes without a Python hand-off (another
    thread of the asker holding the GIL cannot delay the reply). Its timeout bounds the wait,
    so `stop` and `give_up` are not polled. A long one (lockstep) is waited for 50 ms at a time
    (a callback enqueues), checking both."""

    def __init__(self, name: str, key: str, channel: Any = None):
        self.name, self.key = name, key
        self._channel = channel
        self.replies: Any = None if channel is not None else queue.Queue()  # (the callback's)
        self._answer: bytes | None = None
        self._finished = False

    def done(self) -> None:
        self.replies.put(None)  # the end of the replies: every queryable answered, or timeout

    def wait(
        self, stop: threading.Event | None = None, give_up: Callable[[], bool] | None = None
    ) -> bytes | None:
        """Wakes at once on a reply; checks `stop` and `give_up` (the answerer is gone) every
        50 ms and returns None when either says so (a short query: at its timeout)."""
        while not self._finished:
            if self._channel is not None:
                try:
                    reply = self._channel.recv()  # blocks in Zenoh, GIL released
                except zenoh.ZError:  # closed: every queryable answered, or the timeout
                    reply = None
            else:
                try:
                    reply = self.replies.get(timeout=0.05)
                except queue.Empty:
                    if (stop is not None and stop.is_set()) or (give_up is not None and give_up()):
                        return None
                    continue
            if reply is None:
                self._finished = True
            elif reply.ok is not None:
                self._answer, self._finished = reply.ok.payload.to_bytes(), True
            else:
                _log_reply_error(self.name, self.key, reply.err)
        return self._answer


def _log_reply_error(name: str, key: str, err: Any) -> None:
    text = err.payload.to_bytes().decode(errors="replace") if err is not None else "?"
    level = logging.DEBUG if "timeout" in text.lower() else logging.WARNING
    log.log(level, "%s: error reply on %s: %s", name, key, text)
