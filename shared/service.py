"""What every service process shares: its command line, its run configuration, its session,
its heartbeat and its stop signal. Services stay thin; this is their common edge.

    args = service_parser("learner", "…", role=True).parse_args(argv)
    spec = resolve_run(args)                   # the same flags resolve the same run everywhere
    stop = install_stop()                      # SIGTERM / SIGINT set it
    with open_bus(args, spec.name) as bus:     # liveliness token declared; closed on every path
        beat = Beat(bus, keys, spec)           # call beat.tick(stats) from the main loop
"""

from __future__ import annotations

import argparse
import dataclasses
import faulthandler
import gc
import hashlib
import json
import logging
import os
import signal
import threading
import time
from pathlib import Path
from typing import Any

from .bus import Bus, session_config
from .keys import ROLES, Keys, check_name, service_name
from .wire import Heartbeat, encode

log = logging.getLogger("srrl")

PACINGS = ("lockstep", "realtime")
HEARTBEAT_S = 0.5
_NOT_DIGESTED = ("steps", "eval_every", "eval_episodes", "checkpoint_every", "log_every")


def _name(kind: str):
    def parse(text: str) -> str:
        try:
            return check_name(kind, text)
        except ValueError as err:
            raise argparse.ArgumentTypeError(str(err)) from None

    return parse


def add_bus_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("bus (Zenoh)")
    g.add_argument("--robot", type=_name("robot id"), default="r0", help="robot id (r0)")
    g.add_argument("--prefix", type=_name("prefix"), default="srrl", help="key prefix (srrl)")
    g.add_argument(
        "--mode",
        choices=("peer", "client"),
        default="peer",
        help="peer: on one machine, loopback; client: of a router (across machines)",
    )
    g.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    g.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to connect to: a peer or the router (repeatable)",
    )
    g.add_argument(
        "--tls",
        type=Path,
        default=None,
        metavar="DIR",
        help="mutual TLS with the certificates of `srrl certs DIR` (endpoints tls/HOST:PORT)",
    )


def add_run_args(p: argparse.ArgumentParser) -> None:
    """The run configuration: the same flags (and --set keys) as `srrl train --framework srrl`."""
    g = p.add_argument_group("run configuration (identical on every process of a run)")
    g.add_argument(
        "--pacing",
        choices=PACINGS,
        default="lockstep",
        help="lockstep: reproduce the in-process trainer; realtime: 1/dt Hz",
    )
    g.add_argument("--framework", choices=("srrl", "external"), default="srrl")
    g.add_argument("--forward", default=None, help="forward agent (dredq; external: sac)")
    g.add_argument("--reset", default=None, help="reset agent: ebsac or lnt (ebsac)")
    g.add_argument("--profile", choices=("paper", "small"), default="paper", help="sizes")
    g.add_argument("--seed", type=int, default=0, help="the run's seed (0)")
    g.add_argument("--env", default=None, help="gymnasium id (srrl/ChargingBay-v0)")
    g.add_argument("--env-set", action="append", default=[], metavar="KEY=VALUE")
    g.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="run fields or forward.<field> / reset.<field>, as srrl train",
    )


def service_parser(prog: str, description: str, role: bool = False) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description=description)
    if role:
        p.add_argument("--role", choices=ROLES, required=True, help="forward or reset")
    add_bus_args(p)
    add_run_args(p)
    p.add_argument("--log-level", default="INFO", help="DEBUG, INFO, WARNING (INFO)")
    return p


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """The resolved run: SRRLRunConfig, the agents' configs, and a digest the processes compare."""

    run: Any
    forward: Any
    reset: Any
    pacing: str
    digest: str
    name: str = ""

    def agent(self, role: str) -> Any:
        return self.forward if role == "forward" else self.reset


def resolve_run(args: argparse.Namespace, kind: str, steps: int | None = None) -> RunSpec:
    """The flags → a validated run (raises cli.UsageError with one clear line)."""
    from .cli import UsageError, _key_values
    from .cli_srrl import resolve_srrl
    from .srrl.run import config_dict

    ns = argparse.Namespace(
        resume=None,
        out="-",
        steps=steps or 1,
        agent=None,
        forward=args.forward,
        reset=args.reset,
        framework=args.framework,
        profile=args.profile,
        env=args.env,
        env_kwargs=None,
        env_set=args.env_set,
        seed=args.seed,
    )
    run, forward, reset, _, _ = resolve_srrl(ns, _key_values(args.set, "--set"))
    role = getattr(args, "role", None)
    if kind in ("actor", "learner") and role == "reset" and reset is None:
        raise UsageError("--framework external has no reset agent: start no reset actor/learner")
    data = config_dict(run, forward, reset)
    for key in _NOT_DIGESTED:
        data["run"].pop(key, None)
    for section in ("forward", "reset"):
        if data[section] is not None:
            data[section].pop("device", None)  # the learner may run on a GPU, the actor not
    data["pacing"] = args.pacing
    digest = hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]
    robot = None if kind == "learner" else args.robot
    name = service_name(kind, role, robot)
    return RunSpec(run, forward, reset, args.pacing, digest, name)


def setup_logging(level: str, name: str) -> None:
    """Logging with the process's name; SIGUSR1 dumps every thread's stack (a stuck process)."""
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    logging.basicConfig(
        level=getattr(logging, str(level).upper(), logging.INFO),
        format=f"%(asctime)s {name} %(levelname)s %(message)s",
        datefmt="%H:%M:%S",
    )


def quiet_gc() -> None:
    """For the processes on the robot's control path (sim, actors, supervisor): what start-up
    allocated is moved out of the collector's sight, and young collections run less often, so a
    full collection does not land in the middle of a control period."""
    gc.collect()
    gc.freeze()
    gc.set_threshold(20_000, 50, 100)
    if _gc_watch not in gc.callbacks:
        gc.callbacks.append(_gc_watch)


GC_SLOW_S = 0.02  # a collection longer than this is logged: it eats into a 50 ms control period
_gc_started = [0.0]


def _gc_watch(phase: str, info: dict[str, Any]) -> None:
    """Log each slow garbage collection (a stall the deadman would see) with its generation."""
    if phase == "start":
        _gc_started[0] = time.perf_counter()
        return
    took = time.perf_counter() - _gc_started[0]
    if took > GC_SLOW_S:
        log.warning(
            "slow garbage collection: %.0f ms (generation %d, %d collected)",
            took * 1e3,
            info.get("generation", -1),
            info.get("collected", 0),
        )


def install_stop() -> threading.Event:
    """SIGTERM and SIGINT set the returned event; the main loop checks it and exits cleanly."""
    stop = threading.Event()

    def on_signal(signum: int, _frame: Any) -> None:
        log.info("%s received: stopping", signal.Signals(signum).name)
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    return stop


def open_bus(args: argparse.Namespace, name: str, keys: Keys) -> Bus:
    """The process's session from its flags; its liveliness token says it is up."""
    from .tls import kind_of, link_config

    tls = None if args.tls is None else link_config(args.tls, kind_of(name))
    config = session_config(args.mode, args.listen, args.connect, tls)
    return Bus(name, config, alive_key=keys.alive(name))


class Beat:
    """The application heartbeat (liveliness misses a process that is alive but stuck): published
    from the main loop, so it stops when the loop stops turning."""

    def __init__(self, bus: Bus, keys: Keys, spec: RunSpec):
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
        self._seq += 1
        msg = Heartbeat(self._robot, self._seq, self._name, os.getpid(), self._digest, stats)
        self._pub.put(encode(msg))


def env_dims(run: Any) -> tuple[int, int, Any, Any]:
    """(obs_dim, act_dim, action map, env) of the run's env (made here: spaces, S*, stepping)."""
    from .rl.trainer import make_env, space_dims

    env = make_env(run.env_id, {**run.env_kwargs, "step_limit": None})
    obs_dim, act_dim, amap = space_dims(env)
    return obs_dim, act_dim, amap, env


def main_guard(run_main, name: str) -> int:
    """Exit status of a service's main: 2 for a usage/config error, 1 for a crash, 0 otherwise."""
    from .cli import UsageError

    try:
        return int(run_main() or 0)
    except (UsageError, ValueError) as err:
        logging.getLogger("srrl").error("%s: %s", name, err)
        return 2
