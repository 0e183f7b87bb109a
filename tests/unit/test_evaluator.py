"""`srrl eval`'s parts without a robot: Table 3's figures from the episodes, the operator's
acknowledgement of a hard reset (token-checked, as in training), and an episode the robot's
driver cut short."""

from __future__ import annotations

import queue
import threading
from types import SimpleNamespace

import numpy as np
import pytest
from fastapi.testclient import TestClient

from services.evaluator import client as evc
from services.evaluator import service as ev
from services.evaluator.episodes import Tally, table
from services.evaluator.web import Asks, Conflict, make_app
from services.ros2.motion import Drive, Reach
from services.ros2.robot import Ros2Robot, Sensors
from shared.config.operators import Tokens
from shared.config.site import Site
from shared.env.charging_bay import ChargingBayEnv
from shared.runtime.driver import identity
from shared.transport.messages import Command, Heartbeat, decode, encode

TOKEN = "evaluation-token-0123456789"


def test_the_report_has_table_3s_figures():
    t = Tally()
    t.forward_done(2.0, 100, {"delta_x": 0.1, "delta_y": 0.2, "delta_theta": 0.05, "delta_v": 0.0},
                   False)  # fmt: skip
    t.forward_done(-1.0, 12, {"delta_x": 0.3, "delta_y": 0.4, "delta_theta": 0.15, "delta_v": 1.0},
                   True)  # fmt: skip
    t.hard_resets = 1
    r = t.report()
    assert r["episodes"] == 2 and r["violations"] == 1 and r["hard_resets"] == 1
    assert r["delta_x"]["mean"] == pytest.approx(0.2) and r["return"]["median"] == 0.5
    assert "Δθ [rad]" in table(r) and "violations 1" in table(r)


def test_a_hard_reset_waits_for_a_valid_token():
    asks = Asks("r0", 3)
    client = TestClient(make_app(asks, Tokens({"ana": TOKEN})))
    rid, acked = asks.ask("forward violation")
    assert client.get("/api/status").json()["pending_hard_resets"][0]["id"] == rid
    assert "Hard reset done" in client.get("/").text
    url = f"/api/hard-resets/{rid}/ack"
    assert client.post(url).status_code == 401
    assert (
        client.post(url, headers={"Authorization": "Bearer wrong-token-00000"}).status_code == 403
    )
    assert client.post("/api/hard-resets/r0-e9/ack",
                       headers={"Authorization": f"Bearer {TOKEN}"}).status_code == 404  # fmt: skip
    assert not acked.is_set()
    waiter = threading.Thread(target=acked.wait, args=(5.0,))
    waiter.start()
    r = client.post(url, headers={"Authorization": f"Bearer {TOKEN}"})
    waiter.join(1.0)
    assert r.status_code == 200 and r.json() == {"changed": True, "acked_by": "ana"}
    assert acked.is_set() and not waiter.is_alive()
    again = client.post(url, headers={"Authorization": f"Bearer {TOKEN}"}).json()
    assert again["changed"] is False and client.get("/api/status").json()["acked_hard_resets"]


class DriverBus:
    """A stand-in bus with the ROS 2 driver's core behind it (its heartbeat's pid and epoch
    included): a command is handled, and a step answered a control period later. `jumps`: the
    steps after which the pose jumps 1 m; `silent_until`: no heartbeat before this many steps;
    `stale`: the commands (by their number) met with stale readings (none answered)."""

    def __init__(self, jumps=()):
        self.env = ChargingBayEnv()
        self.env.reset(options={"bay_x": -10.0})
        site = Site()
        self.robot = Ros2Robot("r0", self.env, Drive(self.env.cfg, site), 0.25, 1.0,
                               Reach(self.env.cfg, site))  # fmt: skip
        self.t, self.x, self.jumps, self.silent_until, self.stale = 0.0, -2.0, set(jumps), 0, set()
        self.inbox, self.steps, self.kinds = queue.Queue(), 0, []
        self.matching = True

    def sensors(self):
        at = -10.0 if len(self.kinds) in self.stale else self.t
        return Sensors(distances=np.full(self.env.lidar.n_rays, -1.0), scan_at=at,
                       pose=(self.x, 0.0, 0.0), pose_at=at)  # fmt: skip

    # the Bus and the publisher in one
    def subscribe(self, *_, **__):
        return self.inbox

    def publisher(self, *_, **__):
        return self

    def subscribe_latest(self, *_):
        def latest() -> bytes | None:
            if self.steps < self.silent_until:
                return None
            stats = {"epoch": self.robot.epoch}
            return encode(Heartbeat(robot="r0", seq=1, service="sim-r0", pid=42,
                                    config_digest="d", stats=stats))  # fmt: skip

        return latest

    def put(self, raw: bytes) -> None:
        cmd = decode(raw, Command)
        self.kinds.append(cmd.kind)
        self.t += 0.05
        try:
            reply = self.robot.handle(cmd, self.sensors(), self.t)
        except ValueError:
            return  # refused: no answer (the driver logs it)
        if reply is None and self.robot.pending is not None:
            self.steps += 1
            self.t += 0.05
            self.x += 0.01 + (1.0 if self.steps in self.jumps else 0.0)  # AMCL relocalises
            self.robot.command_now(self.sensors(), self.t)
            reply = self.robot.finish_step(self.sensors(), self.t)
        if reply is not None:
            self.inbox.put(("obs", "key", reply))


STEADY = SimpleNamespace(act=lambda obs, deterministic=True: np.array([0.0, 0.2], np.float32))


def make_svc(bus: DriverBus) -> SimpleNamespace:
    keys = SimpleNamespace(robot="r0", obs=lambda: "o", cmd=lambda: "c", heartbeat=str)
    svc = SimpleNamespace(bus=bus, keys=keys, stop=threading.Event())
    svc.decoder = lambda raw, kind, source=None: decode(raw, kind)
    svc.beat = SimpleNamespace(tick=lambda stats: None)
    return svc


@pytest.fixture
def evaluate(monkeypatch):
    """run_episodes against a DriverBus (the reset agent left out); returns the tally."""
    monkeypatch.setattr(evc, "ANSWER_S", 0.01)
    monkeypatch.setattr(evc, "BEAT_WAIT_S", 0.05)
    monkeypatch.setattr(ev, "bring_back", lambda client, pol, obs, tally, op: obs)

    def run(bus, n=2, steps=8):
        svc = make_svc(bus)
        pol = SimpleNamespace(forward=STEADY, reset=None, forward_steps=steps, reset_steps=0)
        tally, client = Tally(), evc.RobotClient(svc, 0)
        ev.run_episodes(client, pol, tally, ev.Operator(None, "", svc), svc, n)
        return tally

    return run


def test_an_episode_the_driver_restarts_is_abandoned_and_begun_again(evaluate):
    """`srrl eval` on a ROS 2 robot whose pose jumps mid-episode (or whose readings are lost):
    the driver refuses steps until a new start. The evaluator had retried for 10 s and ended
    the evaluation; it now sees the driver's new epoch, starts it again, and the episode under
    way is not counted but begun again."""
    bus = DriverBus(jumps={5})
    tally = evaluate(bus)
    assert bus.robot.jumps == 1 and bus.robot.epoch == 1
    assert tally.interrupted == 1 and len(tally.episodes) == 2
    assert [e["steps"] for e in tally.episodes] == [8, 8]  # whole episodes only
    assert tally.report()["interrupted"] == 1 and "1 episode abandoned and" in table(tally.report())


def test_a_driver_that_never_lets_an_episode_finish_ends_the_evaluation(evaluate):
    bus = DriverBus(jumps=set(range(3, 200, 3)))  # a jump every 3 steps: episodes of 8 never end
    with pytest.raises(RuntimeError, match="6 times in a row"):
        evaluate(bus)
    assert bus.robot.epoch == ev.MAX_RESTARTS + 1


def test_a_start_answered_before_the_first_heartbeat_is_no_restart(evaluate):
    """The heartbeat came after the start's answer (or not at all yet): the driver's identity is
    the first one heard, not a restart to abandon an episode for."""
    bus = DriverBus()
    bus.silent_until, bus.stale = 5, {12, 13, 14}  # commands 12–14: readings stale, then fresh
    tally = evaluate(bus, steps=20)
    assert bus.kinds.count("step") > 40  # the stale ones were resent
    assert tally.interrupted == 0 and len(tally.episodes) == 2 and bus.robot.epoch == 0


@pytest.mark.parametrize("epoch", ["1", True, [1], None])
def test_a_driver_epoch_that_is_no_number_reads_as_0(epoch):
    """Heartbeat stats come off the wire untrusted (the codec already refuses NaN and
    infinities). The evaluator and the supervisor read them by one rule now, shared/runtime/
    driver.py's `identity`: before, the evaluator took `true` for epoch 1."""
    bus = DriverBus()
    heartbeat = Heartbeat(robot="r0", seq=1, service="sim-r0", pid=42, config_digest="d",
                          stats={"epoch": epoch})  # fmt: skip
    bus.subscribe_latest = lambda *_: lambda: encode(heartbeat)
    assert evc.RobotClient(make_svc(bus), 0).driver() == (42, 0)
    assert identity(7, {"epoch": 3.0}) == (7, 3) and identity(None, {}) == (None, 0)


def test_the_heartbeat_goes_on_while_a_command_is_resent(monkeypatch):
    """A start the driver does not answer (its readings stale) is asked for as long as the
    driver is up, for minutes maybe: the evaluator's heartbeat ticks at every try meanwhile, not
    only between a forward episode's steps."""
    monkeypatch.setattr(evc, "ANSWER_S", 0.01)
    bus = DriverBus()
    bus.stale = set(range(1, 2 * evc.TRIES + 2))  # the first start's tries: no answer
    svc, ticks = make_svc(bus), []
    svc.beat = SimpleNamespace(tick=lambda stats: ticks.append(stats()))
    client = evc.RobotClient(svc, 0)
    client.stats = lambda: {"episodes": 7}
    client.start()
    assert bus.kinds.count("start") > 2 * evc.TRIES
    assert len(ticks) >= 2 * evc.TRIES and ticks[0] == {"episodes": 7}


def test_a_refused_hold_still_asks_the_operator(monkeypatch):
    """A violation whose hold the driver refuses (it needs a new start: its readings were lost
    right after): the operator is asked all the same, then the robot started, not reset."""
    monkeypatch.setattr(evc, "ANSWER_S", 0.01)
    bus = DriverBus()
    svc = make_svc(bus)
    client = evc.RobotClient(svc, 0)
    client.start()
    bus.robot.started, bus.robot.epoch = False, 1  # an outage: a new start is needed
    asks = Asks("r0", 1)
    threading.Timer(0.3, lambda: asks.ack(next(iter(asks.pending)), "ana")).start()
    obs = ev.hard_reset(client, Tally(), "forward violation", ev.Operator(asks, "", svc))
    assert asks.acked and bus.kinds[-2:] == ["hold", "start"] and obs.kind == "start"


def test_a_start_is_asked_for_as_long_as_the_driver_is_up(evaluate, monkeypatch):
    """After a jump, the robot's readings stay stale for longer than TRIES answers (a router
    rebooting): the driver is up (its heartbeat comes), so its start is asked for until it
    answers; the evaluation had ended there. As on a robot, the tries outlast ALIVE_S (20 × 0.5
    s against 3 s): the heartbeat must be heard during them, not only before."""
    monkeypatch.setattr(evc, "ALIVE_S", 0.05)  # < (TRIES + 10) × ANSWER_S = 0.3 s
    dry = DriverBus(jumps={3})
    evaluate(dry)
    restart = [i for i, kind in enumerate(dry.kinds, start=1) if kind == "start"][1]
    bus = DriverBus(jumps={3})
    bus.stale = set(range(restart, restart + evc.TRIES + 10))  # the same run, stale there
    tally = evaluate(bus)
    assert bus.kinds.count("start") > evc.TRIES + 1 and len(tally.episodes) == 2
    assert tally.interrupted == 1


def test_stop_and_resume_take_anyone_and_an_operators_token():
    asks = Asks("r0", 3)
    client = TestClient(make_app(asks, Tokens({"ana": TOKEN})))
    assert client.post("/api/resume", headers={"Authorization": f"Bearer {TOKEN}"}).json() == {
        "stopped": False, "changed": False}  # fmt: skip
    assert client.post("/api/stop").json()["by"] == "anonymous"  # no token, no body
    again = client.post("/api/stop", json={"reason": "a person in the corridor"}).json()
    assert again["reason"] == "stop requested" and asks.is_stopped()  # the first Stop stands
    typo = client.post("/api/stop", json={"reasn": "x"})  # never refused: said, and still held
    assert typo.status_code == 200 and "'reasn' ignored" in typo.json()["note"]
    asks.resume("ana")
    garbage = client.post("/api/stop", content=b"\x00{").json()
    assert garbage["note"] == "the body cannot be read as JSON: ignored"
    deep = client.post("/api/stop", content=b"[" * 100_000)  # a RecursionError in json.loads
    assert deep.status_code == 200 and client.get("/api/status").status_code == 200
    assert asks.is_stopped() and asks.stopped["reason"] == "stop requested"
    assert client.post("/api/resume").status_code == 401
    bad = {"Authorization": "Bearer wrong-token-00000"}
    assert client.post("/api/resume", headers=bad).status_code == 403 and asks.is_stopped()
    rid, _ = asks.ask("forward violation")
    busy = client.post("/api/resume", headers={"Authorization": f"Bearer {TOKEN}"})
    assert busy.status_code == 409 and "acknowledge it first" in busy.json()["detail"]
    asks.ack(rid, "ana")
    ok = client.post("/api/resume", headers={"Authorization": f"Bearer {TOKEN}"})
    assert ok.json() == {"stopped": False, "changed": True} and not asks.is_stopped()
    status = client.get("/api/status").json()
    assert status["stopped"] is None and status["stops"][0]["resumed_by"] == "ana"
    page = client.get("/").text
    assert all(f'id="{x}"' in page for x in ("stop", "resume", "stopped", "token"))


def stopped_at_step_5(bus: DriverBus, asks: Asks, sees=None) -> None:
    """The bus's commands, each seen by `sees` first; Stop pressed on the page once the 5th step
    is answered (a person walks into the corridor), Resume 0.2 s later."""
    put = bus.put

    def put_then_stop(raw: bytes) -> None:
        if sees is not None:
            sees(decode(raw, Command))
        put(raw)
        if bus.steps == 5 and not asks.stops and not asks.is_stopped():
            asks.stop("a person in the corridor", "ben")
            threading.Timer(0.2, asks.resume, args=("ana",)).start()

    bus.put = put_then_stop


def two_episodes(bus: DriverBus, asks: Asks) -> Tally:
    """run_episodes of 2 forward episodes of 8 steps on `bus`, the page's `asks` its operator."""
    svc = make_svc(bus)
    op = ev.Operator(asks, "", svc)
    pol = SimpleNamespace(forward=STEADY, reset=None, forward_steps=8, reset_steps=0)
    tally = Tally()
    ev.run_episodes(evc.RobotClient(svc, 0, op.stopped), pol, tally, op, svc, 2)
    return tally


def test_a_stop_on_the_page_holds_the_robot_until_resume(monkeypatch):
    """An operator presses Stop mid-episode (a person walks into the corridor): no step is sent
    until Resume; the robot is held, the episode under way abandoned (`stopped`, not tallied),
    and after Resume the robot goes on from where it stands (a new hold's answer)."""
    monkeypatch.setattr(evc, "ANSWER_S", 0.01)
    monkeypatch.setattr(evc, "BEAT_WAIT_S", 0.05)
    monkeypatch.setattr(ev, "bring_back", lambda client, pol, obs, tally, op: obs)
    bus, asks, sent_while_stopped = DriverBus(), Asks("r0", 2), []
    stopped_at_step_5(
        bus, asks, lambda cmd: asks.is_stopped() and sent_while_stopped.append(cmd.kind)
    )
    tally = two_episodes(bus, asks)
    assert sent_while_stopped == ["hold"]  # held at once, not one step more
    assert bus.kinds[:8] == ["start", *["step"] * 5, "hold", "hold"]  # then its state again
    assert tally.stopped == 1 and tally.interrupted == 0
    assert [e["steps"] for e in tally.episodes] == [8, 8] and bus.robot.epoch == 0
    assert asks.stops[0]["by"] == "ben" and asks.stops[0]["resumed_by"] == "ana"
    assert "1 episode abandoned at a Stop" in table(tally.report())


def test_a_stop_while_a_hard_reset_is_pending_holds_the_reset_until_resume(monkeypatch):
    """Stop pressed while a hard reset waits for the operator, who then acknowledges it: the
    robot is not reset (a ROS 2 driver would judge its pose from there on) until Resume; Resume
    before the acknowledgement is refused (409 on the page, as training's)."""
    monkeypatch.setattr(evc, "ANSWER_S", 0.01)
    bus, asks = DriverBus(), Asks("r0", 1)
    svc = make_svc(bus)
    op, sent_while_stopped = ev.Operator(asks, "", svc), []
    put = bus.put

    def put_noting(raw: bytes) -> None:
        if asks.is_stopped():
            sent_while_stopped.append(decode(raw, Command).kind)
        put(raw)

    bus.put = put_noting
    client = evc.RobotClient(svc, 0, op.stopped)
    client.start()

    def operator() -> None:
        while not asks.pending:
            threading.Event().wait(0.01)
        rid = next(iter(asks.pending))
        asks.stop("a person in the corridor", "ben")
        with pytest.raises(Conflict, match="acknowledge it first"):
            asks.resume("ana")
        asks.ack(rid, "ana")
        threading.Event().wait(0.3)
        assert bus.kinds[-1] == "hold"  # acknowledged, stopped: held, not reset
        asks.resume("ana")

    helper = threading.Thread(target=operator)
    helper.start()
    tally = Tally()
    obs = ev.hard_reset(client, tally, "forward violation", op)
    helper.join(5)
    assert sent_while_stopped == [] and bus.kinds[-2:] == ["hold", "reset"] and obs.kind == "reset"
    assert tally.hard_resets == 1 and tally.stopped == 0


def test_a_driver_that_needs_a_new_start_at_resume_is_started(monkeypatch):
    """Stop mid-episode; the driver's readings are lost just as Resume's hold goes out (a new
    epoch): it is started again and the evaluation goes on (it had ended with a traceback)."""
    monkeypatch.setattr(evc, "ANSWER_S", 0.01)
    monkeypatch.setattr(evc, "BEAT_WAIT_S", 0.05)
    monkeypatch.setattr(ev, "bring_back", lambda client, pol, obs, tally, op: obs)
    bus, asks = DriverBus(), Asks("r0", 2)

    def outage_at_resume(cmd: Command) -> None:  # the hold after Resume: judged as it arrives
        if cmd.kind == "hold" and asks.stops and bus.robot.epoch == 0:
            bus.robot.started, bus.robot.epoch = False, 1

    stopped_at_step_5(bus, asks, outage_at_resume)
    tally = two_episodes(bus, asks)
    assert bus.robot.epoch == 1 and bus.kinds.count("start") == 2
    assert len(tally.episodes) == 2 and tally.stopped == 1
