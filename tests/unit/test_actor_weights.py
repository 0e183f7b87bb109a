"""The actor keeps the newest weights: ordered by (learner incarnation, version), so that a
learner restarted from an older checkpoint is followed at once (not only once it passes the
version the actor held), and a late copy from an earlier incarnation is ignored. Its loop
answers a realtime query before it loads weights that came meanwhile; a lockstep one after."""

from __future__ import annotations

import queue
import threading

import numpy as np
import pytest

from services.actor.actor import Actor, Server
from services.learner.learner import Learner
from shared.runtime.flags import service_parser, spec_of
from shared.runtime.service import env_dims
from shared.transport.messages import ActReply, ActRequest, Decoder, Weights, decode, encode

pytestmark = pytest.mark.timeout(120)


def spec_and_dims(role: str):
    flags = ["--role", role, "--profile", "small", "--seed", "3", "--pacing", "realtime"]
    spec = spec_of(service_parser("t", "t", role=True).parse_args(flags), "actor")
    dims = env_dims(spec.run)
    obs_dim, act_dim = dims.obs_dim, dims.act_dim
    return spec, obs_dim, act_dim


def weights_of(learner: Learner, version: int) -> Weights:
    for p in learner.agent.nets["actor"].parameters():  # distinct weights per version
        p.data.fill_(float(version) / 1000.0)
    learner.agent.updates = version
    return decode(learner.weights("r0"), Weights)


def first_param(actor: Actor) -> float:
    return float(next(actor.agent.nets["actor"].parameters()).detach().flatten()[0])


def test_actor_follows_a_restarted_learner_and_ignores_stale_copies():
    spec, obs_dim, act_dim = spec_and_dims("forward")
    actor = Actor(spec, "forward", obs_dim, act_dim, "r0")
    old = Learner(spec, "forward", obs_dim, act_dim, "cpu", incarnation=1_000)
    actor.load(weights_of(old, 500))
    assert (actor.incarnation, actor.version) == (1_000, 500)
    actor.load(weights_of(old, 400))  # a late copy of the same learner: ignored
    assert actor.version == 500 and np.isclose(first_param(actor), 0.5)

    new = Learner(spec, "forward", obs_dim, act_dim, "cpu", incarnation=2_000)
    actor.load(weights_of(new, 300))  # restarted from its checkpoint at 300: followed at once
    assert (actor.incarnation, actor.version) == (2_000, 300)
    assert np.isclose(first_param(actor), 0.3)

    actor.load(weights_of(old, 900))  # the dead learner's last publication, arriving late
    assert (actor.incarnation, actor.version) == (2_000, 300)
    actor.load(weights_of(new, 301))
    assert actor.version == 301 and actor.rejected_weights == 0


def test_refused_weights_leave_the_incarnation_unchanged():
    spec, obs_dim, act_dim = spec_and_dims("forward")
    actor = Actor(spec, "forward", obs_dim, act_dim, "r0")
    learner = Learner(spec, "forward", obs_dim, act_dim, "cpu", incarnation=7)
    msg = weights_of(learner, 10)
    tensors = {"actor.nope": np.zeros(2, np.float32)}
    bad = Weights(msg.robot, msg.seq, msg.role, msg.version, tensors, msg.config_digest, 7)
    actor.load(bad)
    assert actor.rejected_weights == 1 and (actor.incarnation, actor.version) == (0, 0)


class FakeQuery:
    def __init__(self, payload: bytes):
        self.payload, self.replies = payload, []

    def reply(self, raw: bytes) -> None:
        self.replies.append(decode(raw, ActReply))


def server_with_waiting_weights(min_version: int):
    """An actor at version 0; in its inbox a weights wake-up (version 5 waiting) and then an
    action query asking for at least `min_version`."""
    spec, obs_dim, act_dim = spec_and_dims("forward")
    actor = Actor(spec, "forward", obs_dim, act_dim, "r0")
    learner = Learner(spec, "forward", obs_dim, act_dim, "cpu", incarnation=1)
    slot = [encode(weights_of(learner, 5))]
    latest = lambda: slot.pop() if slot else None  # noqa: E731  (a ring of 1)
    obs = np.zeros(obs_dim, np.float32)
    query = FakeQuery(encode(ActRequest("r0", 1, "forward", obs, min_version)))
    inbox: queue.Queue = queue.Queue()
    inbox.put(("weights", "k/weights", None))
    inbox.put(("act", "k/act", query))
    server = Server(actor, inbox, latest, lambda: None, Decoder(), threading.Event())
    return server, query


def test_realtime_query_is_answered_before_waiting_weights_are_loaded():
    server, query = server_with_waiting_weights(min_version=0)
    server.step()  # the wake-up: a query waits behind it, so nothing is loaded yet
    assert server.actor.version == 0
    server.step()  # the query: answered with the weights held, then the new ones loaded
    assert [r.version for r in query.replies] == [0] and query.replies[0].action is not None
    assert server.actor.version == 5


def test_lockstep_query_loads_the_weights_it_asks_for_first():
    server, query = server_with_waiting_weights(min_version=5)
    server.stop.set()  # the version wait gives up at once: only the load-first poll can load
    server.step()
    server.step()
    assert [r.version for r in query.replies] == [5] and query.replies[0].error is None


def test_weights_alone_are_loaded_at_once():
    server, _ = server_with_waiting_weights(min_version=0)
    server.inbox.get_nowait(), server.inbox.get_nowait()
    server.inbox.put(("weights", "k/weights", None))
    server.step()
    assert server.actor.version == 5
