"""The supervisor's HTTP API and the operator's page (FastAPI; uvicorn in a thread beside the
control loop). Every route reads the StatusBoard and the Operator; nothing here touches the bus.

    GET  /                          the operator's page (static/; no external assets)
    GET  /api/status                everything the page shows (robot, mode and why, counters, …)
    GET  /api/map                   the robot from above: pose, scan, path, handovers, violations
    GET  /api/history               series for the plots (return, hard resets, soft-reset share)
    GET  /api/hard-resets           every hard reset: id, robot, cause, state, times, who acked
    POST /api/hard-resets/{id}/ack  "Hard reset done" (Bearer token; idempotent)
    POST /api/stop                  hold the robot now, with a reason (no token: anyone may stop;
                                    never refused, whatever the body: `note` says what was wrong)
    POST /api/resume                release a Stop (Bearer token, none in a run without tokens —
                                    --auto-ack only; refused while a reset is pending)
    GET  /api/audit                 the recent audit log
    GET  /api/events                server-sent events: the status, twice a second
    GET  /health                    503 until every required service is alive, 200 after
    GET  /metrics                   Prometheus text format
"""

from __future__ import annotations

import asyncio
import json
import logging
import threading
import time
from pathlib import Path
from typing import Any

import uvicorn
from fastapi import Depends, FastAPI, Header, HTTPException, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, Response, StreamingResponse
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, ConfigDict, Field
from starlette.exceptions import HTTPException as StarletteHTTPException

from shared.config.operators import STOP_BODY, Tokens, caller_of, stop_reason
from shared.runtime.net import page_url

from ..operator import Conflict, Operator
from .auth import anyone_resumes, operator_name, resumer_name
from .metrics import CONTENT_TYPE, Metrics
from .safe_json import SafeJSON
from .view import StatusBoard, status_of

log = logging.getLogger("srrl.supervisor")
STATIC = Path(__file__).parent / "static"
EVENT_PERIOD_S = 0.5


class HardResetOut(BaseModel):
    id: str
    robot: str
    cause: str
    step: int
    state: str = Field(description="pending or done")
    requested_at: float = Field(description="unix time")
    acked_at: float | None = None
    acked_by: str | None = Field(None, description="the token's name, or auto-ack")
    waited_s: float | None = Field(None, description="time the robot was held for a human")


class AckIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    note: str = Field("", max_length=500)


class AckOut(BaseModel):
    changed: bool = Field(description="false: it was acknowledged before; nothing changed")
    message: str
    hard_reset: HardResetOut


class StopOut(BaseModel):
    stopped: bool
    reason: str | None = None
    by: str | None = None
    at: float | None = None
    note: str | None = Field(None, description="what was wrong with the body (it still stopped)")


async def raw_body(request: Request) -> bytes:
    """The request's body as it came (a Stop reads it itself; the fleet passes it on)."""
    return await request.body()


def bearer(request: Request) -> str | None:
    """The Authorization header, read so that nothing about it is a 422 (Stop is never one)."""
    return request.headers.get("authorization")


class Message(BaseModel):
    detail: str


def make_app(
    board: StatusBoard, op: Operator, tokens: Tokens, metrics: Metrics | None = None
) -> FastAPI:
    app = FastAPI(title="SRRL supervisor", version="1", description=__doc__)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        # A body that is not even UTF-8 JSON is malformed like any other: 422, not 400.
        if exc.status_code == 400 and "parsing the body" in str(exc.detail):
            error = {"loc": ["body"], "msg": "the body is not JSON", "type": "json_invalid"}
            return JSONResponse({"detail": [error]}, status_code=422)
        return JSONResponse(
            {"detail": exc.detail},
            status_code=exc.status_code,
            headers=getattr(exc, "headers", None),
        )

    @app.exception_handler(RequestValidationError)
    async def invalid(request: Request, exc: RequestValidationError) -> Response:
        # FastAPI's own 422 echoes the input, and one that is no text (a lone surrogate, valid
        # JSON) cannot be encoded: that was a 500. ASCII-escaped (safe_json.py), any input can be.
        return SafeJSON({"detail": jsonable_encoder(exc.errors())}, status_code=422)

    @app.middleware("http")
    async def count_refused(request: Request, call_next: Any) -> Any:
        response = await call_next(request)
        if 400 <= response.status_code < 500:  # malformed, unauthorised, unknown: counted
            board.count_refused(response.status_code)
            log.info("refused %s %s: %d", request.method, request.url.path, response.status_code)
        return response

    # The page asks for a token before Resume only where the API will (auth.py).
    resume_needs_token = not anyone_resumes(tokens, op.auto_ack)

    def page_status() -> dict[str, Any]:
        return {**status_of(board, op), "resume_needs_token": resume_needs_token}

    metrics = metrics or Metrics(lambda: status_of(board, op))
    closing = threading.Event()
    app.state.closing = closing
    errors = {401: {"model": Message}, 403: {"model": Message}}

    @app.get("/", include_in_schema=False)
    def page() -> FileResponse:
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-cache"})

    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.get("/api/status")
    def status() -> dict[str, Any]:
        return page_status()

    @app.get("/api/map")
    def live_map() -> dict[str, Any]:
        """The robot from above: walls, bay, T, pose, scan echoes, recent path, handovers
        (forward → reset) and violations, in metres (the fleet page draws it)."""
        return board.live_map.view()

    @app.get("/api/history")
    def history() -> dict[str, list]:
        return board.history()

    @app.get("/api/hard-resets")
    def hard_resets() -> list[HardResetOut]:
        return [HardResetOut(**h) for h in op.listing()]

    @app.post("/api/hard-resets/{reset_id}/ack", responses={**errors, 404: {"model": Message}})
    def ack(
        reset_id: str, body: AckIn | None = None, authorization: str | None = Header(None)
    ) -> AckOut:
        who = operator_name(tokens, authorization)
        try:
            changed, hr = op.ack(reset_id, who)
        except KeyError:
            raise HTTPException(404, f"no hard reset {reset_id!r}") from None
        if body is not None and body.note and changed:
            op.audit.append(event="note", id=reset_id, by=who, note=body.note, at=time.time())
        message = "acknowledged: the robot resumes" if changed else "already acknowledged"
        return AckOut(changed=changed, message=message, hard_reset=HardResetOut(**hr.public()))

    @app.post("/api/stop", openapi_extra=STOP_BODY)
    def stop(
        body: bytes = Depends(raw_body), authorization: str | None = Depends(bearer)
    ) -> StopOut:
        """Hold the robot now. No token and no body needed (`curl -X POST …/api/stop`); never
        refused: a body it cannot read still stops the robot (`note` says what was wrong), a
        wrong token stops it as anonymous."""
        reason, note = stop_reason(body)
        if note and op.stopped is None:  # (logged once: a loop of presses grows no log)
            log.warning("Stop with a body not understood (%s): stopping anyway", note)
        return StopOut(stopped=True, note=note, **op.stop(reason, caller_of(tokens, authorization)))

    @app.post("/api/resume", responses={**errors, 409: {"model": Message}})
    def resume(authorization: str | None = Header(None)) -> StopOut:
        """Release a Stop: an operator's token, or none where Stop's anyone may (no tokens)."""
        who = resumer_name(tokens, op.auto_ack, authorization)
        try:
            op.resume(who)
        except Conflict as err:
            raise HTTPException(409, str(err)) from None
        return StopOut(stopped=False)

    @app.get("/api/audit")
    def audit(limit: int = 50) -> list[dict[str, Any]]:
        limit = max(0, min(limit, 1000))
        return list(op.audit.recent)[-limit:] if limit else []

    @app.get("/api/events", include_in_schema=False)
    async def events(request: Request) -> StreamingResponse:
        async def stream():
            yield "retry: 1000\n\n"  # the browser reconnects by itself after a restart
            while not closing.is_set() and not await request.is_disconnected():
                yield f"data: {json.dumps(page_status())}\n\n"
                await asyncio.sleep(EVENT_PERIOD_S)

        return StreamingResponse(
            stream(), media_type="text/event-stream", headers={"Cache-Control": "no-cache"}
        )

    @app.get("/health", responses={503: {"model": dict[str, Any]}})
    def health() -> JSONResponse:
        missing, mismatched = board.peers.missing(), board.peers.mismatched()
        ok = not missing and not mismatched
        body = {"ok": ok, "missing": missing, "config_mismatch": mismatched}
        return JSONResponse(body, status_code=200 if ok else 503)

    @app.get("/metrics", response_class=Response)
    def prometheus() -> Response:
        return Response(metrics.render(), media_type=CONTENT_TYPE)

    return app


class HttpServer:
    """uvicorn in a daemon thread; `stop()` asks it to exit and waits (bounded)."""

    def __init__(self, app: FastAPI, host: str, port: int):
        config = uvicorn.Config(
            app, host=host, port=port, log_level="warning", timeout_graceful_shutdown=1
        )
        self.app = app
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, name="http", daemon=True)
        self.url = page_url(host, port)

    def start(self, timeout: float = 10.0) -> None:
        """Serve, or raise ValueError when the port cannot be bound (uvicorn's thread ends)."""
        self.thread.start()
        deadline = time.monotonic() + timeout
        while not self.server.started:
            if not self.thread.is_alive() or time.monotonic() > deadline:
                raise ValueError(f"cannot serve HTTP on {self.url}: is the port in use?")
            time.sleep(0.02)

    def stop(self) -> None:
        self.app.state.closing.set()  # ends the event streams
        self.server.should_exit = True
        self.thread.join(timeout=5.0)
