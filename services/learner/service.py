"""The learner of one role: its replay buffer (and EBSAC's S*), updates at UTD L, weights out.

Transitions arrive on `srrl/learner/<role>/transitions`: published (realtime) or as a query
answered after the step's updates (lockstep: the supervisor waits). Rows are stored in order;
a message whose seq was already stored is not stored again (a resend) but answered. Each
executed step of the role grants L updates once past its warm-up — never more than L per
received transition: lockstep does them at once (`learn_step`, as the in-process trainer),
realtime one at a time between messages, as fast as the device allows. After updates the
actors' weights go out (latest wins) with their version = the learner's update count.
"""

from __future__ import annotations

import json
import logging
import queue
import time
from pathlib import Path
from typing import Any

import torch

from shared.keys import Keys
from shared.rl.agents import make_agent
from shared.rl.replay import ExampleBuffer, ReplayBuffer
from shared.service import (
    Beat,
    env_dims,
    install_stop,
    main_guard,
    open_bus,
    resolve_run,
    service_parser,
    setup_logging,
)
from shared.srrl.digest import replay_digest, weights_digest
from shared.srrl.loop import run_seeds
from shared.srrl.trainer import ready_to_learn, update_once
from shared.wire import Decoder, Examples, LearnerAck, Transitions, Weights, encode

log = logging.getLogger("srrl.learner")

PUBLISH_EVERY_S = 0.05
# Lockstep: the next step's transitions come a few ms after the last ack. Waiting for them
# without sleeping keeps the caches and the CPU warm (an update after an idle gap was measured
# 30–50 % slower); past SPIN_S the learner blocks as usual. The control path needs one core.
SPIN_S = 0.03


def _spin_get(inbox: queue.Queue, until: float) -> tuple:
    while time.monotonic() < until:
        try:
            return inbox.get_nowait()
        except queue.Empty:
            time.sleep(0)
    raise queue.Empty  # realtime: weights at most 20 times a second (the control rate)


class Learner:
    """Replay, agent, update budget; the service feeds it messages."""

    def __init__(self, spec: Any, role: str, obs_dim: int, act_dim: int, device: str | None):
        cfg = spec.agent(role)
        if device is not None:
            cfg = cfg.model_copy(update={"device": device})
        seeds = run_seeds(spec.run.seed)
        reset = role == "reset"
        self.agent = make_agent(cfg, obs_dim, act_dim, spec.run.seed + int(reset))
        self.buffer = ReplayBuffer(cfg.replay_size, obs_dim, act_dim, seeds[3 if reset else 2])
        self.examples: ExampleBuffer | None = None
        self._examples_seed = seeds[5]
        self.role, self.spec = role, spec
        self.last_seq: dict[str, int] = {}  # per robot
        self.budget = 0  # updates granted and not yet done (realtime)
        self.received = 0
        self.duplicates = 0
        self.missing = 0
        self.policy_lag: list[int] = []  # updates between the acting weights and now

    @property
    def version(self) -> int:
        return self.agent.updates

    def set_examples(self, msg: Examples) -> None:
        if msg.observations.shape[1:] != (self.agent.obs_dim,) or msg.observations.shape[0] == 0:
            raise ValueError(f"S* of shape {msg.observations.shape}, obs_dim {self.agent.obs_dim}")
        if self.examples is None:  # S* is drawn once per run; a resend changes nothing
            self.examples = ExampleBuffer(msg.observations, self._examples_seed)

    def check(self, msg: Transitions) -> None:
        """Everything a message must be before any row of it is stored (all or nothing)."""
        if msg.role != self.role:
            raise ValueError(f"transitions for role {msg.role!r} reached the {self.role} learner")
        n, d, a = msg.obs.shape[0], self.agent.obs_dim, self.agent.act_dim
        shapes = {"obs": (n, d), "next_obs": (n, d), "action": (n, a)}
        for name, want in shapes.items():
            if getattr(msg, name).shape != want:
                raise ValueError(f"{name} has shape {getattr(msg, name).shape}, expected {want}")
        for name in ("reward", "done", "cost", "policy_version"):
            if getattr(msg, name).shape != (n,):
                raise ValueError(f"{name} has {getattr(msg, name).shape[0]} rows, expected {n}")
        if n == 0 or n > 16:
            raise ValueError(f"{n} rows in one message (one step makes 1 or 2)")

    def receive(self, msg: Transitions, lockstep: bool, stop: Any = None) -> int:
        """Store the rows; lockstep: do the step's updates now. Returns updates done."""
        self.check(msg)
        last = self.last_seq.get(msg.robot, 0)
        if msg.seq <= last:
            self.duplicates += 1
            return 0
        self.missing += msg.seq - last - 1  # realtime: published while this learner was away
        self.last_seq[msg.robot] = msg.seq
        for i in range(msg.obs.shape[0]):
            b = (msg.obs[i], msg.action[i], msg.reward[i], msg.next_obs[i], msg.done[i])
            self.buffer.add(*b, msg.cost[i])
            if msg.policy_version[i] >= 0:
                self.policy_lag.append(self.version - int(msg.policy_version[i]))
        self.policy_lag = self.policy_lag[-1000:]
        self.received += msg.obs.shape[0]
        if not msg.train:
            return 0
        if self.agent.config.agent == "ebsac" and self.examples is None:
            raise ValueError("EBSAC learner has no success examples yet: send Examples first")
        if lockstep:  # as learn_step (the in-process trainer), and a shutdown may cut it short
            if not ready_to_learn(self.agent, self.buffer, msg.role_steps):
                return 0
            for _ in range(self.agent.config.utd):
                if stop is not None and stop.is_set():
                    break
                update_once(self.agent, self.buffer, self.examples)
            return self.agent.config.utd
        if ready_to_learn(self.agent, self.buffer, msg.role_steps):
            self.budget += self.agent.config.utd
        return 0

    def update(self) -> None:
        """One of the granted updates (realtime)."""
        update_once(self.agent, self.buffer, self.examples)
        self.budget -= 1

    def weights(self, robot: str) -> bytes:
        arrays = self.agent.policy_arrays(with_critic_target=self.role == "reset")
        return encode(
            Weights(robot, self.version, self.role, self.version, arrays, self.spec.digest)
        )

    def ack(self, robot: str, seq: int, error: str | None = None) -> bytes:
        return encode(
            LearnerAck(robot, seq, self.role, self.version, self.version, len(self.buffer), error)
        )


def write_final(learner: Learner, out: Path) -> None:
    """What this learner ended with, for `srrl up`'s run folder and the lockstep test."""
    out.mkdir(parents=True, exist_ok=True)
    summary = {
        "role": learner.role,
        "updates": learner.version,
        "replay_size": len(learner.buffer),
        "received": learner.received,
        "duplicates": learner.duplicates,
        "missing": learner.missing,
        "replay_digest": replay_digest(learner.buffer.state_dict()),
        "weights_digest": weights_digest(learner.agent.state_dict()["nets"]),
    }
    path = out / f"learner-{learner.role}.json"
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(summary, indent=1))
    tmp.replace(path)


def main(argv: list[str] | None = None) -> int:
    p = service_parser("srrl-learner", "Replay and updates of one role; weights out.", role=True)
    p.add_argument("--device", default=None, help="auto, cpu, cuda, … (the agent's config)")
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="folder for learner-<role>.json at exit (updates, replay/weights digests)",
    )
    args = p.parse_args(argv)
    return main_guard(lambda: serve(args), "learner")


def serve(args: Any) -> int:
    spec = resolve_run(args, "learner")
    setup_logging(args.log_level, spec.name)
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    from shared.rl.perf import tune_allocator

    tune_allocator()
    obs_dim, act_dim, _, env = env_dims(spec.run)
    env.close()
    learner = Learner(spec, args.role, obs_dim, act_dim, args.device)
    lockstep = spec.pacing == "lockstep"
    keys, stop, decoder = Keys(args.robot, args.prefix), install_stop(), Decoder()
    bus = open_bus(args, spec.name, keys)
    try:
        inbox: queue.Queue = queue.Queue()
        bus.subscribe(keys.transitions(args.role), inbox, "pub")
        bus.queryable(keys.transitions(args.role), inbox, "query")
        bus.queryable(keys.examples(args.role), inbox, "examples")
        bus.queryable(keys.weights(args.role), inbox, "weights")
        weights_pub = bus.publisher(keys.weights(args.role), "weights")
        beat = Beat(bus, keys, spec)
        log.info(
            "%s learner on %s (%s, UTD %d)",
            args.role,
            learner.agent.device,
            learner.agent.config.agent,
            learner.agent.config.utd,
        )
        published, published_at = learner.version, 0.0
        busy_at = 0.0  # lockstep: the last transitions handled (spin a moment after them)
        rate = (time.monotonic(), learner.version, 0.0)  # for updates/s
        while not stop.is_set():
            now = time.monotonic()
            if now - rate[0] >= 1.0:
                rate = (now, learner.version, (learner.version - rate[1]) / (now - rate[0]))
            lag = learner.policy_lag[-100:]
            beat.tick(
                {
                    "updates": learner.version,
                    "weights_version": published,
                    "replay_size": len(learner.buffer),
                    "updates_per_s": rate[2],
                    "received": learner.received,
                    "budget": learner.budget,
                    "duplicates": learner.duplicates,
                    "missing": learner.missing,
                    "dropped": decoder.total,
                    "policy_lag_updates": sum(lag) / len(lag) if lag else 0.0,
                    "policy_lag_steps": sum(lag) / len(lag) / learner.agent.config.utd
                    if lag
                    else 0.0,
                    "examples": 0 if learner.examples is None else len(learner.examples),
                }
            )
            try:
                if learner.budget > 0:
                    tag, key, item = inbox.get_nowait()
                elif lockstep and time.monotonic() - busy_at < SPIN_S:
                    tag, key, item = _spin_get(inbox, busy_at + SPIN_S)  # stay warm: next step
                else:
                    tag, key, item = inbox.get(timeout=0.05)
            except queue.Empty:
                tag = None
            if tag is None:
                if learner.budget > 0:
                    learner.update()
            elif tag == "weights":
                item.reply(learner.weights(args.robot))
            elif tag == "examples":
                msg = decoder(item.payload, Examples, source=key)
                if msg is None:  # every query is answered: the asker must not wait in vain
                    item.reply(learner.ack(args.robot, -1, "malformed examples"))
                    continue
                try:
                    learner.set_examples(msg)
                    item.reply(learner.ack(msg.robot, msg.seq))
                except ValueError as err:
                    log.error("success examples refused: %s", err)
                    item.reply(learner.ack(msg.robot, msg.seq, str(err)))
            else:
                raw = item.payload if tag == "query" else item
                msg = decoder(raw, Transitions, source=key)
                if msg is None:
                    if tag == "query":
                        item.reply(learner.ack(args.robot, -1, "malformed transitions"))
                    continue
                error = None
                try:
                    learner.receive(msg, lockstep, stop)
                except ValueError as err:
                    error = str(err)
                    log.error("transitions %d refused: %s", msg.seq, err)
                if lockstep and learner.version != published:  # before the ack: the actor
                    weights_pub.put(learner.weights(msg.robot))  # waits for this version
                    published = learner.version
                if tag == "query":
                    item.reply(learner.ack(msg.robot, msg.seq, error))
                busy_at = time.monotonic()
            due = time.monotonic() - published_at >= PUBLISH_EVERY_S or learner.budget == 0
            if not lockstep and learner.version != published and due:
                weights_pub.put(learner.weights(args.robot))
                published, published_at = learner.version, time.monotonic()
    finally:
        bus.close()
        if args.out is not None:
            write_final(learner, Path(args.out))
    log.info("stopped: %d updates, replay %d", learner.version, len(learner.buffer))
    return 0
