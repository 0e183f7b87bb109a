"""The fleet's operator page and API (services/supervisor/fleet_board.py gathers the robots; each
robot's supervisor checks the token and acts). One robot's API under /api/robots/{robot}/…; the
fleet-wide routes keep the single robot's paths:

    GET  /                                       the fleet page (static/fleet.html)
    GET  /api/status                             today's fields for the fleet + robots: {id: …}
    GET  /api/map                                each robot's live map (pose, scan, trajectory)
    GET  /api/hard-resets                        every robot's hard resets
    POST /api/hard-resets/{id}/ack               "Hard reset done": the id names its robot
    POST /api/robots/{robot}/hard-resets/{id}/ack   the same, refused (409) for another robot's id
    POST /api/robots/{robot}/stop | resume       one robot
    POST /api/stop | /api/resume                 every robot (each answers for itself)
    GET  /api/events                             server-sent events: status and maps, 2 Hz
    GET  /health                                 503 while a robot's supervisor is unreachable
    GET  /metrics                                every robot's series, labelled robot="…"
"""

from __future__ import annotations

import asyncio
import logging
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from fastapi import Depends, FastAPI, Header, Request
from fastapi.responses import FileResponse, JSONResponse, Response, StreamingResponse
from fastapi.staticfiles import StaticFiles
from prometheus_client.parser import text_string_to_metric_families

from ..fleet_answers import valid_hard_resets
from ..fleet_board import FleetBoard, robot_of
from .app import EVENT_PERIOD_S, STATIC, raw_body
from .metrics import CONTENT_TYPE
from .safe_json import SafeJSON, dumps

log = logging.getLogger("srrl.fleet")


def make_fleet_app(board: FleetBoard) -> FastAPI:
    app = FastAPI(title="SRRL fleet", version="1", default_response_class=SafeJSON)
    app.state.closing = threading.Event()
    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    def known(robot: str) -> JSONResponse | None:
        if robot not in board.pages:
            return JSONResponse({"detail": f"no robot {robot!r} in this fleet"}, 404)
        return None

    def passed_on(robot: str, path: str, auth: str | None, body: bytes) -> JSONResponse:
        code, answer = board.forward(robot, "POST", path, auth, body)
        if not isinstance(answer, dict | list):
            answer = {"detail": str(answer)}
        return SafeJSON(answer, code)  # (its 422 may echo a lone surrogate, a NaN)

    def each_robot(ask: Callable[[str], Any]) -> dict[str, Any]:
        """`ask(robot)` of every robot at once: one slow robot delays no other's answer."""
        with ThreadPoolExecutor(max_workers=len(board.pages)) as pool:
            return dict(zip(board.pages, pool.map(ask, board.pages), strict=True))

    @app.get("/", include_in_schema=False)
    def page() -> FileResponse:
        return FileResponse(STATIC / "fleet.html", headers={"Cache-Control": "no-store"})

    @app.get("/api/status")
    def status() -> dict[str, Any]:
        return board.status()

    @app.get("/api/map")
    def maps() -> dict[str, Any]:
        return board.maps()

    @app.get("/api/robots/{robot}/status")
    def robot_status(robot: str) -> Any:
        return known(robot) or board.robot_status(robot) or JSONResponse({"detail": "none"}, 503)

    @app.get("/api/hard-resets")
    def hard_resets() -> list[dict[str, Any]]:
        listings = each_robot(lambda r: board.forward(r, "GET", "/api/hard-resets", None))
        out = [h for code, got in listings.values() if code == 200 for h in valid_hard_resets(got)]
        return sorted(out, key=lambda h: h.get("requested_at", 0))

    # The routes that pass an action on are plain `def`s: FastAPI runs them in its thread pool,
    # so a supervisor slow to answer never stalls the page's other requests or its events.
    @app.post("/api/hard-resets/{reset_id}/ack")
    def ack(reset_id: str, body: bytes = Depends(raw_body),
            authorization: str | None = Header(None)):  # fmt: skip
        robot = robot_of(reset_id)
        if robot not in board.pages:
            return JSONResponse({"detail": f"no hard reset {reset_id!r} in this fleet"}, 404)
        return passed_on(robot, f"/api/hard-resets/{reset_id}/ack", authorization, body)

    @app.post("/api/robots/{robot}/hard-resets/{reset_id}/ack")
    def robot_ack(robot: str, reset_id: str, body: bytes = Depends(raw_body),
                  authorization: str | None = Header(None)):  # fmt: skip
        if (refused := known(robot)) is not None:
            return refused
        if robot_of(reset_id) != robot:
            detail = f"hard reset {reset_id} is not robot {robot}'s: nothing acknowledged"
            return JSONResponse({"detail": detail}, 409)
        return passed_on(robot, f"/api/hard-resets/{reset_id}/ack", authorization, body)

    @app.post("/api/robots/{robot}/{action}")
    def robot_action(robot: str, action: str, body: bytes = Depends(raw_body),
                     authorization: str | None = Header(None)):  # fmt: skip
        if (refused := known(robot)) is not None:
            return refused
        if action not in ("stop", "resume"):
            return JSONResponse({"detail": f"no action {action!r} (stop or resume)"}, 404)
        return passed_on(robot, f"/api/{action}", authorization, body)

    @app.post("/api/{action}")
    def fleet_action(action: str, body: bytes = Depends(raw_body),
                     authorization: str | None = Header(None)):  # fmt: skip
        """Stop (or resume) every robot, all at once: each supervisor answers for its own, said
        per robot. 200 when every robot did it; 503 when one was not reached (not delivered);
        504 when one got it and did not answer; else the first refusal's code (401, 403, 409).
        A robot whose run has finished (its supervisor gone) is passed over: nothing to stop."""
        if action not in ("stop", "resume"):
            return JSONResponse({"detail": f"no action {action!r} (stop or resume)"}, 404)

        def one(robot: str) -> dict[str, Any]:
            if board.finished(robot):
                return {"code": 200, "finished": True}
            code, answer = board.forward(robot, "POST", f"/api/{action}", authorization, body)
            return {**(answer if isinstance(answer, dict) else {}), "code": code}  # code: ours

        answers = each_robot(one)
        codes = [a["code"] for a in answers.values()]
        code = next((c for c in (503, 504) if c in codes), None)
        code = code or next((c for c in codes if c != 200), 200)
        return SafeJSON({"robots": answers}, code)

    @app.get("/api/events", include_in_schema=False)
    async def events(request: Request) -> StreamingResponse:
        async def stream():
            while not app.state.closing.is_set() and not await request.is_disconnected():
                data = dumps({"status": board.status(), "map": board.maps()})
                yield f"data: {data}\n\n"
                await asyncio.sleep(EVENT_PERIOD_S)

        return StreamingResponse(stream(), media_type="text/event-stream")

    @app.get("/health")
    def health() -> JSONResponse:
        modes = {r: x["mode"] for r, x in board.status()["robots"].items()}
        down = [r for r in board.pages if modes[r] == "unreachable"]  # (finished: not down)
        body = {"ok": not down, "unreachable": down}
        return JSONResponse(body, 200 if not down else 503)

    @app.get("/metrics", response_class=Response)
    def prometheus() -> Response:
        answers = each_robot(lambda r: board.forward(r, "GET", "/metrics", None))
        texts = {r: t for r, (code, t) in answers.items() if code == 200 and isinstance(t, str)}
        return Response(merged_metrics(texts), media_type=CONTENT_TYPE)

    return app


def merged_metrics(texts: dict[str, str]) -> bytes:
    """Every robot's Prometheus text as one: each series labelled robot="…" (the shared
    learners' and actors' series too: each robot's view of them), one family per name."""
    families: dict[str, tuple[str, str, list[str]]] = {}
    for robot, text in texts.items():
        try:
            parsed = list(text_string_to_metric_families(text))
        except (ValueError, TypeError, IndexError) as err:  # not Prometheus text: left out
            log.warning("robot %s: its /metrics is not Prometheus text (%s): left out", robot, err)
            continue
        for fam in parsed:
            name = f"{fam.name}_total" if fam.type == "counter" else fam.name
            _, _, lines = families.setdefault(name, (fam.documentation, fam.type, []))
            for sample in fam.samples:
                labels = {**sample.labels, "robot": sample.labels.get("robot", robot)}
                inner = ",".join(f'{k}="{_escaped(v)}"' for k, v in labels.items())
                lines.append(f"{sample.name}{{{inner}}} {_number(sample.value)}")
    out = []
    for name, (doc, kind, lines) in families.items():
        out += [f"# HELP {name} {_escaped(doc, help_text=True)}", f"# TYPE {name} {kind}", *lines]
    return ("\n".join(out) + "\n").encode() if out else b""


def _escaped(text: str, help_text: bool = False) -> str:
    text = str(text).replace("\\", "\\\\").replace("\n", "\\n")
    return text if help_text else text.replace('"', '\\"')


def _number(value: float) -> str:
    return repr(float(value)) if value == value and abs(value) != float("inf") else str(value)
