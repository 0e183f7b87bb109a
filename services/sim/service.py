"""The simulated robot: the env of one robot, stepped only by the supervisor's commands.

Subscribes `srrl/<robot>/cmd`, answers every command with one Observation on `srrl/<robot>/obs`
(seq = the command's). A command already executed is not executed again: its Observation is
sent again (the supervisor resends after a timeout). In `realtime` pacing a step is applied on
the next control tick (every dt) and the deadman stops the robot when no command came within
`--deadline-periods` control periods: on this simulator "stopped" means the simulation does not
advance (a real robot's driver brakes to a halt); each miss is counted and logged. The contract a
real robot's driver must meet: docs/robot-driver.md.
"""

from __future__ import annotations

import json
import logging
import queue
import time
from pathlib import Path
from typing import Any

import numpy as np

from shared.keys import Keys
from shared.latency import Latencies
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
from shared.wire import Command, Decoder, Observation, encode

log = logging.getLogger("srrl.sim")

INFO_KEYS = (
    "collision",
    "out_of_bounds",
    "in_reset_set",
    "cost",
    "pose",
    "target_pose",
    "bay_x",
    "v",
    "beta",
    "delta_x",
    "delta_y",
    "delta_theta",
    "delta_v",
)


def wire_info(info: dict[str, Any]) -> dict[str, Any]:
    """The env's info as plain values (bools, floats, lists of floats) for the Observation."""
    out: dict[str, Any] = {}
    for key in INFO_KEYS:
        if key not in info:
            continue
        value = info[key]
        if isinstance(value, bool | np.bool_):
            out[key] = bool(value)
        elif np.ndim(value) == 0:
            out[key] = float(value)
        else:
            out[key] = [float(v) for v in np.asarray(value, np.float64).ravel()]
    return out


class SimRobot:
    """The command handler; pure apart from the env (no clock: the service paces it)."""

    def __init__(self, robot: str, env: Any, amap: Any):
        self.robot, self.env, self.amap = robot, env, amap
        self.act_dim = int(np.prod(amap.space.shape))
        self.last_seq = -1
        self.last_reply: bytes | None = None
        self.obs: np.ndarray | None = None
        self.info: dict[str, Any] = {}
        self.deadman = 0
        self.steps = 0

    def handle(self, cmd: Command) -> bytes:
        if cmd.kind == "start":  # a (re)started supervisor numbers its commands from 1 again
            self.last_seq = -1
        if cmd.seq <= self.last_seq and self.last_reply is not None:
            return self.last_reply  # a resend: never execute a command twice
        reward, terminated, examples = 0.0, False, None
        if cmd.kind == "start":
            obs, info = self.env.reset(seed=cmd.seed)
            if cmd.n_examples > 0:
                examples = np.asarray(
                    self.env.unwrapped.sample_success_examples(cmd.n_examples), np.float32
                ).reshape(cmd.n_examples, -1)
        elif cmd.kind == "reset":
            obs, info = self.env.reset()
        elif cmd.kind == "step":
            if self.obs is None or cmd.action is None:
                raise ValueError("step before start, or without an action")
            if cmd.action.shape != (self.act_dim,) or np.abs(cmd.action).max() > 1.0 + 1e-6:
                raise ValueError(f"action must be {self.act_dim} numbers in [-1, 1]")
            obs, reward, terminated, _, info = self.env.step(self.amap(cmd.action))
            self.steps += 1
        elif cmd.kind == "hold":
            if self.obs is None:
                raise ValueError("hold before start")
            obs, info = self.obs, self.info
        else:
            raise ValueError(f"unknown command kind {cmd.kind!r}")
        self.obs = np.asarray(obs, np.float32).reshape(-1)
        self.info = info
        reply = Observation(
            self.robot,
            cmd.seq,
            cmd.kind,
            self.obs,
            float(reward),
            bool(terminated),
            wire_info(info),
            examples,
            self.deadman,
        )
        self.last_seq, self.last_reply = cmd.seq, encode(reply)
        return self.last_reply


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
    args = p.parse_args(argv)
    return main_guard(lambda: serve(args), "sim")


def serve(args: Any) -> int:
    spec = resolve_run(args, "sim")
    setup_logging(args.log_level, spec.name)
    _, _, amap, env = env_dims(spec.run)
    dt = float(getattr(env.unwrapped, "cfg", None).dt) if hasattr(env.unwrapped, "cfg") else 0.05
    realtime, deadline = spec.pacing == "realtime", args.deadline_periods * dt
    keys, stop, decoder = Keys(args.robot, args.prefix), install_stop(), Decoder()
    robot = SimRobot(args.robot, env, amap)
    latency = Latencies()  # ms from an Observation to the next step command, at the robot
    bus = open_bus(args, spec.name, keys)
    try:
        inbox = bus.subscribe(keys.cmd(), control=True)
        pub = bus.publisher(keys.obs(), "control")
        beat = Beat(bus, keys, spec)
        log.info("robot %s ready (%s pacing, dt %.3f s)", args.robot, spec.pacing, dt)
        quiet_gc()
        last_obs_at = None  # when the newest Observation of a step went out
        tick_at = None  # realtime: the control tick the last step was applied on
        while not stop.is_set():
            beat.tick(
                lambda: {
                    "steps": robot.steps,
                    "cmd_seq": robot.last_seq,  # a restarted supervisor numbers on from here
                    "deadman": robot.deadman,
                    "dropped": decoder.total,
                    **latency.stats_recent(),
                }
            )
            wait = 0.1  # realtime, driving: wake at the deadline itself, not up to 0.1 s after
            if realtime and last_obs_at is not None:
                wait = min(max(last_obs_at + deadline - time.monotonic(), 0.0) + 1e-4, 0.1)
            try:
                _, key, raw = inbox.get(timeout=wait)
            except queue.Empty:
                late = last_obs_at is not None and time.monotonic() - last_obs_at > deadline
                if realtime and late and robot.obs is not None:
                    robot.deadman += 1  # zero command: the robot stops (here: time stands)
                    log.warning(
                        "deadman: no command within %.0f ms (#%d)",
                        deadline * 1e3,
                        robot.deadman,
                    )
                    last_obs_at = time.monotonic()
                continue
            cmd = decoder(raw, Command, source=key)
            if cmd is None:
                continue
            if cmd.robot != args.robot:
                log.error("command for robot %r on robot %s's key: ignored", cmd.robot, args.robot)
                continue
            if cmd.kind == "step" and last_obs_at is not None:
                latency.add((time.monotonic() - last_obs_at) * 1e3)  # obs out → command in
            if realtime and cmd.kind == "step":  # applied on the next tick of a fixed 1/dt grid
                if tick_at is None:
                    tick_at = time.monotonic()
                else:
                    tick_at += dt
                    wait = tick_at - time.monotonic()
                    if wait > 0:
                        time.sleep(wait)
                    elif wait < -dt:  # more than a period late (the robot was stopped): re-grid
                        tick_at = time.monotonic()
            elif cmd.kind != "step":
                tick_at = None
            try:
                reply = robot.handle(cmd)
            except (ValueError, RuntimeError) as err:  # no reply: the supervisor resends
                log.error("command %d (%s) refused: %s", cmd.seq, cmd.kind, err)
                continue
            if not pub.matching:
                pub.wait_matching(2.0, stop)
            pub.put(reply)
            # The deadline runs while the robot drives: after a step, not while it stands (after
            # start, a hard reset, or held on purpose).
            last_obs_at = time.monotonic() if cmd.kind == "step" else None
        beat.tick({"steps": robot.steps, "deadman": robot.deadman}, force=True)
    finally:
        bus.close()
        env.close()
        if args.out is not None:
            summary = {
                "steps": robot.steps,
                "deadman": robot.deadman,
                "pacing": spec.pacing,
                "commands_latency_ms": latency.stats(),
                "dropped": decoder.total,
            }
            args.out.mkdir(parents=True, exist_ok=True)
            (args.out / f"{spec.name}.json").write_text(json.dumps(summary, indent=1))
    log.info("stopped after %d steps (%d deadman stops)", robot.steps, robot.deadman)
    return 0
