"""RobotLink (services/supervisor/robot_link.py) over a fake bus: commands, answers, resends."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from supervisor_fakes import KEYS, FakeBus, FakeRobot, FakeWatch, all_up, beat, commands, obs_bytes

from services.supervisor import robot_link
from services.supervisor.robot_link import NoReply, RobotLink, Stopped
from services.supervisor.wiring import Wiring
from shared.transport.messages import Decoder

SIM = "sim-r0"  # its pid is 100 (all_up)


def make(lockstep=False, matching=True):
    bus, peers, stop, watch = FakeBus(), all_up(), threading.Event(), FakeWatch()
    bus.matching[KEYS.cmd()] = matching
    robot = FakeRobot(bus)
    link = RobotLink(Wiring(bus, KEYS, peers, Decoder(), stop, lockstep), 0.05, watch=watch)
    return link, robot, bus.pubs[KEYS.cmd()], peers, watch


def test_commands_are_numbered_and_each_gets_its_observation():
    link, robot, pub, _, watch = make()
    assert link.timeout == 0.5
    robot.deadman = 4
    assert link.command("hold").seq == 1
    seq = link.send("step", action=np.array([0.5, -1.0], np.float32))
    obs = link.wait(seq)
    assert (seq, obs.seq, obs.kind, list(obs.obs)) == (2, 2, "step", [2.0, 2.0, 2.0])
    sent = commands(pub)
    assert [(c.seq, c.kind, c.robot) for c in sent] == [(1, "hold", "r0"), (2, "step", "r0")]
    assert list(sent[1].action) == [0.5, -1.0]
    assert watch.calls == ["commanded", "commanded", "driving"]  # driving: after a step only
    assert (link.deadman, link.missed) == (4, 0)
    assert pub.kind == "control" and make(lockstep=True)[0].timeout == 5.0


def test_stale_foreign_and_malformed_observations_are_skipped():
    link, robot, _, _, _ = make()
    robot.silent = 1
    link.inbox.put((None, KEYS.obs(), obs_bytes(0)))  # an older command's
    link.inbox.put((None, KEYS.obs(), obs_bytes(1, robot="r1")))  # another robot's
    link.inbox.put((None, KEYS.obs(), b"\x00garbage"))
    link.inbox.put((None, KEYS.obs(), obs_bytes(1, reward=0.75)))
    seq = link.send("step", action=np.zeros(2, np.float32))
    obs = link.wait(seq)
    assert (obs.seq, obs.robot, obs.reward, link.missed) == (1, "r0", 0.75, 0)
    assert link.decoder.total == 1 and link.inbox.empty()


def test_an_unanswered_command_is_resent_with_the_same_bytes():
    link, robot, pub, _, watch = make()
    robot.silent = 1  # the first copy is lost
    t0 = time.monotonic()
    obs = link.command("step", action=np.ones(2, np.float32))
    assert 0.45 < time.monotonic() - t0 < 2.0  # one timeout of max(0.5, 4 dt)
    assert obs.seq == 1 and len(pub.sent) == 2 and pub.sent[0] == pub.sent[1]
    assert link.missed == 1 and link.seq == 1
    assert watch.calls == ["commanded", "commanded", "driving"]


def test_no_reply_when_the_driver_is_gone():
    link, robot, pub, peers, _ = make()
    robot.silent = 10
    peers.on_alive(SIM, False)
    with pytest.raises(NoReply, match="sim-r0 is gone"):
        link.command("step", action=np.zeros(2, np.float32))
    assert len(pub.sent) == 1 and link.missed == 1  # not resent into the void


def test_a_restarted_driver_raises_no_reply_then_restart_starts_it_again():
    link, robot, pub, peers, _ = make()
    first = link.start(seed=7, n_examples=3)
    assert first.kind == "start" and link.pid == 100 and not link.restarted()
    beat(peers, SIM, pid=200)  # a new process behind the same name
    assert link.restarted()
    robot.silent = 1
    with pytest.raises(NoReply, match="restarted"):
        link.command("step", action=np.zeros(2, np.float32))
    robot.silent = 1  # a `start` is resent, not refused, to a restarted driver
    obs = link.restart()
    assert obs is not None and obs.seq == 3 and link.pid == 200 and not link.restarted()
    sent = commands(pub)
    assert [(c.seq, c.kind) for c in sent] == [
        (1, "start"),
        (2, "step"),
        (3, "start"),
        (3, "start"),
    ]
    assert (sent[0].seed, sent[0].n_examples, sent[3].seed, sent[3].n_examples) == (7, 3, 7, 0)


def test_without_a_subscribed_robot_nothing_is_sent():
    link, _, pub, _, _ = make(matching=False)
    with pytest.raises(NoReply, match="no robot is subscribed"):
        link.send("step", action=np.zeros(2, np.float32))
    assert pub.sent == [] and pub.waited == [(0.5, link.stop)]
    assert link.hold() is None  # a hold swallows it: the caller goes on holding


def test_a_stop_while_waiting_raises_stopped_at_once():
    link, robot, _, _, _ = make()
    robot.silent = 10
    threading.Timer(0.05, link.stop.set).start()
    t0 = time.monotonic()
    with pytest.raises(Stopped):
        link.command("reset")
    assert time.monotonic() - t0 < 0.4 and link.missed == 0  # before the timeout
    assert link.hold() is None and link.restart() is None


def test_hold_now_waits_for_nothing_and_swallows_errors():
    link, robot, pub, _, _ = make()
    link.hold_now()
    assert pub.sent == []  # never started: there is nothing to hold
    link.start(1, 0)
    robot.silent = 10
    link.hold_now()
    assert [(c.seq, c.kind) for c in commands(pub)] == [(1, "start"), (2, "hold")]
    pub.fail = True
    link.hold_now()  # the session is gone: still no exception on the way out
    assert link.seq == 3


def test_hold_and_reset_report_the_robot_state():
    link, robot, _, _, _ = make()
    held = link.hold()
    assert held is not None and list(held.obs) == [9.0, 9.0, 9.0]
    obs, info = link.reset()
    assert isinstance(obs, np.ndarray) and list(obs) == [2.0, 2.0, 2.0]
    assert info == {"in_reset_set": False} and robot.kinds == ["hold", "reset"]


def test_a_restored_link_numbers_after_the_snapshot_and_the_robot():
    link, _, _, _, _ = make()
    link.start(seed=7, n_examples=3)
    link.command("step", action=np.zeros(2, np.float32))
    state = link.state_dict()
    assert state == {"cmd_seq": 2, "start": [7, 3], "sim_pid": 100, "sim_epoch": 0}
    for robot_seq, after in ((5, 6), (1, 3)):  # the robot executed more / less than the snapshot
        again, _, pub, peers, _ = make()
        again.load_state_dict(state, robot_seq)
        assert (again.started, again.start_args, again.pid) == (True, (7, 3), 100)
        assert again.send("hold") == after and commands(pub)[0].seq == after
        assert not again.restarted()
        beat(peers, SIM, pid=101)
        assert again.restarted()
    before_epochs = {k: v for k, v in state.items() if k != "sim_epoch"}  # an older snapshot
    again, _, _, _, _ = make()
    again.load_state_dict(before_epochs, 0)
    assert again.epoch == 0 and not again.restarted()


def test_a_driver_after_an_outage_of_its_readings_is_started_again():
    """A ROS 2 driver whose readings were lost for `safety.outage_s` counts an epoch in its
    heartbeat and refuses steps: the same process, started again as if restarted, so that a
    step chosen before the outage never runs after it."""
    link, robot, pub, peers, _ = make()
    link.start(seed=7, n_examples=0)
    beat(peers, SIM, pid=100, epoch=1)  # the same process, a new epoch
    assert link.restarted()
    robot.silent = 1
    with pytest.raises(NoReply, match=r"needs a new start \(epoch 1: its readings were lost or"):
        link.command("step", action=np.zeros(2, np.float32))  # (not "restarted": the same pid)
    assert link.restart() is not None and link.epoch == 1 and not link.restarted()
    assert [c.kind for c in commands(pub)][-1] == "start"


def test_latency_runs_from_an_observation_to_the_next_step_command(monkeypatch):
    monkeypatch.setattr(robot_link, "LATENCIES_KEPT", 4)
    link, _, _, _, _ = make()
    link.command("step", action=np.zeros(2, np.float32))
    assert link.latency_ms == [] and link.latency_total == 0  # no observation before it
    time.sleep(0.02)
    link.command("step", action=np.zeros(2, np.float32))
    assert link.latency_total == 1 and 15.0 <= link.latency_ms[0] < 500.0
    link.command("hold")  # not a step: no latency, and the next step's neither (it stood)
    assert link.latency_total == 1
    for _ in range(5):
        link.command("step", action=np.zeros(2, np.float32))
    assert link.latency_total == 5 and len(link.latency_ms) == 3  # 5 > 4 kept: the oldest 2 go


def test_latency_is_the_control_path_only_not_a_hold_in_between():
    link, _, _, _, _ = make()
    link.command("step", action=np.zeros(2, np.float32))
    link.command("hold")  # the operator's Stop: the robot stands
    time.sleep(0.3)
    link.command("step", action=np.zeros(2, np.float32))
    assert link.latency_total == 0  # the held time is no control latency


def test_hold_now_tells_the_watchdog_the_robot_was_commanded():
    link, _, _, _, watch = make()
    link.start(1, 0)
    link.command("step", action=np.zeros(2, np.float32))
    assert watch.calls[-1] == "driving"
    link.hold_now()
    assert watch.calls[-1] == "commanded"  # its deadline no longer runs: no false stall


def test_no_step_passes_a_closed_operator_gate_a_hold_does():
    bus, peers, stop, watch = FakeBus(), all_up(), threading.Event(), FakeWatch()
    FakeRobot(bus)
    gate = {"open": True}
    wiring = Wiring(bus, KEYS, peers, Decoder(), stop, False)
    link = RobotLink(wiring, 0.05, lambda: gate["open"], watch)
    pub = bus.pubs[KEYS.cmd()]
    link.start(1, 0)
    gate["open"] = False  # the operator pressed Stop
    assert link.send("step", action=np.zeros(2, np.float32)) is None
    with pytest.raises(NoReply, match="operator"):
        link.command("step", action=np.zeros(2, np.float32))
    assert link.command("hold").kind == "hold"
    assert [c.kind for c in commands(pub)] == ["start", "hold"] and link.seq == 2
