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

from services.evaluator import service as ev
from services.evaluator.episodes import Tally, table
from services.evaluator.web import Asks, make_app
from services.ros2.motion import Drive, Reach
from services.ros2.robot import Ros2Robot, Sensors
from shared.config.operators import Tokens
from shared.config.site import Site
from shared.env.charging_bay import ChargingBayEnv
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
    included): a command is handled, and a step answered a control period later."""

    def __init__(self):
        self.env = ChargingBayEnv()
        self.env.reset(options={"bay_x": -10.0})
        site = Site()
        self.robot = Ros2Robot("r0", self.env, Drive(self.env.cfg, site), 0.25, 1.0,
                               Reach(self.env.cfg, site))  # fmt: skip
        self.t, self.x, self.jump_at_step = 0.0, -2.0, None
        self.inbox, self.steps = queue.Queue(), 0
        self.matching = True

    def sensors(self):
        return Sensors(distances=np.full(self.env.lidar.n_rays, -1.0), scan_at=self.t,
                       pose=(self.x, 0.0, 0.0), pose_at=self.t)  # fmt: skip

    # the Bus and the publisher in one
    def subscribe(self, *_, **__):
        return self.inbox

    def publisher(self, *_, **__):
        return self

    def subscribe_latest(self, *_):
        return lambda: encode(
            Heartbeat(
                robot="r0",
                seq=1,
                service="sim-r0",
                pid=42,
                config_digest="d",
                stats={"epoch": self.robot.epoch},
            )
        )

    def put(self, raw: bytes) -> None:
        cmd = decode(raw, Command)
        self.t += 0.05
        try:
            reply = self.robot.handle(cmd, self.sensors(), self.t)
        except ValueError:
            return  # refused: no answer (the driver logs it)
        if reply is None and self.robot.pending is not None:
            self.steps += 1
            self.t += 0.05
            self.x += 0.01 + (1.0 if self.steps == self.jump_at_step else 0.0)  # AMCL jumps
            self.robot.command_now(self.sensors(), self.t)
            reply = self.robot.finish_step(self.sensors(), self.t)
        if reply is not None:
            self.inbox.put(("obs", "key", reply))


def test_an_episode_the_driver_restarts_is_abandoned_and_begun_again(monkeypatch):
    """`srrl eval` on a ROS 2 robot whose pose jumps mid-episode (or whose readings are lost):
    the driver refuses steps until a new start. The evaluator had retried for 10 s and ended
    the evaluation; it now sees the driver's new epoch, starts it again, and the episode under
    way is not counted but begun again."""
    monkeypatch.setattr(ev, "ANSWER_S", 0.01)
    bus = DriverBus()
    bus.jump_at_step = 5
    keys = SimpleNamespace(robot="r0", obs=lambda: "o", cmd=lambda: "c", heartbeat=str)
    svc = SimpleNamespace(bus=bus, keys=keys, stop=threading.Event())
    svc.decoder = lambda raw, kind, source=None: decode(raw, kind)
    svc.spec = SimpleNamespace(run=SimpleNamespace(seed=0))
    svc.beat = SimpleNamespace(tick=lambda stats: None)
    steady = SimpleNamespace(act=lambda obs, deterministic=True: np.array([0.0, 0.2], np.float32))
    pol = SimpleNamespace(forward=steady, reset=None, forward_steps=8, reset_steps=0)
    monkeypatch.setattr(ev, "bring_back", lambda client, pol, obs, tally, op: obs)
    tally = Tally()
    ev.run_episodes(ev.RobotClient(svc), pol, tally, ev.Operator(None, "", svc), svc, 2)
    assert bus.robot.jumps == 1 and bus.robot.epoch == 1
    assert tally.interrupted == 1 and len(tally.episodes) == 2
    assert [e["steps"] for e in tally.episodes] == [8, 8]  # whole episodes only
    assert tally.report()["interrupted"] == 1 and "1 episodes abandoned" in table(tally.report())
