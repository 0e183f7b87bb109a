"""Control (services/supervisor/control.py): the operator's gate around the shared SRRL loop."""

from __future__ import annotations

import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest
from supervisor_fakes import (
    KEYS,
    FakeActors,
    FakeBus,
    FakeLearners,
    FakeRobot,
    all_up,
    up,
    wait_for,
)

from services.supervisor.actor_client import ActorClient
from services.supervisor.backend import RemoteBackend
from services.supervisor.control import Control
from services.supervisor.learner_feed import LearnerFeed
from services.supervisor.operator import Operator
from services.supervisor.robot_link import RobotLink
from services.supervisor.wiring import Wiring
from shared.srrl import Role
from shared.srrl.config import SRRLRunConfig
from shared.srrl.loop import SRRLLoop
from shared.storage.audit import AuditLog
from shared.storage.metrics import StepLines
from shared.transport.messages import Decoder

ACTOR = "actor-forward-r0"


class Record:
    """A status board, heartbeat, latency histogram, metrics writer or snapshots: every call is
    recorded as (name, *args, kwargs)."""

    def __init__(self) -> None:
        self.calls: list[tuple] = []
        self.failures = 0  # as Snapshots
        self.latency = self  # as Metrics: prom.latency.observe

    def __getattr__(self, name: str):
        return lambda *args, **kw: self.calls.append((name, *args, kw)) or True

    def names(self, name: str) -> list[tuple]:
        return [c for c in self.calls if c[0] == name]


@pytest.fixture
def make(tmp_path):
    feeds = []

    def build(lockstep=False, auto_ack=False, violate_at=(), requested=0):
        bus, peers, stop, dec = FakeBus(), all_up(), threading.Event(), Decoder()
        robot, actors = FakeRobot(bus, violate_at=set(violate_at)), FakeActors(bus)
        learners = FakeLearners(bus)
        op = Operator("r0", AuditLog(tmp_path / "audit.jsonl"), auto_ack)
        wiring = Wiring(bus, KEYS, peers, dec, stop, lockstep)
        link = RobotLink(wiring, 0.05, lambda: op.stopped is None)
        client = ActorClient(wiring, 0.05, 2)
        feed = LearnerFeed(wiring, tmp_path / "outbox")
        feeds.append(feed)
        backend = RemoteBackend(link, client, feed, lockstep)
        run = SRRLRunConfig(steps=100, abort_min_reset_steps=10**6)
        loop = SRRLLoop(run, 2, 0, False, backend)
        first = link.start(1, 0)
        loop.start(np.array(first.obs), first.info)
        for _ in range(requested):  # in the audit log, after the checkpoint this run is at
            op.request_hard_reset("forward_violation", 0)
        board, beat, prom, metrics, snaps = (Record() for _ in range(5))
        lines = StepLines(metrics, run, loop.machine.counters)
        control = Control(loop, backend, peers, board, op, beat, lines, prom, (dec,), stop, snaps)
        return SimpleNamespace(
            control=control, loop=loop, robot=robot, actors=actors, op=op, peers=peers,
            stop=stop, feed=feed, backend=backend, board=board, beat=beat, prom=prom,
            metrics=metrics, snaps=snaps, learners=learners,
        )  # fmt: skip

    yield build
    for feed in feeds:
        feed.close()


def start(w, max_steps: int) -> threading.Thread:
    thread = threading.Thread(target=w.control.run, args=(max_steps,), daemon=True)
    thread.start()
    return thread


def finish(w, thread: threading.Thread) -> None:
    thread.join(10.0)
    if thread.is_alive():
        w.stop.set()
        thread.join(5.0)
        pytest.fail("Control.run did not end")


def hard_reset_lines(w) -> list[tuple]:
    return [c for c in w.metrics.names("write") if c[1] == "hard_reset"]


def held_still(w, kinds: list[str], wait: float = 0.2) -> None:
    """The robot got `kinds` and nothing more while held."""
    wait_for(lambda: w.robot.kinds == kinds)
    time.sleep(wait)
    assert w.robot.kinds == kinds


def test_a_stop_holds_the_robot_and_nothing_steps_until_resume(make):
    w = make()
    w.op.stop("lunch", "alice")
    thread = start(w, 3)
    held_still(w, ["start", "hold"])
    assert w.loop.steps == 0 and w.actors.requests == []  # not even an action is asked for
    assert len(w.beat.calls) >= 2  # the heartbeat goes on while held (every 50 ms)
    w.robot.held_obs = np.array([5.0, 5.0, 5.0], np.float32)  # someone moved it meanwhile
    w.op.resume("alice")
    finish(w, thread)
    assert w.robot.kinds == ["start", "hold", "hold", "step", "step", "step"]
    assert w.loop.steps == 3
    assert list(w.actors.requests[0].obs) == [5.0, 5.0, 5.0]  # on from its state at the resume
    assert [c[1] for c in w.board.names("record")] == [1, 2, 3]
    assert len(w.snaps.names("tick")) == 3
    shown = [c[1] for c in w.board.names("update_loop") if "steps" in c[1]]
    assert shown[-1] == {"steps": 3, "mode": "forward"}
    seen = [c[1] for c in w.prom.names("observe")]  # each sample of the robot link once
    assert seen == [ms / 1e3 for ms in w.backend.robot.latency_ms] and len(seen) >= 2


def test_a_hard_reset_holds_the_robot_until_an_operator_acks_it(make):
    w = make(violate_at={2})
    thread = start(w, 3)
    wait_for(lambda: w.op.pending())
    held_still(w, ["start", "step", "step", "hold"], 0.1)
    assert w.loop.machine.role is Role.HOLD and w.loop.steps == 2
    assert len(w.snaps.names("now")) == 1  # HOLD on disk before the request
    (hr,) = w.op.pending()
    assert (hr["id"], hr["cause"], hr["step"]) == ("r0-1", "forward_violation", 2)
    acker = threading.Thread(target=w.op.ack, args=("r0-1", "alice"))
    acker.start()
    finish(w, thread)
    acker.join()
    assert w.robot.kinds == ["start", "step", "step", "hold", "reset", "step"]
    assert w.loop.steps == 3 and w.loop.machine.counters.hard_resets == 1
    ((_, kind, step, values),) = hard_reset_lines(w)
    assert (kind, step, values["id"], values["cause"]) == ("hard_reset", 2, "r0-1", hr["cause"])
    assert (values["by"], values["auto"]) == ("alice", False) and values["waited_s"] >= 0.1


def test_with_auto_ack_a_hard_reset_goes_on_at_once(make):
    w = make(auto_ack=True, violate_at={1})
    finish(w, start(w, 2))
    assert w.robot.kinds == ["start", "step", "hold", "reset", "step"] and w.loop.steps == 2
    ((_, kind, step, values),) = hard_reset_lines(w)
    assert (kind, step, values["by"], values["auto"]) == ("hard_reset", 1, "auto-ack", True)
    assert w.op.pending() == [] and w.op.resets["r0-1"].state == "done"


@pytest.mark.parametrize("auto_ack", [True, False])
def test_a_hard_reset_at_the_last_step_is_requested_not_waited_for(make, auto_ack):
    """The machine counts the last step's hard reset (summary.json says it, as the in-process
    trainer's does): the audit log and the API must list it too. The run still ends: with
    --auto-ack it is done at once, else it stays pending for a person."""
    w = make(auto_ack=auto_ack, violate_at={2})
    finish(w, start(w, 2))
    assert w.loop.steps == 2 and w.loop.machine.role is Role.HOLD
    assert w.robot.kinds == ["start", "step", "step", "hold"]  # no reset: the run is over
    assert w.loop.machine.counters.hard_resets == len(w.op.resets) == 1
    hr = w.op.resets["r0-1"]
    assert (hr.cause, hr.step, hr.state) == (
        "forward_violation",
        2,
        "done" if auto_ack else "pending",
    )
    events = [e["event"] for e in w.op.audit.entries()]
    assert events == ["hard_reset_requested", "hard_reset_acked"][: 2 if auto_ack else 1]
    assert len(hard_reset_lines(w)) == int(auto_ack)  # metrics.jsonl: the acknowledged ones
    assert len(w.snaps.names("now")) == 1  # HOLD on disk before the request


def test_lockstep_update_lines_count_the_steps_own_updates(make):
    """The `update` line at step N counts the learners' updates after step N's (the in-process
    trainer's does): its acks are waited for first, not only before the next action."""
    w = make(lockstep=True, auto_ack=True)
    every = w.loop.run.log_every
    finish(w, start(w, 2 * every))
    progress = [(c[1], c[3]) for c in w.metrics.names("progress")]
    assert [step for step, _ in progress] == [every, 2 * every]
    done = sum(w.learners.version.values())  # (a fake learner: one update per trained step)
    assert progress[-1][1] == done > 0


def kill_actor_on_first_request(w) -> None:
    def answers(req) -> bool:
        if len(w.actors.requests) == 1:
            w.peers.on_alive(ACTOR, False)  # killed while asked: no answer
            return False
        return True

    w.actors.answers = answers


def test_realtime_no_reply_holds_until_the_actor_is_back_not_the_learner(make):
    w = make()
    kill_actor_on_first_request(w)
    w.peers.on_alive("learner-forward", False)
    thread = start(w, 2)
    held_still(w, ["start", "hold"])
    assert w.loop.steps == 0 and w.backend.missed == 1
    up(w.peers, ACTOR, pid=500)
    finish(w, thread)
    assert w.robot.kinds == ["start", "hold", "hold", "step", "step"]  # its state, then on
    assert w.loop.steps == 2 and len(w.actors.requests) == 3
    assert w.peers.missing() == ["learner-forward"]  # the robot never waited for it


def test_lockstep_no_reply_holds_until_the_learner_is_back_too(make):
    w = make(lockstep=True)
    kill_actor_on_first_request(w)
    w.peers.on_alive("learner-forward", False)
    thread = start(w, 2)
    held_still(w, ["start", "hold"])
    up(w.peers, ACTOR, pid=500)
    held_still(w, ["start", "hold"])  # still waiting: lockstep needs its learner
    assert w.loop.steps == 0 and len(w.actors.requests) == 1
    up(w.peers, "learner-forward", pid=501)
    finish(w, thread)
    assert w.robot.kinds == ["start", "hold", "hold", "step", "step"] and w.loop.steps == 2
    assert w.feed.expected["forward"] == 1  # trained messages were acked


def test_a_restarted_sim_is_started_again_before_going_on(make):
    w = make()
    kill_actor_on_first_request(w)
    thread = start(w, 1)
    held_still(w, ["start", "hold"], 0.05)
    up(w.peers, "sim-r0", pid=900)  # the sim was restarted meanwhile
    up(w.peers, ACTOR, pid=500)
    finish(w, thread)
    assert w.robot.kinds == ["start", "hold", "start", "step"]
    assert w.robot.received[2].n_examples == 0 and w.backend.robot.pid == 900


def test_a_stop_between_the_action_request_and_the_step_drops_the_decision(make):
    w = make()

    def answers(req) -> bool:
        if len(w.actors.requests) == 1:
            w.op.stop("mid-decision", "bob")  # pressed while the actor computes
        return True

    w.actors.answers = answers
    thread = start(w, 1)
    held_still(w, ["start", "hold"])
    assert w.loop.steps == 0 and w.feed.outbox["forward"].last == 0  # nothing stored
    w.op.resume("bob")
    finish(w, thread)
    assert w.robot.kinds == ["start", "hold", "hold", "step"] and len(w.actors.requests) == 2
    assert w.loop.steps == 1 and w.feed.outbox["forward"].last == 1


@pytest.mark.parametrize("where", ["stopped", "hard_reset", "process_gone", "driving"])
def test_a_shutdown_ends_run_wherever_it_waits(make, where):
    w = make(violate_at={1} if where == "hard_reset" else ())
    if where == "stopped":
        w.op.stop("lunch", "alice")
    if where == "process_gone":
        kill_actor_on_first_request(w)
    thread = start(w, 10**6)
    if where == "driving":
        wait_for(lambda: w.loop.steps >= 5)
    else:
        wait_for(lambda: "hold" in w.robot.kinds)
    w.stop.set()
    thread.join(2.0)
    assert not thread.is_alive()
    if where != "driving":
        assert w.robot.kinds[-1] == "hold" and "reset" not in w.robot.kinds
        assert hard_reset_lines(w) == []


def test_a_hard_reset_requested_after_the_checkpoint_is_waited_for_and_the_next_one_asked(make):
    """The supervisor restarted from a checkpoint older than its last hard-reset request (that
    request's checkpoint write had failed): the audit log has it pending while the machine drives
    on. The robot is held until an operator acknowledges it, and the machine's next hard reset
    is asked anew — it was taken for the old one (acknowledged: no human) before."""
    w = make(violate_at={2}, requested=1)
    assert w.loop.machine.role is not Role.HOLD and len(w.op.pending()) == 1
    thread = start(w, 3)
    held_still(w, ["start", "hold"])
    w.robot.held_obs = np.array([5.0, 5.0, 5.0], np.float32)  # put back by hand
    w.op.ack("r0-1", "alice")
    wait_for(lambda: len(w.op.pending()) == 1 and w.op.pending()[0]["id"] == "r0-2")
    assert list(w.actors.requests[0].obs) == [5.0, 5.0, 5.0]
    assert w.robot.kinds == ["start", "hold", "hold", "step", "step", "hold"]  # held again
    w.op.ack("r0-2", "bob")
    finish(w, thread)
    assert w.loop.steps == 3 and [h["id"] for h in w.op.listing()] == ["r0-1", "r0-2"]
