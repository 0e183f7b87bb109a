"""The evaluation's operator page and API, as in training: a hard reset waits until an operator
says "Hard reset done" with a token (the run's operator tokens: SRRL_OPERATOR_TOKEN or
--token-file). FastAPI, uvicorn in a daemon thread.

    GET  /                          the page: episodes, the pending hard reset, Stop, Resume
    GET  /api/status                episodes done and asked for, hard resets, the Stop
    POST /api/hard-resets/{id}/ack  "Hard reset done" (Bearer token; 401 none, 403 wrong, 404)
    POST /api/stop                  hold the robot now, with a reason (no token: anyone may stop;
                                    never refused, whatever the body)
    POST /api/resume                release the Stop (Bearer token): the episode under way was
                                    abandoned; the robot goes on from where it stands
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import uvicorn
from fastapi import Depends, FastAPI, Header, HTTPException, Request
from fastapi.responses import HTMLResponse

from shared.config.operators import STOP_BODY, Refused, Tokens, caller_of, operator_of, stop_reason
from shared.storage.audit import AuditLog

log = logging.getLogger("srrl.eval")


class Conflict(Exception):
    """A request that cannot be granted in the present state (HTTP 409)."""


class Asks:
    """Hard resets asked for and their acknowledgements, the Stops (thread-safe). Each is in the
    audit log (fsync'ed before the page's answer) with training's events and fields, but for a
    training step: the episodes done when the hard reset was asked for."""

    def __init__(self, robot: str, episodes: int, audit: AuditLog | None = None):
        self.robot, self.episodes, self.done = robot, episodes, 0
        self.audit = audit or AuditLog(None)
        self._lock, self._n = threading.Lock(), 0
        self.pending: dict[str, dict[str, Any]] = {}
        self.acked: list[dict[str, Any]] = []
        self._events: dict[str, threading.Event] = {}
        self.stopped: dict[str, Any] | None = None  # {"reason", "by", "at"} while stopped
        self.stops: list[dict[str, Any]] = []  # every Stop, with who released it and when

    def ask(self, cause: str) -> tuple[str, threading.Event]:
        with self._lock:
            self._n += 1
            rid = f"{self.robot}-e{self._n}"
            self.pending[rid] = {"id": rid, "cause": cause, "requested_at": time.time()}
            self._events[rid] = threading.Event()
            self.audit.append(event="hard_reset_requested", id=rid, robot=self.robot,
                              cause=cause, episodes_done=self.done,
                              at=self.pending[rid]["requested_at"])  # fmt: skip
            return rid, self._events[rid]

    def ack(self, rid: str, who: str) -> bool:
        """True if this acknowledged it; False if it was acknowledged before; KeyError: none."""
        with self._lock:
            if rid not in self._events:
                raise KeyError(rid)
            entry = self.pending.pop(rid, None)
            if entry is None:
                return False
            at = time.time()
            self.acked.append({**entry, "acked_by": who, "acked_at": at})
            self.audit.append(event="hard_reset_acked", id=rid, robot=self.robot, by=who,
                              auto=False, at=at, waited_s=at - entry["requested_at"])  # fmt: skip
            self._events[rid].set()
            return True

    def stop(self, reason: str, who: str) -> dict[str, Any]:
        """Stop (a second Stop while stopped changes nothing); the Stop in force."""
        with self._lock:
            if self.stopped is None:  # (a 2nd Stop is not recorded: no token, no log growth)
                self.stopped = {"reason": reason, "by": who, "at": time.time()}
                self.audit.append(event="stop", robot=self.robot, **self.stopped)
            return dict(self.stopped)

    def resume(self, who: str) -> bool:
        """Release the Stop; False if there was none; Conflict while a hard reset is pending (as
        training's: the robot is put back first)."""
        with self._lock:
            if self.pending:
                raise Conflict(
                    f"hard reset {', '.join(self.pending)} pending: acknowledge it first"
                )
            if self.stopped is None:
                return False
            self.stops.append({**self.stopped, "resumed_by": who, "resumed_at": time.time()})
            self.audit.append(event="resume", robot=self.robot, by=who,
                              at=self.stops[-1]["resumed_at"])  # fmt: skip
            self.stopped = None
            return True

    def every_stop(self) -> list[dict[str, Any]]:
        """The Stops resumed, then the one in force (if any): who, why, when."""
        with self._lock:
            return [*self.stops, *([dict(self.stopped)] if self.stopped else [])]

    def is_stopped(self) -> bool:
        return self.stopped is not None

    def status(self) -> dict[str, Any]:
        with self._lock:
            return {"robot": self.robot, "episodes_done": self.done, "episodes": self.episodes,
                    "pending_hard_resets": list(self.pending.values()),
                    "acked_hard_resets": list(self.acked),
                    "stopped": None if self.stopped is None else dict(self.stopped),
                    "stops": list(self.stops)}  # fmt: skip


PAGE = """<!doctype html><html lang="en"><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1"><title>srrl eval</title>
<style>body{font:16px system-ui;margin:2em}#alarm,#stopped{background:#c00;color:#fff;padding:1em}
button{font-size:1.2em;padding:.5em 1em}#stop{background:#c00;color:#fff}</style>
<h1>Evaluation of <span id="robot"></span></h1><p id="progress"></p>
<p><button id="stop">Stop</button> <input id="reason" maxlength="500" placeholder="why (optional)">
</p><p id="contact"></p>
<section id="stopped" hidden><h2>STOPPED</h2><p id="why"></p><p>The episode under way is
abandoned; after Resume the robot goes on from where it stands.</p>
<button id="resume">Resume</button></section>
<section id="alarm" hidden><h2>HARD RESET PENDING</h2><p id="cause"></p>
<p>Put the robot back in ρ0, then:</p><button id="done">Hard reset done</button></section>
<p><input id="token" type="password" placeholder="operator token"></p><p id="msg"></p>
<script>
const $ = (id) => document.getElementById(id);
async function poll() {
  let s;
  try { s = await (await fetch("/api/status")).json(); $("contact").textContent = ""; }
  catch (e) { $("contact").textContent = "no contact with the evaluator"; return; }
  $("robot").textContent = s.robot;
  $("progress").textContent = `${s.episodes_done} of ${s.episodes} forward episodes`;
  const p = s.pending_hard_resets[0];
  $("alarm").hidden = !p;
  if (p) { $("cause").textContent = `${p.id}: ${p.cause}`; $("done").dataset.id = p.id; }
  $("stopped").hidden = !s.stopped;
  if (s.stopped) $("why").textContent = `by ${s.stopped.by}: ${s.stopped.reason}`;
}
async function post(url, body, said) {
  const r = await fetch(url, {method: "POST", body: body && JSON.stringify(body),
    headers: {"Content-Type": "application/json", Authorization: `Bearer ${$("token").value}`}});
  const d = (await r.json()).detail;  // a string, or pydantic's list of errors
  $("msg").textContent = !d ? said : Array.isArray(d) ? d.map((e) => e.msg).join("; ") : d;
  poll();
}
$("done").addEventListener("click", () => post(`/api/hard-resets/${$("done").dataset.id}/ack`,
  null, "hard reset acknowledged"));
$("stop").addEventListener("click", () => post("/api/stop",
  $("reason").value ? {reason: $("reason").value} : null, "stopped: the robot is held"));
$("resume").addEventListener("click", () => post("/api/resume", null, "resumed"));
poll(); setInterval(poll, 1000);
</script></html>"""


async def raw_body(request: Request) -> bytes:  # (as training's page: FastAPI's, not shared/)
    return await request.body()


def bearer(request: Request) -> str | None:  # (so that nothing about it is a 422)
    return request.headers.get("authorization")


def make_app(asks: Asks, tokens: Tokens) -> FastAPI:
    app = FastAPI(title="srrl eval", docs_url=None, redoc_url=None)

    @app.get("/", response_class=HTMLResponse)
    def page() -> str:
        return PAGE

    @app.get("/api/status")
    def status() -> dict[str, Any]:
        return asks.status()

    def operator(authorization: str | None) -> str:  # (the rule: shared/config/operators.py)
        try:
            return operator_of(tokens, authorization)
        except Refused as err:
            raise HTTPException(err.status, str(err), headers=err.headers) from None

    @app.post("/api/stop", openapi_extra=STOP_BODY)
    def stop(body: bytes = Depends(raw_body), authorization: str | None = Depends(bearer)) -> dict:
        """Hold the robot now. No token and no body needed (`curl -X POST …/api/stop`); never
        refused: a body it cannot read still stops the robot (`note` says what was wrong), a
        wrong token stops it as anonymous. (A sync route: the audit's fsync off the loop.)"""
        reason, note = stop_reason(body)
        if note and not asks.is_stopped():  # (logged once: a loop of presses grows no log)
            log.warning("Stop with a body not understood (%s): stopping anyway", note)
        who = caller_of(tokens, authorization)
        return {"stopped": True, "note": note, **asks.stop(reason, who)}

    @app.post("/api/resume")
    def resume(authorization: str | None = Header(None)) -> dict[str, Any]:
        try:
            return {"stopped": False, "changed": asks.resume(operator(authorization))}
        except Conflict as err:
            raise HTTPException(409, str(err)) from None

    @app.post("/api/hard-resets/{reset_id}/ack")
    def ack(reset_id: str, authorization: str | None = Header(None)) -> dict[str, Any]:
        who = operator(authorization)
        try:
            changed = asks.ack(reset_id, who)
        except KeyError:
            raise HTTPException(404, f"no hard reset {reset_id}") from None
        return {"changed": changed, "acked_by": who}

    return app


def serve_http(app: FastAPI, host: str, port: int) -> uvicorn.Server:
    """uvicorn in a daemon thread, started (ValueError: the port cannot be bound)."""
    server = uvicorn.Server(uvicorn.Config(app, host=host, port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, name="http", daemon=True)
    thread.start()
    deadline = time.monotonic() + 10.0
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise ValueError(f"cannot serve HTTP on {host}:{port}: is the port in use?")
        time.sleep(0.02)
    return server
