"""The operator's page of a fleet, its gatherer (`python -m services.supervisor.fleet`, which
`srrl up --robots N` starts as `operator`). One page and one API for every robot, over
their supervisors' own APIs: each robot keeps its supervisor (its machine, command gate, hard-
reset queue, checkpoints), which stays the one that checks a token and writes the audit log;
this process reads their `/api/status` (and `/api/map`) twice a second and passes each operator
action to the supervisor of the robot it names, with the operator's Authorization header as it
came. A supervisor that cannot be reached is shown as such, and an action for it is answered 503
"not delivered" (never retried behind the operator's back).

    board = FleetBoard({"r0": "http://127.0.0.1:8101", "r1": "http://127.0.0.1:8102"})
    board.poll()                         # the gatherer thread: every robot's status
    board.status()                       # GET /api/status: today's fields + robots: {id: …}
    board.forward("r1", "POST", "/api/hard-resets/r1-2/ack", auth)   # (code, body)
"""

from __future__ import annotations

import http.client
import json
import logging
import threading
import time
import urllib.error
import urllib.request
from typing import Any

from .fleet_answers import status_error

log = logging.getLogger("srrl.fleet")

POLL_S = 0.5
TIMEOUT_S = 2.0
ACTION_TIMEOUT_S = 5.0  # an operator's action waits longer for its answer than a status poll
SENT = -1  # call(): the request went out, no answer came (it may have been carried out)
STALE_S = 3.0  # no status for this long: the robot's supervisor counts as unreachable


def robot_of(reset_id: str) -> str:
    """The robot a hard reset's id names: `r1-3` → `r1` (ids are `<robot>-<n>`)."""
    robot, _, n = reset_id.rpartition("-")
    return robot if robot and n.isascii() and n.isdigit() else ""


def call(url: str, method: str = "GET", headers: dict[str, str] | None = None,
         body: bytes | None = None, timeout: float = TIMEOUT_S) -> tuple[int, Any]:  # fmt: skip
    """One HTTP request: (status code, decoded JSON or text). 0: not reached at all (no
    connection, or the request could not be written: urllib's URLError); SENT: the request went
    out and no answer came in time, or the connection broke before it (the server may be
    carrying it out: an operator's action is then "delivery unknown", not "not delivered")."""
    req = urllib.request.Request(url, data=body, method=method, headers=headers or {})
    try:
        with urllib.request.urlopen(req, timeout=timeout) as r:
            code, raw, kind = r.status, r.read(), r.headers.get("content-type", "")
    except urllib.error.HTTPError as err:
        code, raw, kind = err.code, err.read(), err.headers.get("content-type", "")
    except (urllib.error.URLError, ValueError) as err:  # (before OSError: URLError is one)
        return 0, {"detail": str(err)}
    except (OSError, http.client.HTTPException) as err:  # a read timeout, died mid-answer
        return SENT, {"detail": str(err) or type(err).__name__}
    if "json" in kind:
        try:
            return code, json.loads(raw)
        except (ValueError, RecursionError):  # (nested ~1000 deep: a RecursionError)
            return code, {"detail": "malformed JSON"}
    return code, raw.decode(errors="replace")


class FleetBoard:
    """Every robot's last status (and map), as the gatherer fetched them; thread-safe."""

    def __init__(self, pages: dict[str, str], clock: Any = time.monotonic):
        self.pages, self.clock = dict(pages), clock
        self._lock = threading.Lock()
        self._status: dict[str, dict[str, Any]] = {}
        self._map: dict[str, dict[str, Any]] = {}
        self._seen: dict[str, float] = {}  # when each robot's status last came
        self._error: dict[str, str] = {}
        self.started = time.time()

    # --- the gatherer --------------------------------------------------------------------------
    def poll(self, robots: list[str] | None = None) -> None:
        for robot in robots or list(self.pages):
            code, status = call(self.pages[robot] + "/api/status")
            malformed = status_error(status) if code == 200 else None
            fine = code == 200 and malformed is None
            _, world = call(self.pages[robot] + "/api/map") if fine else (0, None)
            with self._lock:
                if fine:
                    self._status[robot], self._seen[robot] = status, self.clock()
                    self._error.pop(robot, None)
                    if isinstance(world, dict):
                        self._map[robot] = world
                else:
                    why = {0: "not reachable", SENT: "no answer in time"}
                    self._error[robot] = malformed or why.get(code, f"HTTP {code}")

    def run(self, stop: threading.Event) -> None:
        """One thread per robot: a slow or dead supervisor never delays another's status."""

        def follow(robot: str) -> None:
            while not stop.is_set():
                try:
                    self.poll([robot])
                except Exception as err:  # never the end of this robot's status (it comes back)
                    why = f"its status could not be read: {err!r}"[:200]
                    with self._lock:
                        new, self._error[robot] = self._error.get(robot) != why, why
                    if new:  # (logged once, not twice a second)
                        log.exception("robot %s: %s", robot, why)
                stop.wait(POLL_S)

        for robot in self.pages:
            threading.Thread(target=follow, args=(robot,), daemon=True, name=robot).start()

    # --- what the page shows -------------------------------------------------------------------
    def reachable(self, robot: str) -> bool:
        with self._lock:
            seen = self._seen.get(robot)
        return seen is not None and self.clock() - seen < STALE_S

    def finished(self, robot: str) -> bool:
        """Its run is over and its supervisor gone (an action has nobody to go to)."""
        with self._lock:
            s, error = self._status.get(robot), self._error.get(robot)
        reachable = self.reachable(robot)
        return not reachable and summary(robot, s, reachable, error)["mode"] == "finished"

    def robot_status(self, robot: str) -> dict[str, Any] | None:
        with self._lock:
            return self._status.get(robot)

    def maps(self) -> dict[str, Any]:
        with self._lock:
            return dict(self._map)

    def status(self) -> dict[str, Any]:
        """Today's fields for the whole fleet (sums, every pending hard reset in one queue,
        the shared learners), and `robots`: each robot's own."""
        with self._lock:
            statuses, errors = dict(self._status), dict(self._error)
        robots = {
            r: summary(r, statuses.get(r), self.reachable(r), errors.get(r)) for r in self.pages
        }
        known = [statuses[r] for r in self.pages if r in statuses]
        # The shared parts (learners, actors, services) from the robots reachable now: a finished
        # or unreachable robot's last status is frozen (its learner figures and services too).
        live = [statuses[r] for r in self.pages if r in statuses and robots[r]["reachable"]]
        newest = max(live or known, key=lambda s: (bool(s.get("learner")), s.get("steps", 0)),
                     default={})  # fmt: skip
        pending = [h for s in known for h in s.get("pending_hard_resets", [])]
        pending.sort(key=lambda h: h.get("requested_at", 0))
        services: dict[str, Any] = {}
        gone = [statuses[r] for r in self.pages if r in statuses and not robots[r]["reachable"]]
        for s in gone + live:  # the live robots' say last
            services.update(s.get("services", {}))
        held = [f"{r}: {x['held_reason']}" for r, x in robots.items() if x["held_reason"]]
        dropped = sum(s.get("dropped_messages", {}).get("total", 0) for s in known)
        return {
            "fleet": True,
            "robot": ",".join(self.pages),
            "pacing": newest.get("pacing"),
            "config_digest": newest.get("config_digest"),
            "uptime_s": time.time() - self.started,
            "steps": sum(x["steps"] for x in robots.values()),
            "hard_resets": sum(x["hard_resets"] for x in robots.values()),
            "mode": fleet_mode(robots),
            "held_reason": "; ".join(held) or None,
            "pending_hard_resets": pending,
            "stopped": {r: x["stopped"] for r, x in robots.items() if x["stopped"]} or None,
            "resume_needs_token": any(
                x["resume_needs_token"] for x in robots.values() if x["reachable"]
            ),
            "services": services,
            "learner": newest.get("learner", {}),
            "actors": newest.get("actors", {}),
            "dropped_messages": {"total": dropped},
            "robots": robots,
        }

    # --- operator actions, passed on ----------------------------------------------------------
    def forward(self, robot: str, method: str, path: str, auth: str | None,
                body: bytes | None = None) -> tuple[int, Any]:  # fmt: skip
        """The action to `robot`'s supervisor as the operator sent it; 503 when it is not
        reached (the operator is told it was not delivered), 504 when it went out and no answer
        came (it may have been carried out: the operator is told to look)."""
        headers = {"Content-Type": "application/json"}
        if auth:
            headers["Authorization"] = auth
        url = self.pages[robot] + path
        code, answer = call(url, method, headers, body or b"", ACTION_TIMEOUT_S)
        if code == 0:
            return 503, {"detail": f"robot {robot}'s supervisor cannot be reached: NOT delivered"}
        if code == SENT:
            return 504, {"detail": f"robot {robot}'s supervisor got the request but did not "
                                   f"answer within {ACTION_TIMEOUT_S:.0f} s: it may have been "
                                   f"carried out, check the robot's state"}  # fmt: skip
        return code, answer


def summary(robot: str, s: dict[str, Any] | None, reachable: bool, error: str | None) -> dict:
    """One robot's line of the fleet: what the operator needs to see at a glance."""
    s = s or {}
    counters = s.get("counters") or {}
    sim = s.get("sim") or {}
    own = {n: v for n, v in (s.get("services") or {}).items() if n.partition("-")[2] == robot}
    steps, most = int(s.get("steps", 0)), s.get("max_steps")
    done = s.get("mode") == "finished" or (most is not None and steps >= most)
    mode = s.get("mode", "unknown") if reachable else ("finished" if done else "unreachable")
    return {
        "robot": robot,
        "reachable": reachable,
        "error": None if reachable or done else (error or "no status yet"),
        "steps": steps,
        "max_steps": most,
        "mode": mode,
        "held_reason": s.get("held_reason"),
        "hard_resets": int(counters.get("hard_resets", s.get("hard_resets", 0)) or 0),
        "pending_hard_resets": len(s.get("pending_hard_resets") or []),
        "return": counters.get("forward_return_mean_last100"),
        "deadman_stops": int(s.get("deadman", sim.get("deadman", 0)) or 0),
        # at the robot: observation → the next step command (ms, its newest samples)
        "latency_ms_p50": sim.get("latency_ms_p50"),
        "latency_ms_p99": sim.get("latency_ms_p99"),
        "stopped": s.get("stopped"),
        "resume_needs_token": s.get("resume_needs_token", True),
        "services": own,
    }


def fleet_mode(robots: dict[str, dict[str, Any]]) -> str:
    """`held` when a robot waits for a person or is stopped, else the modes' mix."""
    modes = {x["mode"] for x in robots.values()}
    if any(x["pending_hard_resets"] or x["stopped"] for x in robots.values() if x["reachable"]):
        return "held"
    return modes.pop() if len(modes) == 1 else "mixed"
