"""What the supervisor knows about the system, for `GET /api/status` and `srrl up`'s progress.

Fed from two sides: the bus (liveliness and heartbeats, by a pump thread) and the control loop
(steps, role, counters, after every step). Every read and write holds one lock; `status()` is a
JSON-ready snapshot. A process counts as alive while its liveliness token exists *and* its
heartbeat is fresh (a frozen process keeps its token until the lease ends).
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from typing import Any

from shared.wire import Heartbeat, LearnerAck

STALE_S = 3.0  # six missed heartbeats
HISTORY_POINTS = 2000  # per series; when full, every other point is dropped (the shape stays)
SERIES = ("forward_return_mean_last100", "hard_resets", "soft_reset_share_last100")


class StatusBoard:
    def __init__(self, robot: str, pacing: str, required: list[str], digest: str, name: str):
        self.robot, self.pacing, self.required, self.digest = robot, pacing, required, digest
        self.name = name
        self._lock = threading.Lock()
        self._services: dict[str, dict[str, Any]] = {}
        self._loop: dict[str, Any] = {"steps": 0, "mode": "starting"}
        self._acks: dict[str, dict[str, Any]] = {}
        self._dropped: dict[str, int] = {}
        self._refused: dict[str, int] = {}  # HTTP requests refused, by status code
        self._history: dict[str, list] = {"step": [], **{k: [] for k in SERIES}}
        self._stride, self._last_step = 1, -1
        self.started = time.time()

    def _entry(self, name: str) -> dict[str, Any]:
        return self._services.setdefault(
            name,
            {
                "token": False,
                "beat_at": None,
                "pid": None,
                "digest": None,
                "stats": {},
                "down_since": None,
                "restarts": 0,  # a new pid in its heartbeats: the process was restarted
            },
        )

    def on_alive(self, name: str, alive: bool) -> None:
        with self._lock:
            e = self._entry(name)
            e["token"] = alive
            if not alive:
                e["down_since"] = time.time()

    def on_heartbeat(self, msg: Heartbeat) -> None:
        """A heartbeat's stats are shown and summed: only finite numbers are kept (any client
        of the bus can publish one, so its values are not trusted to be numbers)."""
        stats = {
            k: v
            for k, v in msg.stats.items()
            if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
        }
        msg = dataclasses.replace(msg, stats=stats)
        with self._lock:
            e = self._entry(msg.service)
            if e["pid"] is not None and e["pid"] != msg.pid:
                e["restarts"] += 1
            e.update(
                beat_wall=time.time(),
                beat_at=time.monotonic(),
                pid=msg.pid,
                digest=msg.config_digest,
                stats=msg.stats,
                down_since=None,
            )

    def learner_ack(self, role: str, ack: LearnerAck) -> None:
        with self._lock:
            self._acks[role] = {
                "updates": ack.updates,
                "weights_version": ack.weights_version,
                "replay_size": ack.replay_size,
            }

    def update_loop(self, **values: Any) -> None:
        with self._lock:
            self._loop.update(values)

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
        with self._lock:
            self._dropped = dict(dropped)

    def _alive(self, e: dict[str, Any]) -> bool:
        fresh = e["beat_at"] is not None and time.monotonic() - e["beat_at"] < STALE_S
        return bool(e["token"] and fresh)

    def alive(self, name: str) -> bool:
        """Its liveliness token is there and its heartbeat fresh."""
        with self._lock:
            return self._alive(self._entry(name))

    def pid(self, name: str) -> int | None:
        """The pid its last heartbeat named (a new one: the process was restarted)."""
        with self._lock:
            return self._entry(name)["pid"]

    def token(self, name: str) -> bool:
        """Its liveliness token is there (gone within milliseconds when a process dies)."""
        with self._lock:
            return bool(self._entry(name)["token"])

    def missing(self) -> list[str]:
        """Required services not (yet) alive."""
        with self._lock:
            return [n for n in self.required if not self._alive(self._entry(n))]

    def mismatched(self) -> list[str]:
        """Required services whose run configuration differs from the supervisor's."""
        with self._lock:
            return [n for n in self.required if self._entry(n)["digest"] not in (None, self.digest)]

    def ready(self) -> bool:
        return not self.missing() and not self.mismatched()

    def stats(self, name: str) -> dict[str, Any]:
        with self._lock:
            return dict(self._entry(name)["stats"])

    def total_updates(self) -> int:
        with self._lock:
            total = 0
            for role in ("forward", "reset"):
                beat = self._services.get(f"learner-{role}", {}).get("stats", {})
                total += max(
                    int(beat.get("updates", 0)), self._acks.get(role, {}).get("updates", 0)
                )
            return total

    def status(self) -> dict[str, Any]:
        with self._lock:
            services = {}
            for name, e in sorted(self._services.items()):
                age = None if e["beat_at"] is None else time.monotonic() - e["beat_at"]
                down = e["down_since"]
                if not self._alive(e) and down is None:
                    down = e.get("beat_wall")  # stuck or gone: since its last heartbeat
                services[name] = {
                    "alive": self._alive(e),
                    "liveliness": e["token"],
                    "heartbeat_age_s": age,
                    "pid": e["pid"],
                    "config_matches": e["digest"] in (None, "", self.digest),
                    "down_since": down,
                    "restarts": e["restarts"],
                }
            for name in self.required:
                services.setdefault(name, {"alive": False, "liveliness": False})
            learner, actors = {}, {}
            dropped = dict(self._dropped)
            for role in ("forward", "reset"):
                beat = self._services.get(f"learner-{role}", {}).get("stats", {})
                ack = self._acks.get(role, {})
                if beat or ack:
                    learner[role] = {
                        "updates": max(int(beat.get("updates", 0)), ack.get("updates", 0)),
                        "updates_per_s": float(beat.get("updates_per_s", 0.0)),
                        "weights_version": max(
                            int(beat.get("weights_version", 0)), ack.get("weights_version", 0)
                        ),
                        "replay_size": max(
                            int(beat.get("replay_size", 0)), ack.get("replay_size", 0)
                        ),
                        "policy_lag_updates": float(beat.get("policy_lag_updates", 0.0)),
                        "policy_lag_steps": float(beat.get("policy_lag_steps", 0.0)),
                        "checkpoint_failures": int(beat.get("checkpoint_failures", 0)),
                    }
                actor = self._services.get(f"actor-{role}-{self.robot}", {}).get("stats", {})
                if actor:
                    actors[role] = {
                        "weights_version": int(actor.get("weights_version", 0)),
                        "served": int(actor.get("served", 0)),
                    }
            for name, e in self._services.items():
                if e["stats"].get("dropped"):
                    dropped[name] = int(e["stats"]["dropped"])
            loop, refused = dict(self._loop), dict(self._refused)
            sim = dict(self._services.get(f"sim-{self.robot}", {}).get("stats", {}))
        return {
            "robot": self.robot,
            "pacing": self.pacing,
            "config_digest": self.digest,
            "uptime_s": time.time() - self.started,
            **loop,
            "services": services,
            "learner": learner,
            "actors": actors,
            "sim": sim,
            "dropped_messages": {"total": sum(dropped.values()), "by_source": dropped},
            "refused_requests": {"total": sum(refused.values()), "by_code": refused},
        }
