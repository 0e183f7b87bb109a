"""The learner service: `python -m services.learner --role forward|reset` (or `srrl-learner`):
its role's replay (and EBSAC's S*), updates at UTD L, weights out (learner.py holds the state,
checkpoints.py its files; this module is the bus and the main loop).

Transitions arrive on `srrl/learner/<role>/transitions`: published (realtime) or as a query
answered after the step's updates (lockstep: the supervisor waits). Each executed step of the
role grants L updates once past its warm-up — never more than L per received transition:
lockstep does them at once, realtime one at a time between messages, as fast as the device
allows. After updates the actors' weights go out (latest wins) with their version = the
learner's update count.
"""

from __future__ import annotations

import logging
import os
import queue
import time
from pathlib import Path
from typing import Any

import torch

from shared.config import RunSpec
from shared.rl.perf import tune_allocator
from shared.runtime.service import Service, run_service, service_parser
from shared.transport.messages import Examples, Transitions, TransitionsBatch

from .checkpoints import Checkpoints, write_final
from .learner import Gap, Learner

log = logging.getLogger("srrl.learner")

PUBLISH_EVERY_S = 0.05  # realtime: weights at most 20 times a second (the control rate)


def main(argv: list[str] | None = None) -> int:
    p = service_parser("srrl-learner", "Replay and updates of one role; weights out.", role=True)
    p.add_argument("--device", default=None, help="auto, cpu, cuda, … (the agent's config)")
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    p.add_argument(
        "--nice",
        type=int,
        default=0,
        choices=range(0, 20),
        metavar="N",
        help="lower this process's CPU priority by N (0-19; `srrl up` gives 10 in realtime "
        "beside the robot, so that a learner catching up cannot starve the control path)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="folder for learner-<role>.json at exit (updates, replay/weights digests)",
    )
    p.add_argument(
        "--checkpoint-dir",
        type=Path,
        default=None,
        help="keep DIR/learner-<role>.ckpt (periodic and at exit) and resume from it at start",
    )
    p.add_argument(
        "--checkpoint-every",
        type=float,
        default=60.0,
        metavar="S",
        help="seconds between checkpoints (60)",
    )
    args = p.parse_args(argv)

    def settle_process(_: RunSpec) -> None:
        if args.threads > 0:
            torch.set_num_threads(args.threads)
        if args.nice:
            os.nice(args.nice)
        tune_allocator()

    return run_service(args, "learner", serve, before_bus=settle_process)


def serve(svc: Service) -> int:
    args, keys, bus = svc.args, svc.keys, svc.bus
    learner = Learner(
        svc.spec, args.role, svc.dims.obs_dim, svc.dims.act_dim, args.device, time.time_ns()
    )
    ckpt = Checkpoints(learner, args.checkpoint_dir, args.checkpoint_every)
    ckpt.resume()  # a restart goes on from the newest complete checkpoint; garbage: no start
    inbox: queue.Queue = queue.Queue()
    bus.subscribe(keys.transitions(args.role), inbox, "pub")
    bus.queryable(keys.transitions(args.role), inbox, "query")
    bus.queryable(keys.examples(args.role), inbox, "examples")
    bus.queryable(keys.weights(args.role), inbox, "weights")
    loop = Intake(learner, ckpt, bus.publisher(keys.weights(args.role), "weights"), svc)
    cfg = learner.agent.config
    log.info("%s learner on %s (%s, UTD %d)", args.role, learner.agent.device, cfg.agent, cfg.utd)
    try:
        if loop.lockstep:
            learner.spend(svc.stop)  # updates a shutdown cut short, before anything new
        while not svc.stop.is_set():
            svc.beat.tick(loop.stats)
            loop.step(inbox)
        ckpt.write()  # a clean stop (not after a crash: its state may be half updated)
    finally:
        if args.out is not None:
            write_final(learner, Path(args.out))
    log.info("stopped: %d updates, replay %d", learner.version, len(learner.buffer))
    return 0


class Intake:
    """The learner's main loop, one inbox item (or one granted update) at a time."""

    def __init__(self, learner: Learner, ckpt: Checkpoints, weights_pub: Any, svc: Service):
        self.learner, self.ckpt, self.weights_pub = learner, ckpt, weights_pub
        self.decoder, self.stop, self.robot = svc.decoder, svc.stop, svc.keys.robot
        self.lockstep = svc.spec.pacing == "lockstep"
        self.published, self.published_at = learner.version, 0.0
        self._rate = (time.monotonic(), learner.version, 0.0)  # for updates/s

    def stats(self) -> dict[str, Any]:
        learner, now = self.learner, time.monotonic()
        t0, v0, _ = self._rate
        if now - t0 >= 1.0:
            self._rate = (now, learner.version, (learner.version - v0) / (now - t0))
        lag = learner.policy_lag[-100:]
        lag_updates = sum(lag) / len(lag) if lag else 0.0
        return {
            "updates": learner.version,
            "weights_version": self.published,
            "replay_size": len(learner.buffer),
            "updates_per_s": self._rate[2],
            "received": learner.received,
            "budget": learner.budget,
            "duplicates": learner.duplicates,
            "missing": learner.missing,
            "gaps": learner.gaps,
            "robots": len(learner.last_seq),
            # this process's start (ns), as in its Weights: a supervisor tells a restarted
            # learner by it (a pid repeats: a container's learner is pid 1 each time)
            "incarnation": learner.incarnation,
            **self.robot_stats(),
            "checkpoints": self.ckpt.written,
            "checkpoint_failures": self.ckpt.failures,
            "dropped": self.decoder.total,
            "policy_lag_updates": lag_updates,
            "policy_lag_steps": lag_updates / learner.agent.config.utd,
            "examples": 0 if learner.examples is None else len(learner.examples),
        }

    def robot_stats(self) -> dict[str, int]:
        """Per robot of the fleet, as flat `<name>/<robot>` numbers (a heartbeat's stats are
        numbers): where its transitions are (`last_seq`, `checkpoint_seq`, `gap`: its
        supervisor follows them) and its counts."""
        learner, out = self.learner, {}
        for robot in sorted(set(learner.last_seq) | set(learner.robots)):
            out[f"last_seq/{robot}"] = learner.last_seq.get(robot, 0)
            out[f"checkpoint_seq/{robot}"] = learner.confirmable(robot)
            out[f"gap/{robot}"] = int(robot in learner.gap_robots)
            for name, n in learner.robots.get(robot, {}).items():
                out[f"{name}/{robot}"] = n
        return out

    def step(self, inbox: queue.Queue) -> None:
        learner = self.learner
        try:
            if learner.budget > 0:
                tag, key, item = inbox.get_nowait()
            else:
                tag, key, item = inbox.get(timeout=0.05)
        except queue.Empty:
            if learner.budget > 0:
                learner.update()
        else:
            if tag == "weights":
                item.reply(learner.weights(self.robot))
            elif tag == "examples":
                self.on_examples(key, item)
            elif self.on_transitions(tag, key, item):
                return  # lockstep, cut short by a shutdown: no checkpoint now
        if self.ckpt.due() and not (self.lockstep and learner.budget > 0):
            self.ckpt.write()  # lockstep: after an ack, nobody waits; realtime: budget and all
        due = time.monotonic() - self.published_at >= PUBLISH_EVERY_S or learner.budget == 0
        if not self.lockstep and learner.version != self.published and due:
            self.publish(self.robot)

    def publish(self, robot: str) -> None:
        self.weights_pub.put(self.learner.weights(robot))
        self.published, self.published_at = self.learner.version, time.monotonic()

    def on_examples(self, key: str, query: Any) -> None:
        learner, msg = self.learner, self.decoder(query.payload, Examples, source=key)
        if msg is None:  # every query is answered: the asker must not wait in vain
            query.reply(learner.ack(self.robot, -1, "malformed examples"))
            return
        try:
            learner.set_examples(msg)
            self.ckpt.write()  # S* is sent once: a restart must find it in the checkpoint
            query.reply(learner.ack(msg.robot, msg.seq))
        except ValueError as err:
            log.error("success examples refused: %s", err)
            query.reply(learner.ack(msg.robot, msg.seq, str(err)))

    def on_transitions(self, tag: str, key: str, item: Any) -> bool:
        """Store (and in lockstep, learn from) one message; True when a shutdown cut its
        updates short (no ack: the supervisor resends; after the restart they are done)."""
        learner = self.learner
        raw = item.payload if tag == "query" else item
        msg = self.decoder(raw, Transitions, TransitionsBatch, source=key)
        if isinstance(msg, TransitionsBatch):
            if tag == "query":  # lockstep sends one message per query: a batch is refused
                item.reply(learner.ack(msg.robot, -1, "a batch cannot be acknowledged"))
                return False
            for seq in sorted(msg.items, key=lambda k: int(k) if k.isdigit() else -1):
                one = self.decoder(msg.items[seq], Transitions, source=key)
                if one is not None and (one.robot, str(one.seq)) != (msg.robot, seq):
                    self.decoder.dropped["batch_item"] += 1  # not the message it claims
                    one = None
                if one is not None:
                    self.receive(one)
            return False
        if msg is None:
            if tag == "query":
                item.reply(learner.ack(self.robot, -1, "malformed transitions"))
            return False
        error = self.receive(msg)
        if self.lockstep and learner.budget > 0:
            return True
        if self.lockstep and learner.version != self.published:  # before the ack: the actor
            self.publish(msg.robot)  # waits for this version
        if tag == "query":
            item.reply(learner.ack(msg.robot, msg.seq, error))
        return False

    def receive(self, msg: Transitions) -> str | None:
        """Store one message (lockstep: and do its updates); the reason it was refused, if so."""
        try:
            self.learner.receive(msg, self.lockstep, self.stop)
        except Gap as err:  # lockstep after a restart: the supervisor resends
            log.warning("transitions %d of %s refused: %s", msg.seq, msg.robot, err)
            return str(err)
        except ValueError as err:
            log.error("transitions %d of %s refused: %s", msg.seq, msg.robot, err)
            return str(err)
        return None
