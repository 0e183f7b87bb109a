"""`srrl up`'s flags and everything refused before a process starts (one line each, exit 2):
the sides and endpoints, a robot's site files, the run configuration, the operator tokens, the
HTTP port, the run folder."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from shared.runtime.flags import add_run_args, name_arg, run_request
from shared.runtime.net import endpoint_arg, http_port, port_arg
from shared.storage import in_use
from shared.storage.run_folder import RunFolder

_EVAL = (
    "srrl up does not evaluate during the run: evaluate it afterwards (srrl eval --run OUT), "
    "or train in one process (srrl train --framework srrl), which does"
)
NOT_IN_UP = {  # run fields only the in-process trainer reads: refused, never silently ignored
    "eval_every": _EVAL,
    "eval_episodes": _EVAL,
    "stop_at_return": _EVAL,
    "checkpoint_every": "srrl up's processes checkpoint by time: --checkpoint-every S",
}
MAX_ROBOTS = 32  # a learner's heartbeat holds 7 numbers per robot (≤ 256 in all)


def checked(args: argparse.Namespace) -> Path:
    """Everything that can be refused before a process starts (one line each, exit 2): the
    sides and endpoints, the run configuration, the operator tokens, the HTTP port, the run
    folder. Returns the run folder."""
    from shared.config import run_spec
    from shared.config.operators import operator_tokens
    from shared.runtime.service import env_dims

    if not 1 <= args.robots <= MAX_ROBOTS:
        raise ValueError(f"--robots {args.robots}: give 1 to {MAX_ROBOTS}")
    if args.robots > 1 and args.robot != "r0":
        raise ValueError("--robot names one robot; a fleet's (--robots N) are r0 … rN-1")
    with_site(args)
    if args.side != "all" and not (args.connect or args.listen):
        raise ValueError(
            f"--side {args.side} runs on two machines: give --listen ENDPOINT or --connect"
        )
    if args.connect and args.listen:
        raise ValueError("give --listen (start a router here) or --connect (use one), not both")
    if args.tls is not None and not Path(args.tls).is_dir():
        raise ValueError(f"--tls {args.tls}: no such folder (make one with `srrl certs DIR`)")
    from shared.config.settings import parse_pairs

    for key in sorted(set(parse_pairs(args.set)) & set(NOT_IN_UP)):
        raise ValueError(f"--set {key}: {NOT_IN_UP[key]}")
    if args.max_steps < 1:
        raise ValueError(f"--max-steps {args.max_steps}: give 1 or more")
    spec = run_spec(run_request(args, args.max_steps), args.pacing, "up")  # as every child's
    env_dims(spec.run)  # the env as the sim and every child make it: bad env flags end here
    if args.side != "learner":
        operator_tokens(args.token_file, args.auto_ack)
    # the page's host and port, checked as uvicorn will bind them (a learner side has no page)
    args.http_port = http_port(args.http_host, args.http_port, page=args.side != "learner")
    if args.resume and args.out is None:
        raise ValueError("--resume goes on with the run in --out DIR: give --out")
    out = args.out or Path("runs") / time.strftime(f"up-{args.side}-%Y%m%d-%H%M%S")
    in_use.check(out, args.side)  # (before "holds a run": a live run is not to be resumed)
    folder = RunFolder(out)
    if args.side == "learner":  # the learner host's folder: its learners' checkpoints
        held = any(folder.learner_checkpoint(r).exists() for r in ("forward", "reset"))
    else:  # metrics, not checkpoints: on one host the learner side's may come first
        held = any(f.metrics.exists() for f in [folder, *map(folder.robot, folder.robots())])
    if args.resume and not held:
        raise ValueError(f"--resume: {out} holds no run to go on with")
    if args.resume and args.side != "learner":
        resumable(folder, spec.digest, args)
    elif held and not args.resume:
        raise ValueError(
            f"{out} already holds a run: pick another --out, or go on with it: the same "
            "command with --resume (a larger --max-steps extends it)"
        )
    return out


def resumable(folder: RunFolder, digest: str, args: argparse.Namespace) -> None:
    """`srrl up --resume`: each robot's supervisor checkpoint is there, of this configuration
    (the same flags), and short of --max-steps (each process finds its own checkpoint)."""
    from shared.config.files import read_srrl_config
    from shared.config.run_spec import digest_of
    from shared.srrl.config import SRRLRunConfig

    robots = [r for r, _ in robots_of(args)]
    folders = [folder.robot(r) for r in robots] if len(robots) > 1 else [folder]
    for robot, f in zip(robots, folders, strict=True):
        if not f.supervisor_checkpoint(robot).exists():
            raise ValueError(
                f"--resume: no supervisor checkpoint of robot {robot} in {f.root} (a run of "
                f"another --robot/--robots, or one that stopped before its first checkpoint: "
                f"start it anew in another --out)"
            )
    try:
        run, forward, reset = read_srrl_config(folders[0].config)
        run = SRRLRunConfig(**run)
    except (OSError, ValueError) as err:  # (pydantic's ValidationError is a ValueError)
        raise ValueError(f"--resume: {folders[0].config}: {err}") from None
    if digest_of(run, forward, reset, args.pacing) != digest:
        raise ValueError(
            f"--resume: {folder.root} was started with other run flags (its config.yaml): pass "
            "the same --profile, --framework, --forward/--reset, --seed, --set, --env-set and "
            "--pacing as then"
        )
    if all(f.ran_to(args.max_steps) for f in folders):
        raise ValueError(
            f"--resume: {folder.root} already ran {args.max_steps} steps: pass a larger "
            "--max-steps to go on"
        )


def robots_of(args: argparse.Namespace) -> list[tuple[str, Path | None]]:
    """(id, site file) of every robot: one per site file (`--robot-driver ros2`), else
    `--robots N` simulated ones (r0 … rN-1), else the one `--robot`."""
    sites = getattr(args, "sites", None) or []
    if sites:
        return [(robot, path) for robot, path in sites]
    if args.robots > 1:
        return [(f"r{i}", None) for i in range(args.robots)]
    return [(args.robot, args.site[0] if args.site else None)]


def with_site(args: argparse.Namespace) -> None:
    """--robot-driver ros2 --site FILE: the site's env joins the run flags (every process, the
    learner host's too, resolves the same env), its robot id is the run's, and the pacing must
    be realtime (a real robot cannot wait for a learner)."""
    from shared.config.settings import parse_pairs
    from shared.config.site import load_site

    paths = args.site or []
    if args.robot_driver == "ros2" and not paths and args.side != "learner":
        raise ValueError("--robot-driver ros2 needs --site FILE (the robot's site file)")
    if not paths:
        return
    if len(paths) > MAX_ROBOTS:  # as --robots: the learner's heartbeat holds them all
        raise ValueError(f"--site: {len(paths)} site files; a fleet has 1 to {MAX_ROBOTS} robots")
    sites = [load_site(p) for p in paths]
    site = sites[0]
    if args.robot_driver == "ros2" and args.pacing != "realtime" and args.side != "learner":
        raise ValueError(
            "--robot-driver ros2: a real robot runs in realtime pacing: pass --pacing realtime "
            "(lockstep waits for the learners, and a robot cannot stop time)"
        )
    ids = [s.robot for s in sites]
    if len(set(ids)) < len(ids):
        raise ValueError(f"--site: two site files name the same robot ({', '.join(ids)})")
    other = [str(p) for p, s in zip(paths, sites, strict=True) if s.env_pairs() != site.env_pairs()]
    if other:
        raise ValueError(
            f"--site {', '.join(other)}: a fleet's robots learn one task, so their site files "
            f"must give the same corridor and bay as {paths[0]} (env and bay sections)"
        )
    if args.robots > 1:
        raise ValueError("--robots N with --site files: the site files name the fleet's robots")
    args.sites = list(zip(ids, paths, strict=True)) if len(sites) > 1 else []
    if args.robot != site.robot and len(sites) == 1:
        if args.robot != "r0":
            raise ValueError(f"--robot {args.robot} but the site file is robot {site.robot!r}")
        args.robot = site.robot
    both = set(parse_pairs(args.env_set, "--env-set")) & set(site.env_settings())
    if both:
        raise ValueError(f"--env-set {', '.join(sorted(both))}: the site file sets it (--site)")
    args.env_set = [*args.env_set, *site.env_pairs()]


def add_arguments(p: argparse.ArgumentParser) -> None:
    """`srrl up`'s flags (the run flags every child gets, then its own)."""
    add_run_args(p)
    p.add_argument("--max-steps", type=int, default=1_500_000, help="executed steps (1.5e6)")
    p.add_argument("--out", type=Path, default=None, help="run folder (runs/up-…)")
    p.add_argument(
        "--resume",
        action="store_true",
        help="go on with the stopped run in --out (the same flags; a larger --max-steps "
        "extends it): every process starts from its checkpoint there",
    )
    p.add_argument("--robot", type=name_arg("robot id"), default="r0", help="robot id (r0)")
    p.add_argument("--prefix", type=name_arg("prefix"), default="srrl", help="key prefix (srrl)")
    p.add_argument("--http-host", default="127.0.0.1", help="status API host (127.0.0.1)")
    p.add_argument(
        "--http-port", type=port_arg, default=8080, help="status API port (8080; 0: any)"
    )
    p.add_argument("--auto-ack", action="store_true", help="simulation: ack hard resets at once")
    p.add_argument(
        "--robot-driver",
        choices=("sim", "ros2"),
        default="sim",
        help="the robot: our simulator (sim) or a ROS 2 robot over Zenoh (ros2: needs --site)",
    )
    p.add_argument(
        "--site",
        type=Path,
        action="append",
        default=[],
        metavar="FILE",
        help="the robot's site file (docs/ros2.md); on the learner host too: its env. Once per "
        "robot: a fleet of real robots, ids from the site files",
    )
    p.add_argument(
        "--robots",
        type=int,
        default=1,
        metavar="N",
        help="a fleet of N simulated robots (r0 … rN-1, each its own sim, seed, supervisor and "
        "OUT/robots/<id>), one learner and one actor per role, one operator page (1)",
    )
    p.add_argument(
        "--token-file",
        type=Path,
        default=None,
        help="operator tokens (lines name:token); or env SRRL_OPERATOR_TOKEN",
    )
    p.add_argument(
        "--side",
        choices=("all", "robot", "learner"),
        default="all",
        help="all here, or the robot / learning side of a two-host setup",
    )
    p.add_argument(
        "--listen",
        default=None,
        type=endpoint_arg,
        metavar="ENDPOINT",
        help="start a router here on ENDPOINT (e.g. tcp/0.0.0.0:7447)",
    )
    p.add_argument(
        "--connect",
        default=None,
        type=endpoint_arg,
        metavar="ENDPOINT",
        help="the router to connect to (e.g. tcp/gpu-host:7447)",
    )
    p.add_argument("--device", default=None, help="the learners' device (their config: auto)")
    p.add_argument(
        "--tls",
        type=Path,
        default=None,
        metavar="DIR",
        help="mutual TLS (and the router's access control) with `srrl certs DIR`'s files",
    )
    p.add_argument(
        "--checkpoint-every",
        type=float,
        default=60.0,
        metavar="S",
        help="the learners checkpoint every S seconds and at exit into OUT/checkpoints (60)",
    )
    p.add_argument(
        "--max-restarts",
        type=int,
        default=10,
        metavar="N",
        help="a child that dies is restarted (backoff 1, 2, 4 … 30 s), at most N times (10)",
    )
    p.add_argument(
        "--learner-threads",
        type=int,
        default=None,
        metavar="N",
        help="torch threads per learner (0: torch's default; default 1 for realtime "
        "with --side all, where the robot's control path shares the cores)",
    )
