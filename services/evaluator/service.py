"""A trained run's forward policy on a robot, with no learning: `python -m services.evaluator
--run RUN_DIR --episodes N` (what `srrl eval` starts beside the robot's driver). It drives the
robot through the robot-driver contract as the supervisor does (the same commands, resends of
the same seq, a step within the driver's deadman), and between forward episodes the run's reset
agent brings the robot back into T. A forward violation, a reset violation or a reset agent that
does not reach T is a hard reset: as in training, the robot is held until an operator puts it
back in ρ0 and says "Hard reset done" on the page (http://HOST:PORT/, a token: web.py);
`--auto-ack` in simulation (the simulator's own reset places it).
Writes the report (Table 3's figures, every episode) to --out as JSON and prints a table."""

from __future__ import annotations

import contextlib
import logging
import queue
import time
from pathlib import Path
from typing import Any

import numpy as np

from shared.config.operators import operator_tokens
from shared.runtime.net import page_url
from shared.runtime.service import Service, run_service, service_parser
from shared.storage.run_folder import write_json_atomic
from shared.transport.messages import Command, Heartbeat, Observation, encode

from .episodes import Policies, Tally, load_policies, table
from .web import Asks, make_app, serve_http

log = logging.getLogger("srrl.eval")

ANSWER_S, TRIES = 0.5, 20  # a command unanswered this long is sent again, this many times


def main(argv: list[str] | None = None) -> int:
    p = service_parser("srrl-evaluator", "A trained run's policy on a robot, no learning.")
    p.add_argument("--run", type=Path, required=True, help="the trained run's folder")
    p.add_argument("--episodes", type=int, default=10, help="forward episodes (10)")
    p.add_argument("--out", type=Path, required=True, help="the report (JSON)")
    p.add_argument("--auto-ack", action="store_true", help="simulation: no operator needed")
    p.add_argument("--http-host", default="127.0.0.1", help="the operator page's host")
    p.add_argument("--http-port", type=int, default=8080, help="the operator page's port (8080)")
    p.add_argument("--token-file", type=Path, default=None, help="operator tokens (name:token)")
    return run_service(p.parse_args(argv), "evaluator", serve)


class Restarted(RuntimeError):
    """The robot's driver needs a new start: restarted, or its readings lost or its pose
    jumped (a ROS 2 driver's new epoch). The episode under way cannot go on."""


class RobotClient:
    """The supervisor's side of the robot-driver contract, one command at a time. The driver's
    heartbeat says who answers: (pid, epoch), taken at each start as the supervisor's RobotLink
    does; a command unanswered while it differs raises `Restarted`."""

    def __init__(self, svc: Service):
        self.svc, self.robot = svc, svc.keys.robot
        self.inbox = svc.bus.subscribe(svc.keys.obs(), control=True)
        self.pub = svc.bus.publisher(svc.keys.cmd(), "control")
        self.beat = svc.bus.subscribe_latest(svc.keys.heartbeat(f"sim-{self.robot}"))
        self.seen: tuple[int | None, int] = (None, 0)  # the driver's newest (pid, epoch)
        self.started_as: tuple[int | None, int] | None = None  # … at the last start
        self.seq = 0

    def driver(self) -> tuple[int | None, int]:
        raw = self.beat()
        hb = None if raw is None else self.svc.decoder(raw, Heartbeat, source="driver heartbeat")
        if hb is not None:
            epoch = hb.stats.get("epoch", 0)
            self.seen = (hb.pid, int(epoch) if isinstance(epoch, int | float) else 0)
        return self.seen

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
                    if kind == "start":
                        self.started_as = self.driver()
                    return obs
            now = self.driver()
            if kind != "start" and self.started_as is not None and now != self.started_as:
                raise Restarted(f"the robot's driver needs a new start (pid, epoch {now}, "
                                f"started at {self.started_as})")  # fmt: skip
        raise RuntimeError(f"the robot did not answer {kind} {self.seq} ({TRIES} tries)")


class Operator:
    """Who puts the robot back: nobody in simulation (`auto`), else the page's acknowledgement."""

    def __init__(self, asks: Asks | None, url: str, svc: Service):
        self.asks, self.url, self.svc = asks, url, svc

    def wait(self, why: str) -> None:
        if self.asks is None:
            return
        rid, acked = self.asks.ask(why)
        log.warning("HARD RESET %s (%s): the robot is held; put it back in ρ0, then 'Hard reset "
                    "done' on %s", rid, why, self.url)  # fmt: skip
        while not acked.wait(0.2):
            if self.svc.stop.is_set():
                raise KeyboardInterrupt
            self.svc.beat.tick({"episodes": self.asks.done, "held": 1})


def hard_reset(client: RobotClient, tally: Tally, why: str, op: Operator) -> Observation:
    tally.hard_resets += 1
    client.send("hold")
    op.wait(why)
    log.info("hard reset %d (%s) done", tally.hard_resets, why)
    return client.send("reset")


def bring_back(client: RobotClient, pol: Policies, obs: Observation, tally: Tally,
               op: Operator) -> Observation:  # fmt: skip
    """The reset agent drives into T (deterministic); else a hard reset."""
    if obs.info.get("in_reset_set") or pol.reset is None:
        return obs if pol.reset is not None else hard_reset(client, tally, "no reset agent", op)
    for _ in range(pol.reset_steps):
        obs = client.send("step", pol.reset.act(np.array(obs.obs), deterministic=True))
        if obs.terminated:
            tally.reset_violations += 1
            return hard_reset(client, tally, "reset violation", op)
        if obs.info.get("in_reset_set"):
            return obs
    tally.reset_failures += 1
    return hard_reset(client, tally, "reset timeout", op)


def episode(client: RobotClient, pol: Policies, obs: Observation, tally: Tally, op: Operator,
            svc: Service) -> Observation:  # fmt: skip
    """The robot brought back into T, then one forward episode, tallied (a violation's hard
    reset after it); the observation to go on from."""
    obs = bring_back(client, pol, obs, tally, op)
    ret, steps = 0.0, 0
    for steps in range(1, pol.forward_steps + 1):  # noqa: B007
        obs = client.send("step", pol.forward.act(np.array(obs.obs), deterministic=True))
        ret += obs.reward
        if obs.terminated:
            break
        svc.beat.tick({"episodes": len(tally.episodes)})
    tally.forward_done(ret, steps, obs.info, obs.terminated)
    e = tally.episodes[-1]
    log.info("episode %d: return %.2f, Δx %.3f m, %s", len(tally.episodes), ret,
             e.get("delta_x", float("nan")), "VIOLATION" if obs.terminated else "safe")  # fmt: skip
    if obs.terminated:
        obs = hard_reset(client, tally, "forward violation", op)
    return obs


def run_episodes(client: RobotClient, pol: Policies, tally: Tally, op: Operator, svc: Service,
                 n: int) -> None:  # fmt: skip
    """`n` forward episodes from the robot's start; one under way when the driver needs a new
    start is abandoned (not tallied) and begun again after that start."""
    obs = client.send("start", seed=svc.spec.run.seed)
    while len(tally.episodes) < n:
        try:
            obs = episode(client, pol, obs, tally, op, svc)
        except Restarted as err:
            tally.interrupted += 1
            log.warning("%s: episode %d abandoned, the robot started again", err,
                        len(tally.episodes) + 1)  # fmt: skip
            obs = client.send("start", seed=svc.spec.run.seed)
        if op.asks is not None:
            op.asks.done = len(tally.episodes)


def serve(svc: Service) -> int:
    args = svc.args
    if args.episodes < 1:
        raise ValueError("--episodes must be at least 1")
    pol = load_policies(args.run, svc.dims.obs_dim, svc.dims.act_dim)
    client, tally = RobotClient(svc), Tally()
    asks, server = None, None
    if not args.auto_ack:
        tokens = operator_tokens(args.token_file, False)  # ConfigError: exit 2, one line
        asks = Asks(svc.keys.robot, args.episodes)
        server = serve_http(make_app(asks, tokens), args.http_host, args.http_port)
    op = Operator(asks, page_url(args.http_host, args.http_port, "/"), svc)
    if asks is not None:
        log.info("the operator's page: %s", op.url)
    log.info("evaluating %s: %d forward episodes of ≤ %d steps", args.run, args.episodes,
             pol.forward_steps)  # fmt: skip
    try:
        run_episodes(client, pol, tally, op, svc, args.episodes)
    finally:
        with contextlib.suppress(RuntimeError, KeyboardInterrupt):
            client.send("hold")
        if tally.episodes:
            report = {"run": str(args.run), **tally.report()}
            write_json_atomic(args.out, report, indent=1)
            print(table(report), flush=True)
        if server is not None:
            server.should_exit = True
    return 0
