"""The actor of one role: the newest weights its learner published, answering action queries
(and, for the reset role, the early-abort score R(s, a) of Eq. 8 from the target critics).

Builds the same agent as the learner (same config and seed: version 0 is identical on both
sides without a transfer) on the CPU, keeps the newest `Weights` (a ring of 1: latest wins; a
query on start fetches them from the learner for a late joiner) and acts from the agent's acting
generator. A request may ask for weights ≥ `min_version` (lockstep): it waits for them, bounded.
Every reply carries the weights version that produced it. A realtime query (no minimum) that
finds new weights waiting is answered first and they are loaded after it (the ~1 ms load is off
that query's path; a second query right behind it, the noisy retry's score, may still wait for
the load); a lockstep one loads them first, as it always did.
"""

from __future__ import annotations

import logging
import queue
import time
from typing import Any

import numpy as np
import torch

from shared.keys import Keys
from shared.rl.agents import make_agent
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
from shared.srrl.loop import abort_score
from shared.wire import ActReply, ActRequest, Decoder, ScoreReply, ScoreRequest, Weights, encode

log = logging.getLogger("srrl.actor")

VERSION_WAIT_S = 30.0  # lockstep: how long a request waits for the weights it asks for


class Actor:
    """The role's acting agent and its weights version."""

    def __init__(self, spec: Any, role: str, obs_dim: int, act_dim: int):
        cfg = spec.agent(role).model_copy(update={"device": "cpu"})
        seed = spec.run.seed + (1 if role == "reset" else 0)  # as the in-process trainer
        self.agent = make_agent(cfg, obs_dim, act_dim, seed)
        self.role, self.digest = role, spec.digest
        self.lnt_max_return = spec.run.lnt_max_return
        self.served = 0
        self.rejected_weights = 0
        self.incarnation = 0  # of the learner whose weights it holds (0: its own initial ones)

    @property
    def version(self) -> int:
        return self.agent.updates

    def load(self, msg: Weights) -> None:
        if msg.role != self.role or msg.config_digest != self.digest:
            self.rejected_weights += 1
            log.error(
                "weights of role %s / config %s refused (mine: %s / %s)",
                msg.role,
                msg.config_digest,
                self.role,
                self.digest,
            )
            return
        if (msg.incarnation, msg.version) < (self.incarnation, self.version):
            return  # an older copy (a late query reply, a learner since restarted): latest wins
        if msg.incarnation != self.incarnation and self.incarnation:
            log.info(
                "the %s learner restarted: weights version %d → %d",
                self.role,
                self.version,
                msg.version,
            )
        try:
            self.agent.load_policy_arrays(msg.tensors, msg.version)
        except ValueError as err:
            self.rejected_weights += 1
            log.error("weights version %d refused: %s", msg.version, err)
            return
        self.incarnation = msg.incarnation

    def act(self, req: ActRequest) -> ActReply:
        if req.obs.shape != (self.agent.obs_dim,):
            return ActReply(req.robot, req.seq, None, self.version, f"obs shape {req.obs.shape}")
        self.served += 1
        return ActReply(req.robot, req.seq, self.agent.act(np.array(req.obs)), self.version)

    def score(self, req: ScoreRequest) -> ScoreReply:
        if req.obs.shape != (self.agent.obs_dim,) or req.action.shape != (self.agent.act_dim,):
            return ScoreReply(req.robot, req.seq, None, self.version, "obs or action shape")
        self.served += 1
        value = abort_score(self.agent, req.obs, req.action, self.lnt_max_return)
        return ScoreReply(req.robot, req.seq, value, self.version)


def main(argv: list[str] | None = None) -> int:
    p = service_parser("srrl-actor", "Policy server of one role (forward or reset).", role=True)
    p.add_argument("--threads", type=int, default=1, help="torch threads (1)")
    args = p.parse_args(argv)
    return main_guard(lambda: serve(args), "actor")


class Server:
    """The actor's main loop, one inbox item at a time: weights wake-ups and queries."""

    def __init__(self, actor: Actor, robot: str, inbox: queue.Queue, latest: Any, fetch: Any,
                 decoder: Decoder, stop: Any):  # fmt: skip
        self.actor, self.robot, self.inbox, self.decoder, self.stop = (
            actor, robot, inbox, decoder, stop,
        )  # fmt: skip
        self._latest, self._fetch = latest, fetch  # () -> newest Weights bytes or None

    def poll_weights(self) -> None:
        self._load(self._latest())

    def fetch_weights(self) -> None:  # a late joiner (or a lost publication) catches up
        self._load(self._fetch())

    def _load(self, raw: bytes | None) -> None:
        if raw is not None and (msg := self.decoder(raw, Weights, source="weights")) is not None:
            self.actor.load(msg)

    def step(self, timeout: float = 0.05) -> None:
        try:
            tag, key, query = self.inbox.get(timeout=timeout)
        except queue.Empty:
            self.poll_weights()
            return
        if tag == "weights":  # loaded now, unless a query waits: answered first
            if self.inbox.empty():
                self.poll_weights()
            return
        query.reply(encode(self.answer(tag, key, query.payload)))
        if self.inbox.empty():  # weights that came meanwhile (~1 ms to load: after the answer)
            self.poll_weights()

    def answer(self, tag: str, key: str, payload: bytes) -> ActReply | ScoreReply:
        actor = self.actor
        kind, reply_type = (ActRequest, ActReply) if tag == "act" else (ScoreRequest, ScoreReply)
        req = self.decoder(payload, kind, source=key)
        if req is None:
            return reply_type(self.robot, -1, None, actor.version, "malformed")
        deadline, asked = time.monotonic() + VERSION_WAIT_S, time.monotonic()
        if req.min_version > 0:  # lockstep: published just before the ack; realtime
            self.poll_weights()  # (no minimum) answers first and loads them after the reply
        while actor.version < req.min_version and time.monotonic() < deadline:
            if self.stop.is_set():
                break
            time.sleep(0.0002)
            self.poll_weights()
            if time.monotonic() - asked > 1.0:  # a lost publication: ask the learner
                asked = time.monotonic()
                self.fetch_weights()
        if actor.version < req.min_version:
            error = f"weights version {actor.version} < requested {req.min_version}"
            return reply_type(self.robot, req.seq, None, actor.version, error)
        return actor.act(req) if tag == "act" else actor.score(req)


def serve(args: Any) -> int:
    spec = resolve_run(args, "actor")
    setup_logging(args.log_level, spec.name)
    torch.set_num_threads(max(1, args.threads))
    obs_dim, act_dim, _, env = env_dims(spec.run)
    env.close()
    actor = Actor(spec, args.role, obs_dim, act_dim)
    keys, stop, decoder = Keys(args.robot, args.prefix), install_stop(), Decoder()
    bus = open_bus(args, spec.name, keys)
    try:
        inbox: queue.Queue = queue.Queue()
        latest = bus.subscribe_latest(keys.weights(args.role), inbox, "weights")
        bus.queryable(keys.act(args.role), inbox, "act")
        if args.role == "reset":
            bus.queryable(keys.score(), inbox, "score")
        beat = Beat(bus, keys, spec)
        fetch = lambda: bus.request(keys.weights(args.role), b"", timeout=2.0, stop=stop)  # noqa: E731
        server = Server(actor, args.robot, inbox, latest, fetch, decoder, stop)
        server.fetch_weights()
        log.info("serving %s actions (weights version %d)", args.role, actor.version)
        quiet_gc()
        while not stop.is_set():
            stats = {
                "weights_version": actor.version,
                "served": actor.served,
                "dropped": decoder.total,
                "rejected_weights": actor.rejected_weights,
            }
            beat.tick(stats)
            server.step()
    finally:
        bus.close()
    log.info("stopped (%d requests served, weights version %d)", actor.served, actor.version)
    return 0
