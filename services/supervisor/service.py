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

from shared import checkpoint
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
from .snapshot import Snapshots, restore, snapshot_path
from .status import StatusBoard
from .watchdog import PeriodWatch

log = logging.getLogger("srrl.supervisor")
OUTBOX_DIR = "outbox"
DRAIN_S = 10.0
STOP_DRAIN_S = 2.0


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
    state = load_snapshot(out, args.robot, spec.digest)
    op = Operator(
        args.robot, Tokens.load(args.token_file), AuditLog(out / AUDIT_FILE), args.auto_ack
    )
    if state is not None:
        n = op.restore()
        log.info(
            "resuming %s from its checkpoint at step %d (%d audit entries, pending hard resets: "
            "%s)",
            out,
            state["steps"],
            n,
            ", ".join(h["id"] for h in op.pending()) or "none",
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
    snaps = Snapshots(out, args.robot)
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
        if spec.pacing == "realtime":  # 80 % of the robot's deadline (2 periods by default)
            backend.watch = PeriodWatch(1.6 * dt)
        ready_stop = threading.Event()
        threading.Thread(target=_beat_while, args=(beat, ready_stop), daemon=True).start()
        try:
            wait_ready(board, stop, args.wait_services)
        finally:
            ready_stop.set()
        lnt = reset is not None and reset.agent == "lnt"
        loop = SRRLLoop(run, act_dim, spec.forward.warmup_steps, lnt, backend)
        ebsac = reset is not None and reset.agent == "ebsac"
        if state is None:
            first = backend.start_robot(run_seeds(run.seed)[0], reset.n_examples if ebsac else 0)
            examples = first.examples
            if ebsac:
                backend.send_examples(examples)
            loop.start(np.array(first.obs), first.info)
            out.mkdir(parents=True, exist_ok=True)
            config = {**config_dict(run, spec.forward, reset), "services": _services_section(args)}
            (out / files.CONFIG_FILE).write_text(yaml.safe_dump(config, sort_keys=False))
            metrics = files.MetricsWriter(out)
        else:
            examples = state["examples"]
            held = resume(backend, loop, state, board, stop, examples if ebsac else None)
            metrics = files.MetricsWriter(out, state["steps"], 0, state["metrics_offset"])
        lines = StepLines(metrics, run, loop.machine.counters)
        extra = lambda: {  # noqa: E731
            "digest": spec.digest,
            "metrics_offset": metrics.offset(),
            "examples": examples,
        }
        snaps.bind(loop, backend, extra, args.checkpoint_every)
        log.info("running %d steps (%s pacing)", args.max_steps, spec.pacing)
        quiet_gc()
        control = Control(
            loop, backend, board, op, beat, lines, prom, (decoder, pump_decoder), stop, snaps
        )
        if state is not None:
            control.resume_from(held)
        control.run(args.max_steps)
        if spec.pacing == "realtime" and stop.is_set():  # the robot stops on purpose first
            backend.hold_now()  # (held, no deadman runs while the state is written)
        elif spec.pacing == "realtime":
            backend.hold()
        snaps.now()  # the end, or a SIGTERM: a restart goes on from exactly here
        if not stop.is_set() and spec.pacing == "lockstep":
            backend.settle()  # lockstep: the learners' last updates are done before the summary
        elif not stop.is_set():
            backend.delivery.drain(DRAIN_S)  # realtime: the learners hold the last transitions
        elif spec.pacing == "realtime":  # stopped mid-run: the same, briefly (`srrl up` gives
            # the supervisor 4 s before it stops the learners)
            backend.delivery.drain(STOP_DRAIN_S, stopping=True)
        write_trajectories(out, loop)
        o = op.snapshot()
        robot_steps = backend.delivery.executed_steps()
        summary = {
            "steps": loop.steps,
            # Executed by the robot, per the outbox; more than `steps` when the supervisor was
            # killed: the steps since its last checkpoint reached the learners but not the
            # counters (snapshot.py).
            "robot_steps": robot_steps,
            "uncounted_steps": robot_steps - loop.steps,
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
            if backend.watch is not None:
                backend.watch.close()
        snaps.close()
        if metrics is not None:
            metrics.close()
        pump_stop.set()
        http.stop()
        bus.close()
    return 0


def load_snapshot(out: Path, robot: str, digest: str) -> dict[str, Any] | None:
    """The run folder's supervisor checkpoint (None: a new run); refused when it does not fit."""
    path = snapshot_path(out, robot)
    if not path.exists():
        if (out / files.METRICS_FILE).exists():
            raise ValueError(
                f"{out} already holds a run but no supervisor checkpoint ({path}): pick another "
                "--out"
            )
        return None
    state = checkpoint.load(path, "supervisor")  # CheckpointError (a ValueError): exit 2
    if state.get("digest") != digest:
        raise ValueError(
            f"{path} belongs to a run of another configuration: start the supervisor with that "
            "run's flags, or pick another --out"
        )
    return state


def resume(backend: RemoteBackend, loop: SRRLLoop, state: dict, board: StatusBoard, stop: Any,
           examples: Any) -> Any:  # fmt: skip
    """Go on from a checkpoint: number commands after the robot's last one (its heartbeat says
    which), restore the loop, send S* again (a learner that holds it ignores it), and ask the
    robot where it is now — a sim restarted meanwhile is started again."""
    sim = f"sim-{board.robot}"
    while "cmd_seq" not in board.stats(sim):
        if stop.wait(0.1):
            raise Stopped()
    backend.load_state_dict(state["backend"], int(board.stats(sim)["cmd_seq"]))
    restore(loop, state)
    later = backend.delivery.executed_steps() - loop.steps
    if later:
        log.warning(
            "%d steps executed after the checkpoint are in the outbox (the learners get them) "
            "but not in the counters: summary.json's uncounted_steps",
            later,
        )
    if examples is not None:
        backend.send_examples(examples)
    return backend.restart_robot() if backend.robot_restarted() else backend.hold()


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
