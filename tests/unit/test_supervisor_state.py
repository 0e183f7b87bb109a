"""The supervisor's checkpoint (services/supervisor/snapshot.py) and its operator's restart from
the audit log: a restored loop goes on exactly as the original; pending hard resets stay
pending."""

from __future__ import annotations

import time

import numpy as np
from test_loop import Scripted  # tests/unit is on sys.path (no package)

from services.supervisor.operator import Operator
from services.supervisor.snapshot import Snapshots
from shared.srrl.config import SRRLRunConfig
from shared.srrl.loop import SRRLLoop
from shared.storage.audit import AuditLog


class Posed(Scripted):
    """Steps report a pose (so the loop keeps trajectories) and land in T now and then."""

    def step_robot(self, action):
        obs, reward, violated, _ = super().step_robot(action)
        info = {"pose": [float(self.n), 0.5, 0.0], "in_reset_set": self.n % 9 == 0}
        return obs, reward, violated, info


class NoBackend:
    def state_dict(self):
        return {"cmd_seq": 7}


def make(backend) -> SRRLLoop:
    run = SRRLRunConfig(steps=200, forward_step_limit=6, reset_step_limit=4)
    return SRRLLoop(run, 2, 3, False, backend)


def drive(loop: SRRLLoop, decisions: int) -> None:
    for _ in range(decisions):
        loop.step()


def test_a_restored_loop_goes_on_exactly_as_the_original(tmp_path):
    a_robot = Posed({5, 17, 30})
    a = make(a_robot)
    a.start(np.zeros(3, np.float32), {"in_reset_set": False, "pose": [0.0, 0.5, 0.0]})
    drive(a, 25)
    snaps = Snapshots(tmp_path, "r0")
    snaps.bind(a, NoBackend(), lambda: {"metrics_offset": 123}, every=10)
    assert snaps.now()
    snaps.close()
    state = Snapshots(tmp_path, "r0").load()  # through the file: plain data, no pickle
    assert state["backend"] == {"cmd_seq": 7} and state["metrics_offset"] == 123

    b_robot = Posed({5, 17, 30})
    b_robot.n = a_robot.n  # the robot is where it was
    b = make(b_robot)
    b.load_state_dict(state)
    assert b.machine.role is a.machine.role and b.steps == a.steps
    assert b.machine.counters.snapshot() == a.machine.counters.snapshot()
    a_robot.calls.clear()
    drive(a, 40)
    drive(b, 40)
    assert b_robot.calls == a_robot.calls  # the same actions, scores, stores, in order
    assert b.machine.counters.state_dict() == a.machine.counters.state_dict()
    assert b.rng.random() == a.rng.random()
    assert {r: list(t) for r, t in b.trajectories.items()} == {
        r: list(t) for r, t in a.trajectories.items()
    }
    assert any(a.trajectories.values())  # phases with poses were really kept
    c = a.machine.counters
    assert c.hard_resets >= 1 and c.resets_requested >= 1 and c.reset_steps >= 1  # every role


def test_periodic_snapshots_are_written_in_the_background(tmp_path):
    loop = make(Posed(set()))
    loop.start(np.zeros(3, np.float32), {"in_reset_set": False})
    snaps = Snapshots(tmp_path, "r0")
    snaps.bind(loop, NoBackend(), dict, every=10)
    for _ in range(35):
        loop.step()
        snaps.tick()
    snaps.close()
    assert snaps.saved_step == 30 and snaps.load()["steps"] == 30


def test_a_snapshot_that_cannot_be_written_is_counted_and_the_next_one_is(tmp_path, monkeypatch):
    """A value no checkpoint holds (here a lone surrogate in the backend's state), or any other
    error in the background writer: logged and counted, and the writer goes on."""
    import services.supervisor.snapshot as snapshot

    loop = make(Posed(set()))
    loop.start(np.zeros(3, np.float32), {"in_reset_set": False})
    snaps = Snapshots(tmp_path, "r0")
    backend = NoBackend()
    snaps.bind(loop, backend, dict, every=1)
    bad = {"cmd_seq": "\udc80"}
    monkeypatch.setattr(backend, "state_dict", lambda: bad)
    assert not snaps.now() and snaps.failures == 1  # TypeError: refused, counted
    real = snapshot.checkpoint.save

    def once(*args):  # an error nobody foresaw, in the writer thread
        monkeypatch.setattr(snapshot.checkpoint, "save", real)
        raise RuntimeError("a bug")

    monkeypatch.setattr(snapshot.checkpoint, "save", once)
    bad["cmd_seq"] = 7
    loop.step()
    snaps.tick()  # → the writer thread: RuntimeError
    for _ in range(200):
        if snaps.failures == 2:
            break
        time.sleep(0.01)
    assert snaps.failures == 2 and snaps._writer.is_alive()
    loop.step()
    snaps.tick()
    snaps.close()
    assert snaps.load()["steps"] == loop.steps == snaps.saved_step


def operator(path, auto_ack=False):
    return Operator("r0", AuditLog(path), auto_ack)


def test_the_operator_is_rebuilt_from_the_audit_log(tmp_path):
    path = tmp_path / "audit.jsonl"
    op = operator(path)
    first = op.request_hard_reset("forward_violation", 10)
    op.ack(first.id, "alice")
    second = op.request_hard_reset("reset_timeout", 50)
    op.stop("lunch", "bob")
    with open(path, "a") as f:
        f.write('{"event": "resume", "rob')  # torn by the crash: never confirmed
    again = operator(path)
    assert again.restore() == 4
    assert [h["id"] for h in again.pending()] == [second.id]
    assert again.resets[first.id].state == "done" and again.resets[first.id].acked_by == "alice"
    assert again.stopped is not None and again.stopped["reason"] == "lunch"
    assert again.last_request().id == second.id
    third = again.request_hard_reset("forward_violation", 80)
    assert third.id == "r0-3"  # numbering goes on


def test_the_time_stopped_is_rebuilt_and_a_second_stop_changes_nothing(tmp_path):
    path, t = tmp_path / "audit.jsonl", [1000.0]
    op = Operator("r0", AuditLog(path), False, clock=lambda: t[0], wall=lambda: t[0])
    op.stop("lunch", "bob")
    t[0] += 30.0
    op.stop("again", "carol")  # while stopped: the first Stop stands
    t[0] += 15.0
    op.resume("bob")
    op.stop("tea", "bob")
    t[0] += 5.0
    again = Operator("r0", AuditLog(path), False, clock=lambda: t[0], wall=lambda: t[0])
    again.restore()
    assert op.stopped_s == again.stopped_s == 45.0
    assert again.stopped["reason"] == "tea" and again.snapshot()["stopped_s"] == 50.0
