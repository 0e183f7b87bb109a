"""The supervisor's HTTP API (FastAPI, served by uvicorn in a thread beside the control loop).

    GET /api/status   everything the system knows: robot, steps, mode, pacing, hard resets,
                      services alive, learners, actors, dropped messages (StatusBoard.status)
    GET /health       503 until every required service is alive, 200 after

The operator's page, the hard-reset acknowledgement and the stop button come with the operator
issue; they will live here too.
"""

from __future__ import annotations

import logging
import threading
import time

import uvicorn
from fastapi import FastAPI
from fastapi.responses import JSONResponse

from .status import StatusBoard

log = logging.getLogger("srrl.supervisor")


def make_app(board: StatusBoard) -> FastAPI:
    app = FastAPI(title="SRRL supervisor", version="1")

    @app.get("/api/status")
    def status() -> dict:
        return board.status()

    @app.get("/health")
    def health() -> JSONResponse:
        missing, mismatched = board.missing(), board.mismatched()
        ok = not missing and not mismatched
        body = {"ok": ok, "missing": missing, "config_mismatch": mismatched}
        return JSONResponse(body, status_code=200 if ok else 503)

    return app


class HttpServer:
    """uvicorn in a daemon thread; `stop()` asks it to exit and waits (bounded)."""

    def __init__(self, board: StatusBoard, host: str, port: int):
        config = uvicorn.Config(make_app(board), host=host, port=port, log_level="warning")
        self.server = uvicorn.Server(config)
        self.server.install_signal_handlers = lambda: None  # the service owns SIGTERM/SIGINT
        self.thread = threading.Thread(target=self.server.run, name="http", daemon=True)
        self.url = f"http://{'127.0.0.1' if host in ('0.0.0.0', '') else host}:{port}"

    def start(self, timeout: float = 10.0) -> None:
        """Serve, or raise ValueError when the port cannot be bound (uvicorn's thread ends)."""
        self.thread.start()
        deadline = time.monotonic() + timeout
        while not self.server.started:
            if not self.thread.is_alive() or time.monotonic() > deadline:
                raise ValueError(f"cannot serve HTTP on {self.url}: is the port in use?")
            time.sleep(0.02)

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=5.0)
