"""`srrl up` — the whole system as separate processes (its flags and checks: up_options.py).

    srrl up --max-steps 300 --profile small --auto-ack     # all here, peers on loopback
    srrl up --side learner --listen tcp/0.0.0.0:7447      # GPU host: a router + the learners
    srrl up --side robot --connect tcp/gpu:7447 --auto-ack  # robot host: sim, actors, supervisor

Each child is its own command (`python -m services.learner --role forward …`: `ps` shows who is
who, and each can be started alone with the same flags), logs to OUT/logs/<name>.log, and gets
the run flags unchanged, so every process resolves the same configuration (the supervisor
compares their digests). On one machine the supervisor listens on a pinned loopback endpoint and
the others connect to it as peers (no router); across machines every process is a client of a
router (`--listen` starts one here, `--connect` names one elsewhere). Ctrl-C or SIGTERM stops the
children (supervisor first: it holds the robot) within 10 s, exit 0.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

from shared.runtime.net import fetch_json, free_port, page_url
from shared.storage import in_use
from shared.storage.run_folder import RunFolder
from shared.transport.keys import service_name

from .children import Children
from .network import add_network
from .up_options import add_arguments, checked, robots_of

log = logging.getLogger("srrl.up")

PROGRESS_S = 2.0
LEARNER_NICE = 10  # realtime beside the robot: learners yield the cores to the control path


def local_endpoint(endpoint: str) -> str:
    """tcp/0.0.0.0:7447 → tcp/127.0.0.1:7447: where processes on this host connect."""
    proto, _, address = endpoint.partition("/")
    host, _, port = address.rpartition(":")
    if host in ("0.0.0.0", "[::]", ""):
        host = "127.0.0.1"
    return f"{proto}/{host}:{port}"


def run_flags(args: argparse.Namespace, robot: str | None = None) -> list[str]:
    """The run configuration flags, passed unchanged to every child (`robot`: a fleet's
    robot-side child's own id)."""
    flags = ["--pacing", args.pacing, "--framework", args.framework, "--profile", args.profile]
    flags += ["--seed", str(args.seed), "--robot", robot or args.robot, "--prefix", args.prefix]
    for name in ("forward", "reset", "env"):
        if getattr(args, name):
            flags += [f"--{name}", getattr(args, name)]
    for pair in args.set:
        flags += ["--set", pair]
    for pair in args.env_set:
        flags += ["--env-set", pair]
    return [*flags, "--log-level", args.log_level]


def plan(args: argparse.Namespace, out: Path) -> list[tuple[str, list[str]]]:
    """(name, command) of every child, in start order; the router first, the supervisors last
    (a fleet: then its operator page)."""
    py, flags, children = [sys.executable, "-m"], run_flags(args), []
    with_reset = args.framework == "srrl"
    roles = ["forward", "reset"] if with_reset else ["forward"]
    tls = ["--tls", str(args.tls)] if args.tls else []
    robots = robots_of(args)
    fleet = len(robots) > 1
    if fleet and not (args.listen or args.connect):  # one machine: every process a client of a
        here = "tls/localhost" if args.tls else "tcp/127.0.0.1"  # router here (no supervisor
        args.listen = f"{here}:{free_port()}"  # is the hub: any one may be killed)
    if args.listen:
        children.append(("router", [*py, "shared.cli", "router", "--listen", args.listen, *tls]))
        bus = ["--mode", "client", "--connect", local_endpoint(args.listen)]
        hub = bus
    elif args.connect:
        bus = hub = ["--mode", "client", "--connect", args.connect]
    else:  # one machine: peers meshed through the supervisor's pinned loopback endpoint
        here = "tls/localhost" if args.tls else "tcp/127.0.0.1"  # TLS checks the name
        endpoint = f"{here}:{free_port()}"
        bus = ["--mode", "peer", "--connect", endpoint, "--listen", f"{here}:0"]
        hub = ["--mode", "peer", "--listen", endpoint]
    bus, hub = [*bus, *tls], [*hub, *tls]
    if args.side in ("all", "learner"):
        for role in roles:
            extra = ["--device", args.device] if args.device else []
            beside_robot = args.pacing == "realtime" and args.side == "all"
            threads = args.learner_threads
            if threads is None:  # realtime beside the robot: leave a core to the control path
                threads = 1 if beside_robot else 0
            extra += ["--threads", str(threads)]
            if beside_robot:  # and let the control path run first whenever it wakes
                extra += ["--nice", str(LEARNER_NICE)]
            extra += ["--out", str(out), "--checkpoint-dir", str(RunFolder(out).checkpoints)]
            extra += ["--checkpoint-every", str(args.checkpoint_every)]
            children.append(
                (
                    service_name("learner", role),
                    [*py, "services.learner", "--role", role, *bus, *flags, *extra],
                )
            )
    if args.side in ("all", "robot"):
        children += robot_side(args, out, robots, roles, bus, hub)
    return children


Child = tuple[str, list[str]]


def robot_side(args: argparse.Namespace, out: Path, robots: list[tuple[str, Path | None]],
               roles: list[str], bus: list[str], hub: list[str]) -> list[Child]:  # fmt: skip
    """The robots' drivers, the actors and the supervisors. A fleet: each robot its own driver,
    supervisor and run folder (OUT/robots/<id>), one actor per role for all of them (a policy
    server), and one operator page over their supervisors' APIs."""
    py, children, fleet = [sys.executable, "-m"], [], len(robots) > 1
    for robot, site in robots:
        flags, folder = run_flags(args, robot), RunFolder(out).robot(robot).root if fleet else out
        if args.robot_driver == "ros2":  # a real robot in the simulator's place
            driver = [*py, "services.ros2", *bus, *flags, "--site", str(site)]
            children.append((service_name("ros2", robot=robot), [*driver, "--out", str(folder)]))
        else:
            sim = [*py, "services.sim", *bus, *flags, "--out", str(folder)]
            children.append((service_name("sim", robot=robot), sim))
    for role in roles:
        actor = [*py, "services.actor", "--role", role, *bus, *run_flags(args)]
        children.append((service_name("actor", role, None if fleet else args.robot), actor))
        if fleet:
            actor.append("--fleet")
    pages = []
    for robot, _ in robots:
        flags, folder = run_flags(args, robot), RunFolder(out).robot(robot).root if fleet else out
        host, port = ("127.0.0.1", free_port()) if fleet else (args.http_host, args.http_port)
        sup = [*py, "services.supervisor", *hub, *flags, "--max-steps", str(args.max_steps)]
        sup += ["--out", str(folder), "--http-host", host, "--http-port", str(port)]
        sup += ["--auto-ack"] if args.auto_ack else []
        sup += ["--token-file", str(args.token_file)] if args.token_file else []
        sup += ["--fleet", ",".join(r for r, _ in robots)] if fleet else []
        children.append((service_name("supervisor", robot=robot), sup))
        pages += ["--robot-page", f"{robot}=http://{host}:{port}"]
    if fleet:
        page = [*py, "services.supervisor.fleet", "--http-host", args.http_host]
        page += ["--http-port", str(args.http_port), *pages, "--log-level", args.log_level]
        children.append(("operator", page))
    return children


def progress_line(status: dict[str, Any]) -> str:
    c = status.get("counters") or {}
    ret = c.get("forward_return_mean_last100")
    share = c.get("soft_reset_share_last100")
    parts = [f"step {status.get('steps', 0)}", f"mode {status.get('mode', '?')}"]
    parts.append(f"return {ret:.2f}" if ret is not None else "return -")
    parts.append(f"hard resets {status.get('hard_resets', 0)}")
    parts.append(f"soft share {share:.2f}" if share is not None else "soft share -")
    realtime = status.get("pacing") == "realtime"
    for role, s in status.get("learner", {}).items():
        lag = f" lag {s['policy_lag_steps']:.1f} steps" if realtime else ""
        parts.append(f"{role}: {s['updates_per_s']:.0f} upd/s v{s['weights_version']}{lag}")
    for role, s in status.get("actors", {}).items():
        parts.append(f"actor {role} v{s['weights_version']}")
    return " | ".join(parts)


def fleet_progress_line(status: dict[str, Any]) -> str:
    """A fleet's: each robot's steps, mode and hard resets, then the learners'."""
    parts = [f"{len(status['robots'])} robots, {status.get('steps', 0)} steps"]
    for robot, s in sorted(status["robots"].items()):
        pending = " WAITING FOR A PERSON" if s.get("pending_hard_resets") else ""
        mode = s.get("mode", "?")
        parts.append(f"{robot}: {s.get('steps', 0)} {mode} hr {s.get('hard_resets', 0)}{pending}")
    for role, s in status.get("learner", {}).items():
        parts.append(f"{role}: {s.get('updates_per_s', 0):.0f} upd/s v{s.get('weights_version')}")
    return " | ".join(parts)


def cmd_up(args: argparse.Namespace) -> int:
    try:
        out = checked(args)
        in_use.claim(out, args.side)  # held until this process ends
    except ValueError as err:  # ConfigError among them
        log.error("%s", err)
        return 2
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    children = Children(RunFolder(out).logs)
    url = page_url(args.http_host, args.http_port, "/api/status")
    code = 0
    try:
        planned = plan(args, out)
        for name, command in planned:
            children.start(name, command)
        supervisors = {n for n, _ in planned if n.startswith("supervisor")}
        fleet = len(supervisors) > 1
        if args.side != "learner":
            log.info("status: %s   (logs: %s)", url, RunFolder(out).logs)
        last = 0.0
        while not stop.wait(0.2):
            dead = children.dead()
            # A supervisor's exit 0 is its robot's run finished (a fleet goes on until every
            # robot's is); 2 refused its flags or its checkpoint: the run ends. Killed or
            # crashed, it is restarted and resumes its robot's run.
            refused = [d for d in dead if d[0] in supervisors and d[1] == 2]
            if refused:
                code = 2
                log.info("%s refused to go on (exit 2)", refused[0][0])
                children.say_why(refused[0][0])
                break
            for name, rc in dead:
                if name in supervisors and rc == 0 and finished(out, name, args.max_steps, fleet):
                    log.info("%s finished (exit 0)", name)
                    children.retire(name)
            if supervisors and supervisors <= children.retired:
                break  # (the learner side of two hosts has none: it runs until stopped)
            dead = [d for d in dead if d[0] not in children.retired]
            if not children.restart_or_give_up(dead, args.max_restarts):
                code = 1
                break
            if args.side != "learner" and time.monotonic() - last >= PROGRESS_S:
                last = time.monotonic()
                status = fetch_json(url)
                if status is not None and "robots" in status and len(status["robots"]) > 1:
                    log.info("%s", fleet_progress_line(status))
                elif status is not None:
                    log.info("%s", progress_line(status))
    finally:
        children.stop()
    log.info("all processes stopped; run folder: %s", out)
    return code


def finished(out: Path, supervisor: str, max_steps: int, fleet: bool) -> bool:
    """A supervisor's exit 0 is its robot's run done. A fleet's robot only when its summary
    says it executed every step (else someone stopped that supervisor alone: it is restarted
    and goes on, the others never wait for a robot that will not come back)."""
    if not fleet:
        return True
    return RunFolder(out).robot(supervisor.removeprefix("supervisor-")).ran_to(max_steps)


def add_up(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("up", help="start the whole system (sim, actors, learners, supervisor)")
    add_arguments(p)
    p.set_defaults(func=cmd_up)
    add_network(sub)
