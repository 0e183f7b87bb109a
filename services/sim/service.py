"""The simulated robot's service: `python -m services.sim` (or `srrl-sim`), the env of one robot,
stepped only by the supervisor's commands.

Subscribes `srrl/<robot>/cmd`, answers every command with one Observation on `srrl/<robot>/obs`
(seq = the command's). A command already executed is not executed again: its Observation is
sent again (the supervisor resends after a timeout). In `realtime` pacing a step is applied on
the next control tick (every dt) and the deadman stops the robot when no command came within
`--deadline-periods` control periods: on this simulator "stopped" means the simulation does not
advance (a real robot's driver brakes to a halt); each miss is counted and logged. The contract a
real robot's driver must meet: docs/robot-driver.md. The command handling and the pacing are
robot.py's and shared/runtime/driver.py's (no bus, no clock).
"""

from __future__ import annotations

import logging
import queue
import time
from pathlib import Path

from shared.runtime.driver import Pacer, refusal_level
from shared.runtime.latency import Latencies
from shared.runtime.process import quiet_gc
from shared.runtime.service import Service, make_run_env, run_service, service_parser
from shared.storage.run_folder import RunFolder, write_json_atomic
from shared.transport.messages import Command

from .robot import SimRobot

log = logging.getLogger("srrl.sim")


def main(argv: list[str] | None = None) -> int:
    p = service_parser("srrl-sim", "One robot's simulator: steps only on supervisor commands.")
    p.add_argument(
        "--deadline-periods",
        type=float,
        default=2.0,
        help="realtime deadman: no command within this many periods → stop (2)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="folder for sim-<robot>.json at exit (steps, deadman, latency)",
    )
    return run_service(p.parse_args(argv), "sim", serve)


def serve(svc: Service) -> int:
    args, spec, decoder = svc.args, svc.spec, svc.decoder
    dt = svc.dims.dt
    env = make_run_env(spec.run)
    robot = SimRobot(svc.keys.robot, env, svc.dims.amap)
    pacer = Pacer(spec.pacing == "realtime", dt, args.deadline_periods * dt)
    latency = Latencies()  # ms from an Observation to the next step command, at the robot
    inbox = svc.bus.subscribe(svc.keys.cmd(), control=True)
    pub = svc.bus.publisher(svc.keys.obs(), "control")
    log.info("robot %s ready (%s pacing, dt %.3f s)", robot.robot, spec.pacing, dt)
    quiet_gc()
    stats = lambda: {  # noqa: E731
        "steps": robot.steps,
        "cmd_seq": robot.last_seq,  # a restarted supervisor numbers on from here
        "deadman": robot.deadman,
        "dropped": decoder.total,
        **latency.stats_recent(),
    }
    try:
        while not svc.stop.is_set():
            svc.beat.tick(stats)
            try:
                _, key, raw = inbox.get(timeout=pacer.wait_s(time.monotonic()))
            except queue.Empty:
                if pacer.missed(time.monotonic()):  # zero command: the robot stops
                    robot.deadman += 1
                    log.warning(
                        "deadman: no command within %.0f ms (#%d)",
                        pacer.deadline * 1e3,
                        robot.deadman,
                    )
                continue
            cmd = decoder(raw, Command, source=key)
            if cmd is None:
                continue
            if cmd.robot != robot.robot:
                log.error("command for robot %r on robot %s's key: ignored", cmd.robot, robot.robot)
                continue
            now = time.monotonic()
            if cmd.kind == "step" and pacer.driving_since is not None:
                latency.add((now - pacer.driving_since) * 1e3)  # obs out → command in
            wait = pacer.due_in(cmd.kind, now)
            if wait > 0:
                time.sleep(wait)
            try:
                reply = robot.handle(cmd)
            except (ValueError, RuntimeError) as err:  # no reply: the supervisor resends
                log.log(refusal_level(err), "command %d (%s) refused: %s", cmd.seq, cmd.kind, err)
                continue
            if not pub.matching:
                pub.wait_matching(2.0, svc.stop)
            pub.put(reply)
            pacer.answered(cmd.kind, time.monotonic())
        svc.beat.tick(stats, force=True)
    finally:
        env.close()
        if args.out is not None:
            summary = {
                "steps": robot.steps,
                "deadman": robot.deadman,
                "pacing": spec.pacing,
                "commands_latency_ms": latency.stats(),
                "dropped": decoder.total,
            }
            write_json_atomic(RunFolder(args.out).process_summary(spec.name), summary, indent=1)
    log.info("stopped after %d steps (%d deadman stops)", robot.steps, robot.deadman)
    return 0
