"""A trained run's forward policy on a robot, with no learning: `python -m services.evaluator
--run RUN_DIR --episodes N` (what `srrl eval` starts beside the robot's driver). It drives the
robot through the robot-driver contract as the supervisor does (the same commands, resends of
the same seq, a step within the driver's deadman), and between forward episodes the run's reset
agent brings the robot back into T. A forward violation, a reset violation or a reset agent that
does not reach T is a hard reset: the operator is asked on this terminal to put the robot back
in ρ0 and press Enter (`--auto-ack` in simulation: the simulator's own reset places it).
Writes the report (Table 3's figures, every episode) to --out as JSON and prints a table."""

from __future__ import annotations

import contextlib
import logging
import queue
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from shared.runtime.service import Service, run_service, service_parser
from shared.storage.run_folder import write_json_atomic
from shared.transport.messages import Command, Observation, encode

from .episodes import Policies, Tally, load_policies, table

log = logging.getLogger("srrl.eval")

ANSWER_S, TRIES = 0.5, 20  # a command unanswered this long is sent again, this many times


def main(argv: list[str] | None = None) -> int:
    p = service_parser("srrl-evaluator", "A trained run's policy on a robot, no learning.")
    p.add_argument("--run", type=Path, required=True, help="the trained run's folder")
    p.add_argument("--episodes", type=int, default=10, help="forward episodes (10)")
    p.add_argument("--out", type=Path, required=True, help="the report (JSON)")
    p.add_argument("--auto-ack", action="store_true", help="simulation: no operator needed")
    return run_service(p.parse_args(argv), "evaluator", serve)


class RobotClient:
    """The supervisor's side of the robot-driver contract, one command at a time."""

    def __init__(self, svc: Service):
        self.svc, self.robot = svc, svc.keys.robot
        self.inbox = svc.bus.subscribe(svc.keys.obs(), control=True)
        self.pub = svc.bus.publisher(svc.keys.cmd(), "control")
        self.seq = 0

    def send(self, kind: str, action: np.ndarray | None = None, **extra: Any) -> Observation:
        self.seq += 1
        a = None if action is None else np.asarray(action, np.float32).reshape(-1)
        raw = encode(Command(robot=self.robot, seq=self.seq, kind=kind, action=a, **extra))
        if not self.pub.matching:
            self.pub.wait_matching(30.0, self.svc.stop)
        for _ in range(TRIES):
            if self.svc.stop.is_set():
                raise KeyboardInterrupt
            self.pub.put(raw)
            deadline = time.monotonic() + ANSWER_S
            while (left := deadline - time.monotonic()) > 0:
                try:
                    _, key, reply = self.inbox.get(timeout=left)
                except queue.Empty:
                    break
                obs = self.svc.decoder(reply, Observation, source=key)
                if obs is not None and obs.seq == self.seq:
                    return obs
        raise RuntimeError(f"the robot did not answer {kind} {self.seq} ({TRIES} tries)")


def hard_reset(client: RobotClient, tally: Tally, why: str, auto: bool) -> Observation:
    tally.hard_resets += 1
    client.send("hold")
    if not auto:
        print(f"\nHARD RESET ({why}): put the robot back in ρ0, then press Enter ", end="",
              flush=True)  # fmt: skip
        if sys.stdin.readline() == "":
            raise RuntimeError("no operator on the terminal (stdin closed): pass --auto-ack "
                               "only in simulation")  # fmt: skip
    log.info("hard reset %d (%s) done", tally.hard_resets, why)
    return client.send("reset")


def bring_back(client: RobotClient, pol: Policies, obs: Observation, tally: Tally,
               auto: bool) -> Observation:  # fmt: skip
    """The reset agent drives into T (deterministic); else a hard reset."""
    if obs.info.get("in_reset_set") or pol.reset is None:
        return obs if pol.reset is not None else hard_reset(client, tally, "no reset agent", auto)
    for _ in range(pol.reset_steps):
        obs = client.send("step", pol.reset.act(np.array(obs.obs), deterministic=True))
        if obs.terminated:
            tally.reset_violations += 1
            return hard_reset(client, tally, "reset violation", auto)
        if obs.info.get("in_reset_set"):
            return obs
    tally.reset_failures += 1
    return hard_reset(client, tally, "reset timeout", auto)


def serve(svc: Service) -> int:
    args = svc.args
    if args.episodes < 1:
        raise ValueError("--episodes must be at least 1")
    pol = load_policies(args.run, svc.dims.obs_dim, svc.dims.act_dim)
    client, tally = RobotClient(svc), Tally()
    log.info("evaluating %s: %d forward episodes of ≤ %d steps", args.run, args.episodes,
             pol.forward_steps)  # fmt: skip
    obs = client.send("start", seed=svc.spec.run.seed)
    try:
        while len(tally.episodes) < args.episodes:
            obs = bring_back(client, pol, obs, tally, args.auto_ack)
            ret, steps = 0.0, 0
            for steps in range(1, pol.forward_steps + 1):  # noqa: B007
                obs = client.send("step", pol.forward.act(np.array(obs.obs), deterministic=True))
                ret += obs.reward
                if obs.terminated:
                    break
                svc.beat.tick({"episodes": len(tally.episodes)})
            tally.forward_done(ret, steps, obs.info, obs.terminated)
            e = tally.episodes[-1]
            log.info(
                "episode %d: return %.2f, Δx %.3f m, %s",
                len(tally.episodes),
                ret,
                e.get("delta_x", float("nan")),
                "VIOLATION" if obs.terminated else "safe",
            )
            if obs.terminated:
                obs = hard_reset(client, tally, "forward violation", args.auto_ack)
    finally:
        with contextlib.suppress(RuntimeError, KeyboardInterrupt):
            client.send("hold")
        if tally.episodes:
            report = {"run": str(args.run), **tally.report()}
            write_json_atomic(args.out, report, indent=1)
            print(table(report), flush=True)
    return 0
