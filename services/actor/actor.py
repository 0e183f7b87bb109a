"""The actor of one role, without the bus: the newest weights its learner published, answering
action queries (and, for the reset role, the early-abort score R(s, a) of Eq. 8 from the target
critics). The service (service.py) feeds `Server` its inbox.

Builds the same agent as the learner (same config and seed: version 0 is identical on both
sides without a transfer) on the CPU, keeps the newest `Weights` (a ring of 1: latest wins; a
query on start fetches them from the learner for a late joiner) and acts from the agent's acting
generator. A request may ask for weights ≥ `min_version` (lockstep): it waits for them, bounded.
Every reply carries the weights version that produced it. A realtime query (no minimum) that
finds new weights waiting is answered first and they are loaded after it (the ~1 ms load is off
that query's path; a second query right behind it, the noisy retry's score, may still wait for
the load); a lockstep one loads them first.
"""

from __future__ import annotations

import logging
import queue
import time
from typing import Any

import numpy as np

from shared.rl.agents import make_agent
from shared.srrl.wiring import abort_score
from shared.transport.messages import (
    ActReply,
    ActRequest,
    Decoder,
    ScoreReply,
    ScoreRequest,
    Weights,
    encode,
)

log = logging.getLogger("srrl.actor")

VERSION_WAIT_S = 30.0  # lockstep: how long a request waits for the weights it asks for


class Actor:
    """The role's acting agent and its weights version."""

    def __init__(self, spec: Any, role: str, obs_dim: int, act_dim: int, robot: str):
        cfg = spec.agent(role).model_copy(update={"device": "cpu"})
        seed = spec.run.seed + (1 if role == "reset" else 0)  # as the in-process trainer
        self.agent = make_agent(cfg, obs_dim, act_dim, seed)
        self.role, self.digest, self.robot = role, spec.digest, robot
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
            return self.refusal(ActReply, req.seq, f"obs shape {req.obs.shape}", req.robot)
        self.served += 1
        action = self.agent.act(np.array(req.obs))
        return ActReply(robot=req.robot, seq=req.seq, action=action, version=self.version)

    def score(self, req: ScoreRequest) -> ScoreReply:
        if req.obs.shape != (self.agent.obs_dim,) or req.action.shape != (self.agent.act_dim,):
            return self.refusal(ScoreReply, req.seq, "obs or action shape", req.robot)
        self.served += 1
        value = abort_score(self.agent, req.obs, req.action, self.lnt_max_return)
        return ScoreReply(robot=req.robot, seq=req.seq, score=value, version=self.version)

    def refusal(self, reply_type: type, seq: int, error: str,
                robot: str | None = None) -> ActReply | ScoreReply:  # fmt: skip
        """An answer without an action or score: the supervisor holds the robot (never a guess)."""
        empty = {"action": None} if reply_type is ActReply else {"score": None}
        robot = robot or self.robot
        return reply_type(robot=robot, seq=seq, version=self.version, error=error, **empty)


class Server:
    """The actor's main loop, one inbox item at a time: weights wake-ups and queries."""

    def __init__(self, actor: Actor, inbox: queue.Queue, latest: Any, fetch: Any,
                 decoder: Decoder, stop: Any):  # fmt: skip
        self.actor, self.inbox, self.decoder, self.stop = actor, inbox, decoder, stop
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
            return actor.refusal(reply_type, -1, "malformed")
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
            return actor.refusal(reply_type, req.seq, error, req.robot)
        return actor.act(req) if tag == "act" else actor.score(req)
