"""The flags every service process shares (and `srrl up` passes on unchanged): the bus, the run
configuration, the log level; and the run they resolve to, through the configuration layer."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..config import RunRequest, RunSpec, run_spec
from ..srrl import ROLES
from ..transport.keys import check_name, service_name
from .net import endpoint_arg

PACINGS = ("lockstep", "realtime")


def name_arg(kind: str):
    """argparse type of a robot id or key prefix (transport/keys.py's rule)."""

    def parse(text: str) -> str:
        try:
            return check_name(kind, text)
        except ValueError as err:
            raise argparse.ArgumentTypeError(str(err)) from None

    return parse


def add_bus_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("bus (Zenoh)")
    g.add_argument("--robot", type=name_arg("robot id"), default="r0", help="robot id (r0)")
    g.add_argument("--prefix", type=name_arg("prefix"), default="srrl", help="key prefix (srrl)")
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
        type=endpoint_arg,
        metavar="ENDPOINT",
        help="endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    g.add_argument(
        "--connect",
        action="append",
        default=[],
        type=endpoint_arg,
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
        help="lockstep (default): reproduce the in-process trainer; realtime: 1/dt Hz",
    )
    g.add_argument("--framework", choices=("srrl", "external"), default="srrl")
    g.add_argument("--forward", default=None, help="forward agent (dredq; external: sac)")
    g.add_argument("--reset", default=None, help="reset agent: ebsac or lnt (ebsac)")
    g.add_argument("--profile", choices=("paper", "small"), default="paper", help="sizes (paper)")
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


def run_request(args: argparse.Namespace, steps: int | None = None) -> RunRequest:
    """The run flags (`add_run_args`) as the configuration layer's plain request."""
    return RunRequest(
        framework=args.framework,
        forward=args.forward,
        reset=args.reset,
        profile=args.profile,
        env=args.env,
        env_set=tuple(args.env_set),
        settings=tuple(args.set),
        seed=args.seed,
        steps=steps,
    )


def spec_of(args: argparse.Namespace, kind: str, steps: int | None = None) -> RunSpec:
    """The run a process of `kind` (sim, actor, learner, supervisor) serves, from its flags."""
    role = getattr(args, "role", None)
    # one for every robot: the learners, and a fleet's actors (`--fleet`, a flag; a supervisor's
    # --fleet is its fleet's order and it stays the supervisor of its own robot)
    fleet_wide = kind == "learner" or (kind == "actor" and getattr(args, "fleet", False) is True)
    name = service_name(kind, role, None if fleet_wide else args.robot)
    return run_spec(run_request(args, steps), args.pacing, name, role)
