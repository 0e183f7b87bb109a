"""The supervisor of one robot: `python -m services.supervisor` (or `srrl-supervisor`). This
module only wires; each concern has its own:

    peers.py        who is alive, what their heartbeats say (a pump thread feeds it)
    wiring.py       what the three links below share (bus, keys, peers, decoder, stop, pacing)
    robot_link.py   commands out, observations back (resent until answered; the operator's
                    gate and the period watchdog given at construction)
    actor_client.py action and early-abort score queries (NoReply: hold, never guess)
    learner_feed.py transitions to the learners through the outbox (settle, publish_due)
    backend.py      the SRRL loop's Backend over those three
    control.py      the loop gated by the operator: Stop, hard resets, holds while a process
                    is gone
    operator.py     hard resets waiting for a person, stop and resume, the audit log
    snapshot.py     the supervisor's checkpoint (a restart goes on from it)
    lifecycle.py    the run's start and end: waiting for every service, going on from a
                    checkpoint, holding the robot and writing the summary
    web/            the operator's page and the HTTP API

It writes the run folder (config.yaml, metrics.jsonl with the in-process trainer's `episode` and
`counters` lines, tb/, trajectories.json, summary.json) and serves GET /api/status.
"""

from __future__ import annotations

import argparse
import logging
import os
import threading
from pathlib import Path
from typing import Any

import numpy as np

from shared.config import files
from shared.config.operators import operator_tokens
from shared.runtime.process import quiet_gc
from shared.runtime.service import Service, run_service, service_parser
from shared.srrl.loop import SRRLLoop
from shared.srrl.wiring import robot_seeds
from shared.storage.audit import AuditLog
from shared.storage.metrics import MetricsWriter, StepLines
from shared.storage.run_folder import RunFolder
from shared.transport.messages import Decoder

from .actor_client import ActorClient
from .backend import RemoteBackend
from .control import Control
from .learner_feed import LearnerFeed
from .lifecycle import finish, load_snapshot, resume, wait_ready
from .operator import Operator
from .peers import Peers, listen, required_services
from .robot_link import RobotLink, Stopped
from .snapshot import Snapshots
from .turns import Turns
from .watchdog import PeriodWatch
from .web.app import HttpServer, make_app
from .web.metrics import Metrics
from .web.view import StatusBoard, status_of
from .wiring import Wiring

log = logging.getLogger("srrl.supervisor")


def main(argv: list[str] | None = None) -> int:
    p = service_parser("srrl-supervisor", "Runs the SRRL machine for one robot; gates commands.")
    p.add_argument("--max-steps", type=int, required=True, help="executed steps, then stop")
    p.add_argument("--out", type=Path, required=True, help="the run folder (must be new)")
    p.add_argument("--http-host", default="127.0.0.1", help="status API host (127.0.0.1)")
    p.add_argument("--http-port", type=int, default=8080, help="status API port (8080)")
    p.add_argument(
        "--auto-ack",
        action="store_true",
        default=os.environ.get("SRRL_AUTO_ACK", "").lower() in ("1", "true", "yes"),
        help="simulation: hard resets are acknowledged at once (or env SRRL_AUTO_ACK=1)",
    )
    p.add_argument(
        "--token-file",
        type=Path,
        default=None,
        help="operator tokens, lines name:token (or env SRRL_OPERATOR_TOKEN)",
    )
    p.add_argument(
        "--checkpoint-every",
        type=int,
        default=100,
        help="executed steps between the supervisor's checkpoints (100); 0: only at hard "
        "resets and at the end. A supervisor started on a run folder that has one resumes it",
    )
    p.add_argument(
        "--fleet",
        type=_robot_list,
        default=None,
        metavar="R0,R1,…",
        help="this robot is one of a fleet (`srrl up --robots N`), in this order: its own env "
        "and loop seeds (the first robot's are the run's), the fleet's actors (`actor-<role>`, "
        "one for every robot), and in lockstep the robots' round-robin",
    )
    p.add_argument(
        "--wait-services",
        type=float,
        default=180.0,
        help="seconds to wait for every service at start (180)",
    )
    args = p.parse_args(argv)
    return run_service(args, "supervisor", serve, steps=args.max_steps)


def sibling_done(folder: RunFolder, max_steps: int) -> Any:
    """Whether another robot of this fleet finished its run: its summary in RUN/robots/<id>/
    says every step was executed (`srrl up`'s layout; elsewhere: never known)."""
    robots = folder.root.parent
    return lambda robot: robots.name == "robots" and RunFolder(robots / robot).ran_to(max_steps)


def _robot_list(text: str) -> list[str]:
    from shared.transport.keys import check_name

    try:
        robots = [check_name("robot id", r) for r in text.split(",")]
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None
    if len(set(robots)) < len(robots):
        raise argparse.ArgumentTypeError(f"a robot twice in {text}")
    return robots


def serve(svc: Service) -> int:
    args, spec, keys, stop = svc.args, svc.spec, svc.keys, svc.stop
    run, reset, folder = spec.run, spec.reset, RunFolder(args.out)
    lockstep, dt = spec.pacing == "lockstep", svc.dims.dt
    state = load_snapshot(folder, keys.robot, spec.digest)
    tokens = operator_tokens(args.token_file, args.auto_ack)
    op = Operator(keys.robot, AuditLog(folder.audit), args.auto_ack)
    if state is not None:
        n = op.restore()
        pending = ", ".join(h["id"] for h in op.pending()) or "none"
        log.info(
            "resuming %s from its checkpoint at step %d (%d audit entries, pending hard "
            "resets: %s)",
            *(folder.root, state["steps"], n, pending),
        )
    pump_decoder = Decoder()
    fleet = args.fleet is not None
    if fleet and keys.robot not in args.fleet:
        raise ValueError(f"--robot {keys.robot} is not in --fleet {','.join(args.fleet)}")
    index = args.fleet.index(keys.robot) if fleet else 0
    peers = Peers(required_services(keys.robot, reset is not None, fleet), spec.digest)
    board = StatusBoard(keys.robot, spec.pacing, peers, spec.name, fleet, svc.dims.env)
    board.update_loop(max_steps=args.max_steps)
    if state is not None:
        board.resuming(state["steps"], state["machine"]["counters"])
    prom = Metrics(lambda: status_of(board, op))
    http = HttpServer(make_app(board, op, tokens, prom), args.http_host, args.http_port)
    pump_stop = threading.Event()
    listen(svc.bus, keys, peers, pump_decoder, pump_stop)
    watch = PeriodWatch(1.6 * dt) if not lockstep else None  # 80 % of the robot's deadline
    wiring = Wiring(svc.bus, keys, peers, svc.decoder, stop, lockstep, fleet)
    # the gate of every step command: not while stopped, nor while a hard reset is pending
    robot = RobotLink(wiring, dt, lambda: op.stopped is None and not op.pending(), watch)
    actors = ActorClient(wiring, dt, svc.dims.act_dim)
    feed = LearnerFeed(wiring, folder.outbox)
    backend = RemoteBackend(robot, actors, feed, lockstep)
    snaps, metrics = Snapshots(folder.root, keys.robot), None
    try:
        http.start()
        log.info("operator page: %s/  (status: %s/api/status)", http.url, http.url)
        wait_ready(peers, svc.beat, stop, args.wait_services)
        lnt, ebsac = (reset is not None and reset.agent == name for name in ("lnt", "ebsac"))
        warmup = spec.forward.warmup_steps
        loop = SRRLLoop(run, svc.dims.act_dim, warmup, lnt, backend, index)
        if state is None:
            seed = robot_seeds(run.seed, index)[0]  # the robot's own env (a fleet's: its own)
            first = robot.start(seed, reset.n_examples if ebsac else 0)
            examples = first.examples
            if ebsac:
                feed.send_examples(examples)
            loop.start(np.array(first.obs), first.info)
            folder.root.mkdir(parents=True, exist_ok=True)
            config = files.srrl_config_dict(run, spec.forward, reset)
            files.write_config(folder.root, {**config, "services": _services_section(args)})
            metrics = MetricsWriter(folder.root)
        else:
            examples = state["examples"]
            held = resume(backend, loop, state, peers, stop, examples if ebsac else None)
            metrics = MetricsWriter(folder.root, state["steps"], 0, state["metrics_offset"])
        extra = lambda: {  # noqa: E731
            "digest": spec.digest,
            "metrics_offset": metrics.offset(),
            "examples": examples,
        }
        snaps.bind(loop, backend, extra, args.checkpoint_every)
        log.info("running %d steps (%s pacing)", args.max_steps, spec.pacing)
        quiet_gc()
        lines = StepLines(metrics, run, loop.machine.counters)
        turns = None
        if fleet and lockstep and len(args.fleet) > 1:  # reproducible: a fixed round-robin
            turns = Turns(
                wiring, args.fleet, feed, args.max_steps, sibling_done(folder, args.max_steps)
            )
        control = Control(
            loop, backend, peers, board, op, svc.beat, lines, prom, (svc.decoder, pump_decoder),
            stop, snaps, turns,
        )  # fmt: skip
        if state is not None:
            control.resume_from(held)
        control.run(args.max_steps)
        if not stop.is_set():
            board.update_loop(mode="finished")  # a fleet's page shows the robot done, not gone
        finish(folder, loop, backend, peers, op, metrics, snaps, stop)
    except Stopped:
        log.info("stopped before the run began")
    finally:
        robot.hold_now()  # on every way out, a crash included: the robot stays put
        feed.close()
        if watch is not None:
            watch.close()
        snaps.close()
        if metrics is not None:
            metrics.close()
        pump_stop.set()
        http.stop()
    return 0


def _services_section(args: Any) -> dict[str, Any]:
    return {
        "robot": args.robot,
        "pacing": args.pacing,
        "prefix": args.prefix,
        "auto_ack": args.auto_ack,
        "max_steps": args.max_steps,
        "fleet": args.fleet,
    }
