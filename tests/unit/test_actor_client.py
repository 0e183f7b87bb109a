"""ActorClient (services/supervisor/actor_client.py): only a fitting answer in time is taken."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from supervisor_fakes import (
    KEYS,
    NEVER,
    FakeBus,
    FakePending,
    act_reply,
    all_up,
    score_reply,
)

from services.supervisor.actor_client import ActorClient
from services.supervisor.robot_link import NoReply, Stopped
from services.supervisor.wiring import Wiring
from shared.transport.messages import ActRequest, Decoder, ScoreRequest, decode

OBS = np.array([0.1, 0.2, 0.3], np.float32)


def make(answer, lockstep=False, key=None):
    """A client whose queries on `key` are answered by `answer(request bytes)`."""
    bus, peers = FakeBus(), all_up()
    bus.answer[key or KEYS.act("forward")] = answer
    client = ActorClient(Wiring(bus, KEYS, peers, Decoder(), threading.Event(), lockstep), 0.05, 2)
    return client, bus, peers


def reply_with(action, version=5, seq=None, **fields):
    return lambda raw: act_reply(
        decode(raw, ActRequest).seq if seq is None else seq, action, version, **fields
    )


def test_a_fitting_answer_gives_the_clipped_action_and_its_version():
    client, bus, _ = make(reply_with([2.0, -0.5], version=5))
    action, version = client.act("forward", OBS, min_version=3)
    assert action.dtype == np.float32 and list(action) == [1.0, -0.5] and version == 5
    (key, raw, timeout), *_ = bus.asked
    req = decode(raw, ActRequest)
    assert (key, timeout) == ("srrl/r0/actor/forward/act", pytest.approx(0.1))  # 2 periods
    assert (req.robot, req.seq, req.role, req.min_version) == ("r0", 1, "forward", 3)
    assert np.array_equal(req.obs, OBS) and client.missed == 0
    assert make(reply_with([0, 0]), lockstep=True)[0].timeout == 60.0


@pytest.mark.parametrize(
    ("answer", "why"),
    [
        (reply_with(None, error="no weights yet"), "forward actor: no weights yet"),
        (reply_with([0.0, 0.0], seq=7), "forward actor: answered request 7, not 1"),
        (reply_with([0.0, 0.0], robot="r1"), "forward actor: answered request 1, not 1"),
        (reply_with([0.0, 0.0], version=2), "forward actor: weights 2 older than 3"),
        (lambda raw: None, "forward actor: no answer"),
        (lambda raw: b"\xc1garbage", "forward actor: no answer"),
        (reply_with(None), "forward actor sent no action"),
        (reply_with([0.0, 0.0, 0.0]), "forward actor sent no action"),  # not act_dim
    ],
)
def test_anything_but_a_fitting_answer_is_no_reply_and_counted(answer, why):
    client, _, _ = make(answer)
    with pytest.raises(NoReply) as err:
        client.act("forward", OBS, min_version=3)
    assert str(err.value) == why
    assert client.missed == 1
    with pytest.raises(NoReply):
        client.act("forward", OBS, min_version=3)
    assert client.missed == 2 and client.seq == 2  # each request counted once


def test_a_stop_while_waiting_is_stopped_not_a_miss():
    client, _, _ = make(lambda raw: FakePending(None, NEVER), lockstep=True)
    threading.Timer(0.05, client.stop.set).start()
    t0 = time.monotonic()
    with pytest.raises(Stopped):
        client.act("forward", OBS)
    assert time.monotonic() - t0 < 1.0 and client.missed == 0


@pytest.mark.parametrize(("role", "other"), [("forward", "reset"), ("reset", "forward")])
def test_a_killed_actor_is_given_up_on_when_its_token_goes(role, other):
    pending = FakePending(None, NEVER)
    client, _, peers = make(lambda raw: pending, lockstep=True, key=KEYS.act(role))
    threading.Timer(0.05, peers.on_alive, (f"actor-{role}-r0", False)).start()
    with pytest.raises(NoReply, match="no answer"):
        client.act(role, OBS)
    assert client.missed == 1
    (stop, give_up), *_ = pending.waits
    assert stop is client.stop and give_up()  # gone: the actor of this role and robot
    peers.on_alive(f"actor-{role}-r0", True)
    assert not give_up()
    peers.on_alive(f"actor-{other}-r0", False)
    assert not give_up()  # the other role's actor is not the one asked


def test_the_reset_role_asks_its_own_actor():
    client, bus, _ = make(reply_with([0.1, 0.1], version=9), key=KEYS.act("reset"))
    action, version = client.act("reset", OBS)
    assert (
        list(action) == pytest.approx([0.1, 0.1])
        and version == 9
        and bus.asked[0][0] == "srrl/r0/actor/reset/act"
    )
    assert decode(bus.asked[0][1], ActRequest).role == "reset"


def test_score_answers_and_failures():
    answers = iter([0.75, None, 0.5])

    def answer(raw):
        req = decode(raw, ScoreRequest)
        return score_reply(req.seq, next(answers), version=4)

    client, bus, _ = make(answer, key=KEYS.score())
    action = np.array([0.5, -0.5], np.float32)
    assert client.score(OBS, action, min_version=4) == 0.75
    req = decode(bus.asked[0][1], ScoreRequest)
    assert (bus.asked[0][0], req.seq, req.min_version) == ("srrl/r0/actor/reset/score", 1, 4)
    assert np.array_equal(req.action, action) and np.array_equal(req.obs, OBS)
    with pytest.raises(NoReply, match="reset actor sent no score"):
        client.score(OBS, action, min_version=4)
    assert client.missed == 1
    with pytest.raises(NoReply, match="weights 4 older than 5"):
        client.score(OBS, action, min_version=5)
    assert client.missed == 2


def test_one_numbering_for_both_kinds_and_a_restart_goes_on_from_it():
    client, bus, _ = make(reply_with([0.0, 0.0]))
    bus.answer[KEYS.score()] = lambda raw: score_reply(decode(raw, ScoreRequest).seq, 0.5)
    client.act("forward", OBS)
    client.score(OBS, np.zeros(2, np.float32))
    client.act("forward", OBS)
    assert [decode(raw, ActRequest, ScoreRequest).seq for _, raw, _ in bus.asked] == [1, 2, 3]
    assert client.state_dict() == {"req_seq": 3}
    again, bus2, _ = make(reply_with([0.0, 0.0]))
    again.load_state_dict({"req_seq": 3})
    again.act("forward", OBS)
    assert decode(bus2.asked[0][1], ActRequest).seq == 4
