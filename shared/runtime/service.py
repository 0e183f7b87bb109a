"""The one skeleton of every service process: its flags, its run, its env's dimensions, its
session, its heartbeat, its stop signal and its exit status. Each service's `main` is a few
lines and its `serve` holds only what is its own:

    def main(argv=None) -> int:
        p = service_parser("srrl-actor", "Policy server of one role.", role=True)
        p.add_argument("--threads", type=int, default=1, help="torch threads (1)")
        return run_service(p.parse_args(argv), "actor", serve)

    def serve(svc: Service) -> int:   # the session is open; it is closed on every way out
        ... svc.spec, svc.keys, svc.bus, svc.decoder, svc.stop, svc.beat.tick(stats) ...

Exit status: 2 for a configuration or checkpoint error (one line; `srrl up` does not restart
it), 1 for a crash (the traceback goes to the log), 0 otherwise.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import time
from collections.abc import Callable
from typing import Any

from ..config import RunSpec
from ..rl.envs import SRRL_STEP_LIMIT, ActionMap, make_env, space_dims
from ..transport.bus import Bus, session_config
from ..transport.keys import Keys
from ..transport.messages import Decoder, Heartbeat, encode
from .flags import service_parser, spec_of
from .process import TRY_AGAIN, install_stop, setup_logging

__all__ = [
    "TRY_AGAIN",
    "Beat",
    "EnvDims",
    "Service",
    "make_run_env",
    "run_service",
    "service_parser",
]

log = logging.getLogger("srrl")

HEARTBEAT_S = 0.5


# --- the process --------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class EnvDims:
    """What a service needs to know of the run's env without stepping it."""

    obs_dim: int
    act_dim: int
    amap: ActionMap
    dt: float  # the control period (1/rate); 0.05 s for envs that do not say
    env: Any = None  # the env's configuration (the charging bay's EnvConfig), if it has one


def env_dims(run: Any) -> EnvDims:
    env = make_run_env(run)
    try:
        obs_dim, act_dim, amap = space_dims(env)
        cfg = getattr(env.unwrapped, "cfg", None)
        dt = float(cfg.dt) if cfg is not None else 0.05
        return EnvDims(obs_dim, act_dim, amap, dt, cfg)
    finally:
        env.close()


def make_run_env(run: Any):
    """The run's env as the services step it: the SRRL machine counts phases, the env must not
    truncate on its own."""
    return make_env(run.env_id, {**run.env_kwargs, "step_limit": None}, SRRL_STEP_LIMIT)


@dataclasses.dataclass
class Service:
    """Everything the skeleton set up for a service's `serve`."""

    args: argparse.Namespace
    spec: RunSpec
    dims: EnvDims
    keys: Keys
    bus: Bus
    decoder: Decoder  # counts what it drops (`decoder.total` goes into the heartbeat)
    stop: Any  # threading.Event: SIGTERM / SIGINT
    beat: Beat


def run_service(
    args: argparse.Namespace,
    kind: str,
    serve: Callable[[Service], int | None],
    steps: int | None = None,
    before_bus: Callable[[RunSpec], None] | None = None,
) -> int:
    """Resolve the run, set up logging, the stop signal and the session, run `serve`, and close
    the session on every way out. `before_bus(spec)` runs first (process settings: threads,
    nice). Returns the exit status."""
    try:
        spec = spec_of(args, kind, steps)
    except ValueError as err:
        setup_logging(args.log_level, kind)
        log.error("%s: %s", kind, err)
        return 2
    setup_logging(args.log_level, spec.name)
    try:
        if before_bus is not None:
            before_bus(spec)
        dims = env_dims(spec.run)
        keys, stop = Keys(args.robot, args.prefix), install_stop()
        bus = open_bus(args, spec.name)
    except ValueError as err:  # the env's spaces, an endpoint, the certificates
        log.error("%s: %s", spec.name, err)
        return 2
    except ConnectionError as err:  # the router is not up (yet): a restart may find it
        log.error("%s (srrl up starts it again)", err)
        return TRY_AGAIN
    try:
        svc = Service(args, spec, dims, keys, bus, Decoder(), stop, Beat(bus, keys, spec))
        return int(serve(svc) or 0)
    except ValueError as err:  # a checkpoint or configuration it refuses: one line
        log.error("%s: %s", spec.name, err)
        return 2
    finally:
        bus.close()


def open_bus(args: argparse.Namespace, name: str) -> Bus:
    """The process's session from its flags (its liveliness token comes with its first
    heartbeat: `Beat`)."""
    from ..transport.tls import kind_of, link_config

    tls = None if args.tls is None else link_config(args.tls, kind_of(name))
    return Bus(name, session_config(args.mode, args.listen, args.connect, tls))


class Beat:
    """The application heartbeat (liveliness misses a process that is alive but stuck): published
    from the main loop, so it stops when the loop stops turning. The first one also declares the
    process's liveliness token: a process counts as up once its loop turns, not while it still
    builds its agent or reads its checkpoint (its queries would go unanswered)."""

    def __init__(self, bus: Bus, keys: Keys, spec: RunSpec):
        self._bus, self._alive_key = bus, keys.alive(spec.name)
        self._pub = bus.publisher(keys.heartbeat(spec.name), "heartbeat")
        self._robot, self._name, self._digest = keys.robot, spec.name, spec.digest
        self._seq, self._last = 0, 0.0

    def tick(self, stats: dict[str, Any] | Any, force: bool = False) -> None:
        """Publish if one is due; `stats` may be a function, called only then (cheap loops)."""
        now = time.monotonic()
        if not force and now - self._last < HEARTBEAT_S:
            return
        self._last = now
        stats = stats() if callable(stats) else stats
        if self._seq == 0:
            self._bus.declare_alive(self._alive_key)
        self._seq += 1
        msg = Heartbeat(
            robot=self._robot,
            seq=self._seq,
            service=self._name,
            pid=os.getpid(),
            config_digest=self._digest,
            stats=stats,
        )
        self._pub.put(encode(msg))
