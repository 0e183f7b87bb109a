"""Who is alive and what their heartbeats say: every process of the run, as the supervisor hears
of it over the bus (liveliness tokens and heartbeats, fed by `pump` on its own thread), and the
learners' acks. The robot link, the actor client and the learner feed ask it who is gone or
restarted and how far each learner got; the status view shows it.

A process counts as alive while its liveliness token exists *and* its heartbeat is fresh (a
frozen process keeps its token until the lease ends). Thread-safe: one lock.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from typing import Any

from shared.srrl import ROLES
from shared.transport.keys import Keys, service_name
from shared.transport.messages import Decoder, Heartbeat, LearnerAck, is_finite_number

STALE_S = 3.0  # six missed heartbeats


def _blank() -> dict[str, Any]:
    return {
        "token": False,
        "beat_at": None,
        "beat_wall": None,
        "pid": None,
        "digest": None,
        "stats": {},
        "down_since": None,
        "restarts": 0,  # a new pid in its heartbeats: the process was restarted
    }


def actor_name(role: str, robot: str, fleet: bool = False) -> str:
    """The actor that answers `robot`'s queries: its own, or a fleet's (one for every robot)."""
    return service_name("actor", role, None if fleet else robot)


def required_services(robot: str, with_reset: bool, fleet: bool = False) -> list[str]:
    """The processes a run of one robot needs before it starts (and while it runs); a fleet's
    robot shares the actors and learners with the others."""
    names = [service_name("sim", robot=robot)]
    for role in ROLES if with_reset else ROLES[:1]:
        names += [actor_name(role, robot, fleet), service_name("learner", role)]
    return names


class Peers:
    def __init__(
        self, required: list[str], digest: str, clock: Callable[[], float] = time.monotonic
    ):
        self.required, self.digest, self.clock = list(required), digest, clock
        self._lock = threading.Lock()
        self._services: dict[str, dict[str, Any]] = {}
        self._acks: dict[str, dict[str, Any]] = {}

    def _entry(self, name: str) -> dict[str, Any]:
        """The record of `name`, made on first news of it."""
        if name not in self._services:
            self._services[name] = _blank()
        return self._services[name]

    def _peek(self, name: str) -> dict[str, Any]:
        """The record of `name` for reading (a process never heard of is not added)."""
        return self._services.get(name) or _blank()

    # --- fed from the bus ------------------------------------------------------------------------
    def on_alive(self, name: str, alive: bool) -> None:
        with self._lock:
            e = self._entry(name)
            e["token"] = alive
            if not alive:
                e["down_since"] = time.time()

    def on_heartbeat(self, msg: Heartbeat) -> None:
        """A heartbeat's stats are shown and summed: only finite numbers are kept (any client
        of the bus can publish one, so its values are not trusted to be numbers)."""
        stats = {k: v for k, v in msg.stats.items() if is_finite_number(v)}
        with self._lock:
            e = self._entry(msg.service)
            if e["pid"] is not None and e["pid"] != msg.pid:
                e["restarts"] += 1
            e.update(
                beat_wall=time.time(),
                beat_at=self.clock(),
                pid=msg.pid,
                digest=msg.config_digest,
                stats=stats,
                down_since=None,
            )

    def learner_ack(self, role: str, ack: LearnerAck) -> None:
        with self._lock:
            self._acks[role] = {
                "updates": ack.updates,
                "weights_version": ack.weights_version,
                "replay_size": ack.replay_size,
            }

    # --- asked by the control path ---------------------------------------------------------------
    def _alive(self, e: dict[str, Any]) -> bool:
        fresh = e["beat_at"] is not None and self.clock() - e["beat_at"] < STALE_S
        return bool(e["token"] and fresh)

    def alive(self, name: str) -> bool:
        """Its liveliness token is there and its heartbeat fresh."""
        with self._lock:
            return self._alive(self._peek(name))

    def token(self, name: str) -> bool:
        """Its liveliness token is there (gone within milliseconds when a process dies)."""
        with self._lock:
            return bool(self._peek(name)["token"])

    def pid(self, name: str) -> int | None:
        """The pid its last heartbeat named (a new one: the process was restarted)."""
        with self._lock:
            return self._peek(name)["pid"]

    def stats(self, name: str) -> dict[str, Any]:
        with self._lock:
            return dict(self._peek(name)["stats"])

    def missing(self) -> list[str]:
        """Required services not (yet) alive."""
        with self._lock:
            return [n for n in self.required if not self._alive(self._peek(n))]

    def mismatched(self) -> list[str]:
        """Required services whose run configuration differs from the supervisor's."""
        with self._lock:
            return [n for n in self.required if self._peek(n)["digest"] not in (None, self.digest)]

    def ready(self) -> bool:
        return not self.missing() and not self.mismatched()

    def learner(self, role: str) -> dict[str, Any]:
        """A learner's progress: its heartbeat's and its newest ack's, whichever is further."""
        with self._lock:
            beat = self._peek(service_name("learner", role))["stats"]
            ack = self._acks.get(role, {})
            if not beat and not ack:
                return {}
            return {
                "updates": max(int(beat.get("updates", 0)), ack.get("updates", 0)),
                "updates_per_s": float(beat.get("updates_per_s", 0.0)),
                "weights_version": max(
                    int(beat.get("weights_version", 0)), ack.get("weights_version", 0)
                ),
                "replay_size": max(int(beat.get("replay_size", 0)), ack.get("replay_size", 0)),
                "policy_lag_updates": float(beat.get("policy_lag_updates", 0.0)),
                "policy_lag_steps": float(beat.get("policy_lag_steps", 0.0)),
                "checkpoint_failures": int(beat.get("checkpoint_failures", 0)),
            }

    def total_updates(self) -> int:
        return sum(self.learner(role).get("updates", 0) for role in ROLES)

    def services(self) -> dict[str, dict[str, Any]]:
        """Every process heard of (and every required one), for the status view."""
        with self._lock:
            out = {}
            for name, e in sorted(self._services.items()):
                age = None if e["beat_at"] is None else self.clock() - e["beat_at"]
                down = e["down_since"]
                if not self._alive(e) and down is None:
                    down = e["beat_wall"]  # stuck or gone: since its last heartbeat
                out[name] = {
                    "alive": self._alive(e),
                    "liveliness": e["token"],
                    "heartbeat_age_s": age,
                    "pid": e["pid"],
                    "config_matches": e["digest"] in (None, "", self.digest),
                    "down_since": down,
                    "restarts": e["restarts"],
                }
            for name in self.required:
                out.setdefault(name, {"alive": False, "liveliness": False})
            return out

    def dropped(self) -> dict[str, int]:
        """Messages each process's decoders dropped (from their heartbeats)."""
        with self._lock:
            return {
                name: int(e["stats"]["dropped"])
                for name, e in self._services.items()
                if e["stats"].get("dropped")
            }


def pump(bus_queue: queue.Queue, peers: Peers, decoder: Decoder, stop: Any) -> None:
    """Heartbeats and liveliness changes → `peers` (off the control loop's thread)."""
    while not stop.is_set():
        try:
            tag, key, value = bus_queue.get(timeout=0.2)
        except queue.Empty:
            continue
        if tag == "alive":
            peers.on_alive(Keys.service_of(key), value)
        elif (msg := decoder(value, Heartbeat, source=key)) is not None:
            if msg.service != Keys.service_of(key):  # a heartbeat speaks for its own key only
                decoder.dropped["wrong_key"] += 1
                continue
            peers.on_heartbeat(msg)


def listen(bus: Any, keys: Keys, peers: Peers, decoder: Decoder, stop: Any) -> threading.Thread:
    """Subscribe to every heartbeat and liveliness token of the run; `pump` them into `peers`."""
    bus_queue: queue.Queue = queue.Queue()
    bus.subscribe(keys.heartbeats(), bus_queue, "beat")
    bus.watch_alive(keys.alive_all(), lambda key, alive: bus_queue.put(("alive", key, alive)))
    thread = threading.Thread(
        target=pump, args=(bus_queue, peers, decoder, stop), name="pump", daemon=True
    )
    thread.start()
    return thread
