"""The ROS 2 robot's driver: `python -m services.ros2 --site FILE` (or `srrl-ros2`), in the
simulator's place. Toward the supervisor it is the robot-driver contract exactly as
services/sim (the same keys and messages, each seq executed at most once, the deadman, hold,
reset, a heartbeat with `cmd_seq`; it is `sim-<robot>` on the bus); toward the robot it speaks
ROS 2 through a second Zenoh session, a client of the robot's router (`ros2.connect`).

One loop, one inbox: the supervisor's commands and the robot's scan, pose (and bumper) samples.
Every control period (dt) the base gets a velocity command, always: the step's while the robot
may move, zero while the supervisor's command is late (the deadman), while a scan or the pose is
stale (`safety.stale_s`), while the robot is held, and until the supervisor's `start` (after any
restart). A step's command goes out when it comes; its observation is measured at the next tick
at least half a period later. On the way out (SIGTERM, Ctrl-C, an exception) a burst of zeros.
"""

from __future__ import annotations

import logging
import queue
import time
from pathlib import Path
from typing import Any

from shared.config.site import Site, load_site
from shared.runtime.driver import Pacer, refusal_level
from shared.runtime.latency import Latencies
from shared.runtime.process import quiet_gc
from shared.runtime.service import TRY_AGAIN, Service, make_run_env, run_service, service_parser
from shared.storage.run_folder import RunFolder, write_json_atomic
from shared.transport import ros2
from shared.transport.bus import Bus, session_config
from shared.transport.messages import Command
from shared.transport.ros2_types import Ros2Types

from .link import RosLink
from .motion import Drive, Reach
from .robot import ZERO, Ros2Robot, Sensors

log = logging.getLogger("srrl.ros2")

RATE_WINDOW_S = 2.0  # the scan and pose rates in the heartbeat: over this window
GRAPH_POLL_S = 1.0  # waiting for the robot's graph: asked again after this
GRAPH_WARN_S = 10.0  # … and a warning in the log this often
GRAPH_QUIET_S = 2.5  # … the first once it has waited this long


def main(argv: list[str] | None = None) -> int:
    p = service_parser("srrl-ros2", "A ROS 2 robot in the simulator's place (rmw_zenoh/ros2dds).")
    p.add_argument("--site", type=Path, required=True, help="the robot's site file (YAML)")
    p.add_argument(
        "--deadline-periods",
        type=float,
        default=2.0,
        help="deadman: no command within this many periods → zero command (2)",
    )
    p.add_argument("--out", type=Path, default=None, help="folder for sim-<robot>.json at exit")
    return run_service(p.parse_args(argv), "sim", serve)


def site_for(svc: Service) -> Site:
    """The site file, checked against the run: realtime, and the env the site describes."""
    site = load_site(svc.args.site)  # ConfigError (a ValueError): exit 2
    if svc.spec.pacing != "realtime":
        raise ValueError("a real robot runs in realtime pacing (--pacing realtime), not lockstep")
    if site.robot != svc.keys.robot:
        raise ValueError(f"the site is robot {site.robot!r}, the driver's --robot {svc.keys.robot}")
    run_env = svc.spec.run.env_kwargs
    wrong = {k: v for k, v in site.env_settings().items() if _differs(run_env.get(k), v)}
    if wrong:
        flags = " ".join(f"--env-set {p}" for p in site.env_pairs())
        raise ValueError(
            f"the run's env differs from the site's in {sorted(wrong)}: every process of the run "
            f"needs {flags} (srrl up --site adds them)"
        )
    return site


def _differs(a: Any, b: Any) -> bool:
    norm = lambda v: list(v) if isinstance(v, list | tuple) else v  # noqa: E731
    return norm(a) != norm(b)


class Rates:
    """Samples per second of each topic kind over the last window."""

    def __init__(self) -> None:
        self._at, self._counts, self.hz = 0.0, {}, {}

    def update(self, received: dict[str, int], now: float) -> dict[str, float]:
        if now - self._at >= RATE_WINDOW_S:
            span = now - self._at if self._at else 0.0
            self.hz = {k: round((n - self._counts.get(k, 0)) / span, 1) if span else 0.0
                       for k, n in received.items()}  # fmt: skip
            self._at, self._counts = now, dict(received)
        return self.hz


def serve(svc: Service) -> int:
    site = site_for(svc)
    spec, dt = svc.spec, svc.dims.dt
    env = make_run_env(spec.run).unwrapped
    env.reset(options={"bay_x": site.bay.bay_x})  # the world the measurements are judged in
    types = Ros2Types(site.ros2.distro)
    try:
        robot_bus = Bus(f"ros2-{svc.keys.robot}", session_config("client", [], [site.ros2.connect]))
    except Exception as err:  # zenoh's error: the robot's router is not there (yet)
        log.error("cannot reach the robot's router %s: %s", site.ros2.connect, err)
        return TRY_AGAIN  # srrl up restarts it (backoff)
    try:
        return drive(svc, site, env, types, robot_bus, dt)
    finally:
        robot_bus.close()
        env.close()


def wait_for_graph(svc: Service, link: RosLink) -> dict | None:
    """The robot's graph once it shows what the driver needs (`RosLink.missing`: the robot's
    subscription of cmd_vel, the pose's publisher), asked again every GRAPH_POLL_S, with a
    warning every GRAPH_WARN_S and the heartbeat going on meanwhile (`waiting_graph` 1 in its
    stats), so that a driver started before the robot's nodes waits for them instead of guessing
    where commands go. None if stopped while waiting."""
    warned_at, began = None, time.monotonic()
    while not svc.stop.is_set():
        graph = link.discover()
        missing = link.missing(graph)
        if not missing:
            if warned_at is not None:
                log.info("the robot's graph now shows %s's subscription", link.r.cmd_vel)
            return graph
        now = time.monotonic()
        quiet = now - began < GRAPH_QUIET_S  # (a healthy robot's tokens may come a poll late)
        if not quiet and (warned_at is None or now - warned_at >= GRAPH_WARN_S):
            warned_at = now
            log.warning(
                "waiting for the robot's graph to show %s (is its base driver up? `ros2 topic "
                "info -v %s` on the robot); nothing is sent to the robot until it does",
                " and ".join(missing), link.r.cmd_vel,
            )  # fmt: skip
        svc.beat.tick({"ros2": 1, "waiting_graph": 1, "steps": 0})
        svc.stop.wait(GRAPH_POLL_S)
    return None


def drive(svc: Service, site: Site, env: Any, types: Ros2Types, robot_bus: Bus, dt: float) -> int:
    args = svc.args
    link = RosLink(site, types, robot_bus, env.lidar)
    inbox: queue.Queue = queue.Queue()
    # The supervisor's commands first: the heartbeat while waiting for the graph says the driver
    # is up, and a supervisor that found nobody on the command key would give up on it; the
    # commands wait in the inbox, unanswered (it resends), until the robot's graph is there.
    svc.bus.subscribe(svc.keys.cmd(), inbox, tag="cmd", control=True)
    if site.ros2.backend == "rmw_zenoh":  # its graph followed while driving (`graph_changed`),
        # watched before it is read, so that no change between the two is missed
        robot_bus.watch_alive(ros2.graph_key(site.ros2.domain_id),
                              lambda key, alive: inbox.put(("graph", key, alive)))  # fmt: skip
    graph = wait_for_graph(svc, link)
    if graph is None:  # stopped while waiting: nothing was opened, nothing commanded
        return 0
    link.resolve_types(graph)
    link.open(inbox)
    pub = svc.bus.publisher(svc.keys.obs(), "control")
    sensors = Sensors.of(site)
    robot = Ros2Robot(svc.keys.robot, env, Drive(env.cfg, site), site.safety.stale_s,
                      site.safety.outage_s, Reach(env.cfg, site))  # fmt: skip
    pacer = Pacer(True, dt, args.deadline_periods * dt)
    latency, rates, ticks = Latencies(), Rates(), {"sent": 0, "zeros": 0}
    work = {k: Latencies() for k in ("scan", "pose", "tick", "tick_cpu", "scan_to_cmd")}  # ms
    observed_scan_at: float | None = None  # the scan in the newest step observation sent
    log.info(
        "robot %s over %s at %s: scan %s, pose %s (%s), cmd_vel %s (%s); %d topics seen",
        robot.robot, site.ros2.backend, site.ros2.connect, site.ros2.scan, site.ros2.pose,
        link.pose_type, site.ros2.cmd_vel, link.cmd_type, len(graph),
    )  # fmt: skip
    stats = lambda: {  # noqa: E731
        "steps": robot.steps,
        "cmd_seq": robot.last_seq,
        "deadman": robot.deadman,
        "dropped": svc.decoder.total,
        "ros2": 1,  # a ROS 2 robot's driver (the heartbeat's stats: numbers only)
        **{f"{k}_hz": hz for k, hz in rates.update(sensors.received, time.monotonic()).items()},
        "stale_now": int(robot.why_stale is not None),
        "epoch": robot.epoch,  # +1 at each outage or jump: the supervisor starts it again
        "stale_stops": robot.stale_stops,
        "pose_jumps": robot.jumps,
        "scan_misfits": robot.misfits,
        "refused": sum(sensors.refused.values()),
        "zero_commands": ticks["zeros"],
        "commands": ticks["sent"],
        **latency.stats_recent(),
    }

    def send(command: tuple[float, float, float]) -> None:
        link.send(*command)
        ticks["sent"] += 1
        ticks["zeros"] += command[:2] == ZERO[:2]  # standing (v, ω 0), as the base gets it

    def answer(reply: bytes | None, kind: str) -> None:
        nonlocal observed_scan_at
        if reply is None:
            return
        observed_scan_at = sensors.scan_at
        if not pub.matching:
            pub.wait_matching(2.0, svc.stop)
        pub.put(reply)
        pacer.answered(kind, time.monotonic())

    quiet_gc()
    next_tick, applied_at = time.monotonic(), None
    try:
        while not svc.stop.is_set():
            svc.beat.tick(stats)
            now = time.monotonic()
            if now < next_tick:
                try:
                    tag, key, raw, *_ = inbox.get(timeout=next_tick - now)
                except queue.Empty:
                    continue
                now = time.monotonic()
                if tag == "graph":
                    line = link.graph_changed(key, raw, sensors)
                    if line is not None:
                        log.warning("%s", line)
                    continue
                if tag != "cmd":
                    link.take(tag, raw, sensors, now)
                    if tag in work:
                        work[tag].add((time.monotonic() - now) * 1e3)  # decode, resample
                    # the first scan taken (it decoded): its blind rays, as the check says them
                    first = tag == "scan" and sensors.received["scan"] == 1
                    if first and (blind := link.blind_rays(raw)) is not None:
                        log.warning("%s", blind)
                    continue
                cmd = svc.decoder(raw, Command, source=key)
                if cmd is None:
                    continue
                if cmd.robot != robot.robot:
                    log.error("command for robot %r on robot %s's key: ignored", cmd.robot,
                              robot.robot)  # fmt: skip
                    continue
                if cmd.kind == "step" and pacer.driving_since is not None:
                    latency.add((now - pacer.driving_since) * 1e3)
                try:
                    reply = robot.handle(cmd, sensors, now)
                except ValueError as err:  # no reply: the supervisor resends, or holds
                    log.log(
                        refusal_level(err), "command %d (%s) refused: %s", cmd.seq, cmd.kind, err
                    )
                    continue
                if cmd.kind == "start" and reply is not None:
                    log.info("start (seq %d): the robot may move", cmd.seq)
                if robot.pending is not None:
                    applied_at = now
                    send(robot.command_now(sensors, now))  # at once, not at the next tick
                    if observed_scan_at is not None:  # the robot's scan → its command
                        work["scan_to_cmd"].add((time.monotonic() - observed_scan_at) * 1e3)
                answer(reply, cmd.kind)
                continue
            # --- a control tick ---------------------------------------------------------------
            began, began_cpu = time.monotonic(), time.thread_time()
            if robot.pending is not None and applied_at is not None and now - applied_at >= dt / 2:
                answer(robot.finish_step(sensors, now), "step")
            if pacer.missed(now) and robot.stop():  # (not counted while stale)
                log.warning("deadman: no command within %.0f ms (#%d): zero command",
                            pacer.deadline * 1e3, robot.deadman)  # fmt: skip
            send(robot.command_now(sensors, now))
            for level, line in robot.news:
                getattr(log, level)("%s", line)
            robot.news.clear()
            work["tick"].add((time.monotonic() - began) * 1e3)  # observation, encode, put
            work["tick_cpu"].add((time.thread_time() - began_cpu) * 1e3)  # its own CPU time
            next_tick += dt
            if next_tick < now:  # more than a period behind (a stall): a new grid
                next_tick = now + dt
        svc.beat.tick(stats, force=True)
    finally:
        for _ in range(site.safety.zero_burst):  # a base keeps its last command until its timeout
            send(ZERO)
            time.sleep(0.01)
        if args.out is not None:
            summary = {
                "driver": "ros2",
                "steps": robot.steps,
                "deadman": robot.deadman,
                "stale_stops": robot.stale_stops,
                "pose_jumps": robot.jumps,
                "scan_misfits": robot.misfits,
                "epoch": robot.epoch,
                "refused": dict(sensors.refused),
                "received": dict(sensors.received),
                "commands_sent": ticks["sent"],
                "zero_commands": ticks["zeros"],
                "commands_latency_ms": latency.stats(),
                **{f"{k}_ms": w.stats() for k, w in work.items()},
                "dropped": svc.decoder.total,
            }
            write_json_atomic(RunFolder(args.out).process_summary(svc.spec.name), summary,
                              indent=1)  # fmt: skip
    log.info("stopped after %d steps (%d deadman, %d staleness stops)", robot.steps,
             robot.deadman, robot.stale_stops)  # fmt: skip
    return 0
