"""What the operator's page, `GET /api/status` and `srrl up`'s progress line show: the control
loop's values (steps, mode, counters, latencies; `StatusBoard`, written after every decision),
the processes (`Peers`), the series of the plots, refused requests, and the operator's state
(`status_of`). Every read and write holds one lock; `status()` is a JSON-ready snapshot."""

from __future__ import annotations

import threading
import time
from typing import Any

from shared.srrl import ROLES
from shared.transport.keys import service_name

from ..live_map import LiveMap
from ..operator import Operator
from ..peers import Peers, actor_name

HISTORY_POINTS = 2000  # per series; when full, every other point is dropped (the shape stays)
SERIES = ("forward_return_mean_last100", "hard_resets", "soft_reset_share_last100")


class StatusBoard:
    def __init__(self, robot: str, pacing: str, peers: Peers, name: str, fleet: bool = False,
                 env_cfg: Any = None):  # fmt: skip
        self.robot, self.pacing, self.peers, self.name = robot, pacing, peers, name
        self.fleet = fleet
        self.live_map = LiveMap(env_cfg)  # GET /api/map
        self._lock = threading.Lock()
        self._loop: dict[str, Any] = {"steps": 0, "mode": "starting"}
        self._dropped: dict[str, int] = {}
        self._refused: dict[str, int] = {}  # HTTP requests refused, by status code
        self._history: dict[str, list] = {"step": [], **{k: [] for k in SERIES}}
        self._stride, self._last_step = 1, -1
        self.started = time.time()

    def update_loop(self, **values: Any) -> None:
        with self._lock:
            self._loop.update(values)

    def resuming(self, steps: int, counters: dict[str, Any]) -> None:
        """Until the loop goes on from a checkpoint (its step and machine counters): where it
        resumes from, not step 0, nor a dip to 0 of /metrics' hard-reset counters."""
        self.update_loop(steps=steps, mode="resuming", hard_resets=counters["hard_resets"],
                         hard_resets_by_cause=dict(counters["hard_resets_by_cause"]))  # fmt: skip

    def trace(self, obs: Any, info: dict[str, Any], role: str) -> None:
        """The robot's state after a decision, for its live map (GET /api/map)."""
        self.live_map.trace(obs, info, role)

    def record(self, step: int, counters: Any) -> None:
        """A point of the plots over training (every `stride` steps; the stride doubles when
        the series are full, so a run of any length fits)."""
        with self._lock:
            if step - self._last_step < self._stride:
                return
            self._last_step = step
            counters = counters() if callable(counters) else counters
            h = self._history
            h["step"].append(step)
            for k in SERIES:
                h[k].append(counters.get(k))
            if len(h["step"]) >= HISTORY_POINTS:
                for k in h:
                    h[k] = h[k][::2]
                self._stride *= 2

    def history(self) -> dict[str, list]:
        with self._lock:
            return {k: list(v) for k, v in self._history.items()}

    def count_refused(self, code: int) -> None:
        with self._lock:
            self._refused[str(code)] = self._refused.get(str(code), 0) + 1

    def set_dropped(self, dropped: dict[str, int]) -> None:
        """The supervisor's own decoders' drops (the others' come in their heartbeats)."""
        with self._lock:
            self._dropped = dict(dropped)

    def status(self) -> dict[str, Any]:
        peers = self.peers
        learner = {role: s for role in ROLES if (s := peers.learner(role))}
        actors = {}
        for role in ROLES:
            actor = peers.stats(actor_name(role, self.robot, self.fleet))
            if actor:
                actors[role] = {
                    "weights_version": int(actor.get("weights_version", 0)),
                    "served": int(actor.get("served", 0)),
                }
        with self._lock:
            dropped = {**self._dropped, **peers.dropped()}
            loop, refused = dict(self._loop), dict(self._refused)
        return {
            "robot": self.robot,
            "pacing": self.pacing,
            "config_digest": peers.digest,
            "uptime_s": time.time() - self.started,
            **loop,
            "services": peers.services(),
            "learner": learner,
            "actors": actors,
            "sim": peers.stats(service_name("sim", robot=self.robot)),
            "dropped_messages": {"total": sum(dropped.values()), "by_source": dropped},
            "refused_requests": {"total": sum(refused.values()), "by_code": refused},
        }


def status_of(board: StatusBoard, op: Operator) -> dict[str, Any]:
    """`GET /api/status`: the board and the operator's state; why the robot is held, if it is."""
    s = board.status()
    o = op.snapshot()
    s.update(o)
    if o["stopped"] is not None:
        s["mode"], s["held_reason"] = "held", f"stopped: {o['stopped']['reason']}"
    elif o["pending_hard_resets"]:
        first = o["pending_hard_resets"][0]
        s["mode"], s["held_reason"] = "held", f"hard reset {first['id']}: {first['cause']}"
    else:
        s["held_reason"] = None
    s["audit"] = list(op.audit.recent)[-20:]
    return s
