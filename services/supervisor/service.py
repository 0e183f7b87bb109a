"""The supervisor of one robot: runs SRRLMachine (through the shared SRRLLoop) and alone
commands the robot. Every command passes its gate: the role decides who is asked for an action,
the reset agent's score may abort a forward action (Eq. 8, with the noisy retry), and during a
hard reset nothing moves, whatever an actor sends (the machine is in HOLD: no action is asked
for, no step command is sent). It routes each executed transition, numbered and with the weights
version that acted, to its role's learner, writes the run folder (config.yaml, metrics.jsonl with
the in-process trainer's `episode` and `counters` lines, tb/, trajectories.json, summary.json)
and serves GET /api/status.
"""

from __future__ import annotations

import json
import logging
import os
import queue
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from shared.keys import Keys
from shared.rl import run_files as files
from shared.service import (
    Beat,
    env_dims,
    install_stop,
    main_guard,
    open_bus,
    quiet_gc,
    resolve_run,
    service_parser,
    setup_logging,
)
from shared.srrl.loop import SRRLLoop, run_seeds
from shared.srrl.run import StepLines, config_dict, write_trajectories
from shared.wire import Decoder, Heartbeat

from .api import HttpServer, make_app, status_of
from .backend import RemoteBackend, Stopped
from .control import Control
from .metrics import Metrics
from .operator import AUDIT_FILE, AuditLog, Operator, Tokens
from .status import StatusBoard

log = logging.getLogger("srrl.supervisor")
OUTBOX_DIR = "outbox"
DRAIN_S = 10.0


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
        "--wait-services",
        type=float,
        default=180.0,
        help="seconds to wait for every service at start (180)",
    )
    args = p.parse_args(argv)
    return main_guard(lambda: serve(args), "supervisor")


def required_services(robot: str, with_reset: bool) -> list[str]:
    names = [f"sim-{robot}", f"actor-forward-{robot}", "learner-forward"]
    return names + ([f"actor-reset-{robot}", "learner-reset"] if with_reset else [])


def pump(bus_queue: queue.Queue, board: StatusBoard, decoder: Decoder, stop: Any) -> None:
    """Heartbeats and liveliness changes → the board (off the control loop's thread)."""
    while not stop.is_set():
        try:
            tag, key, value = bus_queue.get(timeout=0.2)
        except queue.Empty:
            continue
        if tag == "alive":
            board.on_alive(key.rsplit("/", 1)[-1], value)
        elif (msg := decoder(value, Heartbeat, source=key)) is not None:
            if msg.service != Keys.service_of(key):  # a heartbeat speaks for its own key only
                decoder.dropped["wrong_key"] += 1
                continue
            board.on_heartbeat(msg)


def wait_ready(board: StatusBoard, stop: threading.Event, timeout: float) -> None:
    deadline, said = time.monotonic() + timeout, 0.0
    while not board.ready():
        if board.mismatched():
            raise ValueError(
                f"run configuration differs on {', '.join(board.mismatched())}: start every "
                "process with the same --profile/--seed/--set/--pacing flags"
            )
        if stop.is_set():
            raise Stopped()
        if time.monotonic() > deadline:
            raise RuntimeError(f"services not alive after {timeout:.0f} s: {board.missing()}")
        if time.monotonic() - said > 5.0:
            log.info("waiting for %s", ", ".join(board.missing()))
            said = time.monotonic()
        time.sleep(0.05)


def serve(args: Any) -> int:
    spec = resolve_run(args, "supervisor", steps=args.max_steps)
    setup_logging(args.log_level, spec.name)
    run, reset = spec.run, spec.reset
    out = Path(args.out)
    if (out / files.METRICS_FILE).exists():
        raise ValueError(f"{out} already holds a run: pick another --out")
    op = Operator(
        args.robot, Tokens.load(args.token_file), AuditLog(out / AUDIT_FILE), args.auto_ack
    )
    _, act_dim, _, env = env_dims(run)
    dt = float(env.unwrapped.cfg.dt) if hasattr(env.unwrapped, "cfg") else 0.05
    env.close()
    keys, stop = Keys(args.robot, args.prefix), install_stop()
    decoder, pump_decoder = Decoder(), Decoder()
    required = required_services(args.robot, reset is not None)
    board = StatusBoard(args.robot, spec.pacing, required, spec.digest, spec.name)
    prom = Metrics(lambda: status_of(board, op))
    http = HttpServer(make_app(board, op, prom), args.http_host, args.http_port)
    bus = open_bus(args, spec.name, keys)
    pump_stop = threading.Event()
    metrics, backend = None, None
    try:
        bus_queue: queue.Queue = queue.Queue()
        bus.subscribe(keys.heartbeats(), bus_queue, "beat")
        bus.watch_alive(keys.alive_all(), lambda key, alive: bus_queue.put(("alive", key, alive)))
        threading.Thread(
            target=pump, args=(bus_queue, board, pump_decoder, pump_stop), name="pump", daemon=True
        ).start()
        http.start()
        log.info("operator page: %s/  (status: %s/api/status)", http.url, http.url)
        beat = Beat(bus, keys, spec)
        backend = RemoteBackend(
            bus, keys, spec.pacing, dt, act_dim, stop, decoder, board, out / OUTBOX_DIR
        )
        ready_stop = threading.Event()
        threading.Thread(target=_beat_while, args=(beat, ready_stop), daemon=True).start()
        try:
            wait_ready(board, stop, args.wait_services)
        finally:
            ready_stop.set()
        lnt = reset is not None and reset.agent == "lnt"
        loop = SRRLLoop(run, act_dim, spec.forward.warmup_steps, lnt, backend)
        ebsac = reset is not None and reset.agent == "ebsac"
        first = backend.start_robot(run_seeds(run.seed)[0], reset.n_examples if ebsac else 0)
        if ebsac:
            backend.send_examples(first.examples)
        loop.start(np.array(first.obs), first.info)
        out.mkdir(parents=True, exist_ok=True)
        config = {**config_dict(run, spec.forward, reset), "services": _services_section(args)}
        (out / files.CONFIG_FILE).write_text(yaml.safe_dump(config, sort_keys=False))
        metrics = files.MetricsWriter(out)
        lines = StepLines(metrics, run, loop.machine.counters)
        log.info("running %d steps (%s pacing)", args.max_steps, spec.pacing)
        quiet_gc()
        control = Control(
            loop, backend, board, op, beat, lines, prom, (decoder, pump_decoder), stop
        )
        control.run(args.max_steps)
        if not stop.is_set() and spec.pacing == "lockstep":
            backend.settle()  # lockstep: the learners' last updates are done before the summary
        elif not stop.is_set():
            backend.hold()  # the run is over: the robot stops on purpose (no deadman)
            backend.delivery.drain(DRAIN_S)  # realtime: the learners hold the last transitions
        write_trajectories(out, loop)
        o = op.snapshot()
        summary = {
            "steps": loop.steps,
            "updates": board.total_updates(),
            "held_s": o["held_s"],
            "stopped_s": o["stopped_s"],
            **loop.machine.counters.snapshot(),
        }
        metrics.write("operator", loop.steps, held_s=o["held_s"], stopped_s=o["stopped_s"])
        (out / "summary.json").write_text(json.dumps(summary, indent=1))
        log.info(
            "done: %d steps, %d hard resets, %.1f s held for a human",
            loop.steps,
            loop.machine.counters.hard_resets,
            o["held_s"],
        )
    except Stopped:
        log.info("stopped before the run began")
    finally:
        if backend is not None:
            backend.hold_now()  # on every way out, a crash included: the robot stays put
            backend.delivery.close()
        if metrics is not None:
            metrics.close()
        pump_stop.set()
        http.stop()
        bus.close()
    return 0


def _beat_while(beat: Beat, done: threading.Event) -> None:
    while not done.wait(0.2):
        beat.tick({"phase": "waiting for services"})


def _services_section(args: Any) -> dict[str, Any]:
    return {
        "robot": args.robot,
        "pacing": args.pacing,
        "prefix": args.prefix,
        "auto_ack": args.auto_ack,
        "max_steps": args.max_steps,
    }
