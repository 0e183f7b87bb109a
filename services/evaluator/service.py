"""A trained run's forward policy on a robot, with no learning: `python -m services.evaluator
--run RUN_DIR --episodes N` (what `srrl eval` starts beside the robot's driver). It drives the
robot through the robot-driver contract as the supervisor does (the same commands, resends of
the same seq, a step within the driver's deadman), and between forward episodes the run's reset
agent brings the robot back into T. A forward violation, a reset violation or a reset agent that
does not reach T is a hard reset: as in training, the robot is held until an operator puts it
back in ρ0 and says "Hard reset done" on the page (http://HOST:PORT/, a token: web.py);
`--auto-ack` in simulation (the simulator's own reset places it).
Writes the report (Table 3's figures, every episode) to --out as JSON and prints a table; what
the operators did (hard resets asked and acknowledged, Stops, Resumes) goes to audit.jsonl
beside it, each line fsync'ed before the page answers, as training's RUN/audit.jsonl."""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from shared.config.operators import operator_tokens
from shared.runtime.net import page_url
from shared.runtime.service import Service, run_service, service_parser
from shared.storage.audit import AuditLog
from shared.storage.run_folder import write_json_atomic
from shared.transport.messages import Observation

from .client import Restarted, RobotClient, Stopped
from .episodes import Policies, Tally, load_policies, table
from .web import Asks, make_app, serve_http

log = logging.getLogger("srrl.eval")

MAX_RESTARTS = 5  # new starts in a row without a finished episode: the evaluation ends


def main(argv: list[str] | None = None) -> int:
    p = service_parser("srrl-evaluator", "A trained run's policy on a robot, no learning.")
    p.add_argument("--run", type=Path, required=True, help="the trained run's folder")
    p.add_argument("--episodes", type=int, default=10, help="forward episodes (10)")
    p.add_argument("--out", type=Path, required=True,
                   help="the report (JSON); the operators' audit.jsonl goes beside it")  # fmt: skip
    p.add_argument("--auto-ack", action="store_true", help="simulation: no operator needed")
    p.add_argument("--http-host", default="127.0.0.1", help="the operator page's host")
    p.add_argument("--http-port", type=int, default=8080, help="the operator page's port (8080)")
    p.add_argument("--token-file", type=Path, default=None, help="operator tokens (name:token)")
    return run_service(p.parse_args(argv), "evaluator", serve)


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
        self._held_until(acked.is_set)
        if self.asks.is_stopped():
            log.warning("hard reset %s acknowledged, but stopped on the page: the robot is "
                        "held until Resume", rid)  # fmt: skip
        self._held_until(lambda: acked.is_set() and not self.asks.is_stopped())

    def _held_until(self, released: Callable[[], bool]) -> None:
        """The robot held until `released()`, the heartbeat going on; KeyboardInterrupt when
        the evaluator is stopped meanwhile."""
        while not released():
            if self.svc.stop.wait(0.2):
                raise KeyboardInterrupt
            self.svc.beat.tick({"episodes": self.asks.done, "held": 1})

    def stopped(self) -> bool:
        return self.asks is not None and self.asks.is_stopped()

    def held_while_stopped(self, client: RobotClient) -> Observation:
        """The page's Stop: the robot held until Resume, then its state at that moment (someone
        may have moved it meanwhile), as a hold's answer, or a start's where the driver needs
        one by then."""
        assert self.asks is not None
        stop = self.asks.stopped or {}
        log.warning("STOPPED by %s (%s): the robot is held until Resume on %s",
                    stop.get("by"), stop.get("reason"), self.url)  # fmt: skip
        try:
            client.send("hold")
        except (Restarted, RuntimeError) as err:  # (no answer: its driver's deadman holds it)
            log.warning("the Stop's hold: %s", err)
        self._held_until(lambda: not self.asks.is_stopped())
        log.info("resumed: going on from where the robot stands")
        try:
            return client.start() if client.needs_start() else client.send("hold")
        except Restarted:  # the driver needed a new start just then
            return client.start()


def hard_reset(client: RobotClient, tally: Tally, why: str, op: Operator) -> Observation:
    """Hold, the operator puts the robot back, then its state: a reset's answer, or a start's
    where the driver needs one (restarted, or its readings lost, meanwhile). The operator is
    asked even when the hold is refused for that reason (the driver's zeros hold it then)."""
    tally.hard_resets += 1
    try:
        client.send("hold")
    except Restarted as err:
        log.warning("%s: the hold is its zeros", err)
    op.wait(why)
    log.info("hard reset %d (%s) done", tally.hard_resets, why)
    return client.start() if client.needs_start() else client.send("reset")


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


def episode(client: RobotClient, pol: Policies, obs: Observation, tally: Tally, op: Operator
            ) -> Observation:  # fmt: skip
    """The robot brought back into T, then one forward episode, tallied (a violation's hard
    reset after it); the observation to go on from."""
    obs = bring_back(client, pol, obs, tally, op)
    ret, steps = 0.0, 0
    for steps in range(1, pol.forward_steps + 1):  # noqa: B007
        obs = client.send("step", pol.forward.act(np.array(obs.obs), deterministic=True))
        tally.under_way = True  # (from its first step's answer on: an episode to abandon)
        ret += obs.reward
        if obs.terminated:
            break
    tally.forward_done(ret, steps, obs.info, obs.terminated)
    tally.under_way = False
    if op.asks is not None:
        op.asks.done = len(tally.episodes)
    e = tally.episodes[-1]
    log.info("episode %d: return %.2f, Δx %.3f m, %s", len(tally.episodes), ret,
             e.get("delta_x", float("nan")), "VIOLATION" if obs.terminated else "safe")  # fmt: skip
    if obs.terminated:
        obs = hard_reset(client, tally, "forward violation", op)
    return obs


def run_episodes(client: RobotClient, pol: Policies, tally: Tally, op: Operator, svc: Service,
                 n: int) -> None:  # fmt: skip
    """`n` forward episodes from the robot's start. When the driver needs a new start, a
    forward episode under way is abandoned (not tallied: `interrupted`) and the robot started
    again; MAX_RESTARTS of those in a row without a finished episode end the evaluation. The
    page's Stop abandons one too (`stopped`): the robot is held until Resume."""
    obs, in_a_row = client.start(), 0
    while len(tally.episodes) < n:
        done = len(tally.episodes)
        try:
            obs = episode(client, pol, obs, tally, op)
            in_a_row = 0
        except Stopped:
            tally.stopped += tally.under_way
            tally.under_way = False
            obs = op.held_while_stopped(client)
        except Restarted as err:
            cut, tally.under_way = tally.under_way, False
            tally.interrupted += cut
            in_a_row = in_a_row + 1 if len(tally.episodes) == done else 0
            if in_a_row > MAX_RESTARTS:
                raise RuntimeError(f"{err}, {in_a_row} times in a row without a finished "
                                   f"episode: the evaluation ends (the driver's log says why; "
                                   f"a pose that jumps: safety.jump_m)") from None  # fmt: skip
            what = f"episode {done + 1} abandoned" if cut else "between episodes"
            log.warning("%s (%s): starting the robot again", err, what)
            obs = client.start()


def serve(svc: Service) -> int:
    args = svc.args
    if args.episodes < 1:
        raise ValueError("--episodes must be at least 1")
    pol = load_policies(args.run, svc.dims.obs_dim, svc.dims.act_dim)
    asks, server = None, None
    if not args.auto_ack:
        tokens = operator_tokens(args.token_file, False)  # ConfigError: exit 2, one line
        asks = Asks(svc.keys.robot, args.episodes, AuditLog(args.out.with_name("audit.jsonl")))
        asks.audit.append(event="evaluation_started", robot=svc.keys.robot, run=str(args.run),
                          episodes=args.episodes, at=time.time())  # fmt: skip
        server = serve_http(make_app(asks, tokens), args.http_host, args.http_port)
    op = Operator(asks, page_url(args.http_host, args.http_port, "/"), svc)
    client, tally = RobotClient(svc, svc.spec.run.seed, op.stopped), Tally()
    client.stats = lambda: {"episodes": len(tally.episodes)}
    if asks is not None:
        log.info("the operator's page: %s", op.url)
    log.info("evaluating %s: %d forward episodes of ≤ %d steps", args.run, args.episodes,
             pol.forward_steps)  # fmt: skip
    code = 0
    try:
        run_episodes(client, pol, tally, op, svc, args.episodes)
    except KeyboardInterrupt:  # stopped (SIGINT, SIGTERM): the report of what was done
        log.info("stopped after %d episodes", len(tally.episodes))
        code = 130
    finally:
        if svc.stop.is_set():
            client.hold_now()
        else:
            with contextlib.suppress(RuntimeError, KeyboardInterrupt):
                client.send("hold")
        if tally.episodes:
            stops = [] if asks is None else asks.every_stop()  # who, why, who resumed
            report = {"run": str(args.run), **tally.report(), "stops": stops}
            report["audit"] = None if asks is None else str(asks.audit.path)
            write_json_atomic(args.out, report, indent=1)
            print(table(report), flush=True)
        if server is not None:
            server.should_exit = True
    return code
