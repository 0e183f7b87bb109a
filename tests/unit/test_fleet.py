"""A fleet's parts without processes: the lockstep round-robin's rule, the learner's accounting
per robot (and a TransitionsBatch), S* from every robot, `srrl up --robots N`'s process list,
and the fleet page's gathering, routing and metrics (fake supervisors)."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from prometheus_client.parser import text_string_to_metric_families
from test_checkpoint import make_learner, rows

from services.learner.learner import Gap
from services.supervisor import fleet_board
from services.supervisor.fleet_board import FleetBoard, robot_of
from services.supervisor.turns import last_to_step, may_step
from services.supervisor.web.fleet_app import make_fleet_app, merged_metrics
from shared import cli
from shared.cli.up import plan
from shared.transport.messages import Examples, Transitions, Turn

ORDER = ["r0", "r1", "r2"]


# --- the round-robin ------------------------------------------------------------------------------
def turn(robot: str, seq: int, done: bool = False, v: int = 0) -> Turn:
    return Turn(robot=robot, seq=seq, forward_version=v, reset_version=0, done=done)


def play(order: list[str], rounds: int, skip: set[str] = frozenset()) -> list[str]:
    """Who steps, in order, when every robot steps as soon as the rule lets it."""
    steps, who = dict.fromkeys(order, 0), []
    for _ in range(rounds * len(order)):
        known = {r: turn(r, s, r in skip) for r, s in steps.items()}
        able = [r for r in order if r not in skip and may_step(order, r, steps[r], known)]
        assert len(able) == 1, (steps, able)  # exactly one robot at a time: never two, never none
        steps[able[0]] += 1
        who.append(able[0])
    return who


def test_the_robots_step_in_a_fixed_round_robin_and_a_finished_one_is_passed_over():
    assert play(ORDER, 3) == ORDER * 3
    assert play(ORDER, 2, skip={"r1"}) == ["r0", "r2"] * 3
    known = {"r0": turn("r0", 5)}
    assert not may_step(ORDER, "r1", 4, known)  # r2 not heard of yet: nobody starts without it
    assert not may_step(ORDER, "r1", 4, {**known, "r2": turn("r2", 3)})
    assert may_step(ORDER, "r1", 4, {**known, "r2": turn("r2", 3, done=True)})
    assert may_step(ORDER, "r1", 4, {**known, "r2": turn("r2", 3)}, max_steps=3)
    assert may_step(ORDER, "r2", 4, {"r0": turn("r0", 5), "r1": turn("r1", 5)})
    # a restarted robot counting lower: the others wait until it has caught up (never a deadlock)
    assert not may_step(ORDER, "r0", 9, {"r1": turn("r1", 6), "r2": turn("r2", 9)})
    assert may_step(ORDER, "r1", 6, {"r0": turn("r0", 9), "r2": turn("r2", 9)})


def test_the_weights_asked_for_are_those_of_the_step_executed_last():
    known = {"r0": turn("r0", 3, v=30), "r1": turn("r1", 2, v=29), "r2": turn("r2", 2, v=28)}
    assert last_to_step(ORDER, known).robot == "r0"
    known["r1"] = turn("r1", 3, v=31)
    assert last_to_step(ORDER, known).forward_version == 31
    assert last_to_step(ORDER, {"r0": turn("r0", 0)}) is None


# --- the learner, per robot -----------------------------------------------------------------------
def rows_of(learner, robot: str, seq: int) -> Transitions:
    return dataclasses.replace(rows(learner, seq), robot=robot)


def test_the_learner_numbers_accounts_and_refuses_gaps_per_robot():
    learner = make_learner()
    learner.set_examples(Examples("r1", 1, np.ones((3, learner.agent.obs_dim), np.float32)))
    learner.set_examples(Examples("r0", 1, np.zeros((2, learner.agent.obs_dim), np.float32)))
    learner.set_examples(Examples("r0", 2, np.full((4, learner.agent.obs_dim), 7, np.float32)))
    s_star = learner.examples.state_dict()["observations"]
    assert len(s_star) == 5 and (s_star[:2] == 0).all() and (s_star[2:] == 1).all()  # by id
    for seq in (1, 2):
        for robot in ("r0", "r1", "r2"):
            learner.receive(rows_of(learner, robot, seq), lockstep=True)
    with pytest.raises(Gap):
        learner.receive(rows_of(learner, "r1", 4), lockstep=True)
    learner.receive(rows_of(learner, "r2", 2), lockstep=True)  # a resend of r2's
    learner.receive(rows_of(learner, "r0", 3), lockstep=True)  # r0 goes on: r1's gap is r1's
    assert learner.last_seq == {"r0": 3, "r1": 2, "r2": 2} and len(learner.buffer) == 7
    assert learner.robots["r1"]["gaps"] == 1 and learner.robots["r0"]["gaps"] == 0
    assert learner.robots["r2"]["duplicates"] == 1 and learner.robots["r0"]["received"] == 3
    again = make_learner()
    again.load_state_dict(learner.state_dict())
    assert again.robots == learner.robots and list(again.example_robots) == ["r0", "r1"]


def test_a_batch_is_taken_item_by_item_and_a_bad_item_is_dropped_alone():
    from services.learner.service import Intake
    from shared.transport.messages import Decoder, TransitionsBatch, encode

    learner = make_learner("forward")
    intake = Intake.__new__(Intake)  # its message path alone (no bus, no checkpoints)
    intake.learner, intake.decoder, intake.stop, intake.lockstep = learner, Decoder(), None, False
    items = {str(s): encode(rows_of(learner, "r1", s)) for s in (1, 2, 3)}
    items["2"] = items["2"][:-9]  # torn
    items["4"] = encode(rows_of(learner, "r0", 4))  # claims to be r1's 4th: r0's
    batch = encode(TransitionsBatch(robot="r1", seq=1, role="forward", items=items))
    intake.on_transitions("pub", "k", batch)
    assert learner.last_seq == {"r1": 1} and learner.robots["r1"]["gaps"] == 1  # 3 after 1
    assert intake.decoder.dropped["batch_item"] == 1 and intake.decoder.total == 2
    stats = Intake.robot_stats(intake)
    assert stats["last_seq/r1"] == 1 and stats["gap/r1"] == 1 and "last_seq/r0" not in stats


# --- srrl up --robots N ---------------------------------------------------------------------------
def children(*flags: str) -> dict[str, list[str]]:
    args = cli.build_parser().parse_args(["up", *flags])
    assert isinstance(args, argparse.Namespace)
    return dict(plan(args, Path("/tmp/srrl-fleet-plan")))


def test_a_fleet_is_one_sim_and_supervisor_per_robot_and_one_actor_and_learner_per_role():
    kids = children("--robots", "3", "--profile", "small", "--http-port", "8123")
    names = set(kids)
    assert {"router", "operator", "actor-forward", "actor-reset"} <= names
    assert {f"{k}-r{i}" for k in ("sim", "supervisor") for i in range(3)} <= names
    assert not any(n.startswith("actor-") and n.endswith(("-r0", "-r1")) for n in names)
    assert "--fleet" in kids["actor-forward"]
    sup = kids["supervisor-r1"]
    assert sup[sup.index("--fleet") + 1] == "r0,r1,r2" and sup[sup.index("--robot") + 1] == "r1"
    assert sup[sup.index("--out") + 1] == "/tmp/srrl-fleet-plan/robots/r1"
    assert kids["sim-r2"][kids["sim-r2"].index("--out") + 1] == "/tmp/srrl-fleet-plan/robots/r2"
    ports = {c[c.index("--http-port") + 1] for n, c in kids.items() if n.startswith("supervisor")}
    assert len(ports) == 3 and "8123" not in ports  # each its own; the page has the one asked
    page = kids["operator"]
    assert page[page.index("--http-port") + 1] == "8123" and page.count("--robot-page") == 3
    router = kids["router"][kids["router"].index("--listen") + 1]
    assert all(router in c for n, c in kids.items() if n not in ("router", "operator"))
    one = children("--profile", "small")
    assert "operator" not in one and "actor-forward-r0" in one and "--fleet" not in one["sim-r0"]


def test_a_fleet_of_site_files_needs_one_corridor_and_distinct_robots(tmp_path):
    from shared.cli.up import robots_of
    from shared.cli.up_options import with_site

    def site(name: str, robot: str, lidar: float = 12.0) -> str:
        path = tmp_path / name
        path.write_text(f"robot: {robot}\nenv:\n  lidar_range: {lidar}\n")
        return str(path)

    def parsed(*paths: str):
        flags = ["up", "--robot-driver", "ros2", "--pacing", "realtime"]
        return cli.build_parser().parse_args([*flags, *(f for p in paths for f in ("--site", p))])

    args = parsed(site("a.yaml", "lab-a"), site("b.yaml", "lab-b"))
    with_site(args)
    assert [r for r, _ in robots_of(args)] == ["lab-a", "lab-b"]
    kids = dict(plan(args, tmp_path / "run"))
    assert {"ros2-lab-a", "ros2-lab-b", "supervisor-lab-a", "operator"} <= set(kids)
    assert str(tmp_path / "a.yaml") in kids["ros2-lab-a"]
    with pytest.raises(ValueError, match="same robot"):
        with_site(parsed(site("c.yaml", "lab-a"), site("d.yaml", "lab-a")))
    with pytest.raises(ValueError, match="same corridor"):
        with_site(parsed(site("e.yaml", "lab-a"), site("f.yaml", "lab-b", lidar=8.0)))
    many = [site(f"s{i}.yaml", f"lab-{i}") for i in range(33)]  # the learner's heartbeat: ≤ 32
    with pytest.raises(ValueError, match="33 site files; a fleet has 1 to 32"):
        with_site(parsed(*many))


# --- the fleet page -------------------------------------------------------------------------------
STATUS = {
    "r0": {"steps": 40, "mode": "forward", "counters": {"hard_resets": 1}},
    "r1": {
        "steps": 12, "mode": "held", "held_reason": "hard reset r1-2: reset_timeout",
        "counters": {"hard_resets": 2}, "deadman": 1,
        "pending_hard_resets": [{"id": "r1-2", "robot": "r1", "requested_at": 5.0}],
        "learner": {"forward": {"updates": 9}},
    },
}  # fmt: skip


METRICS = """# HELP srrl_steps steps
# TYPE srrl_steps counter
srrl_steps_total{robot="ROBOT"} 3.0
# HELP srrl_up a series without a robot label
# TYPE srrl_up gauge
srrl_up 1.0
"""


@pytest.fixture
def fake_fleet(monkeypatch):
    """Two reachable supervisors (r0, r1) and one that is not (r2); every request recorded."""
    calls = []

    def call(url, method="GET", headers=None, body=None, timeout=2.0):
        robot = url.split("//")[1].split(".")[0]
        path = "/" + url.split("/", 3)[3]
        calls.append((robot, method, path, (headers or {}).get("Authorization")))
        if robot == "r2":
            return 0, {"detail": "refused"}
        if path == "/api/status":
            return 200, STATUS[robot]
        if path == "/metrics":
            return 200, METRICS.replace("ROBOT", robot)
        return 200, {"ok": True, "path": path}

    monkeypatch.setattr(fleet_board, "call", call)
    board = FleetBoard({r: f"http://{r}.test:1" for r in ("r0", "r1", "r2")})
    board.poll()
    return board, TestClient(make_fleet_app(board)), calls


GARBAGE = [  # what a robot's port might answer (another service, another version): not a status
    {"steps": None}, {"steps": float("nan")}, {"max_steps": "100"}, {"counters": [1]},
    {"services": [1]}, {"pending_hard_resets": {"r1-1": 1}}, {"steps": True}, [1, 2], "text",
]  # fmt: skip


@pytest.mark.parametrize("garbage", GARBAGE, ids=range(len(GARBAGE)))
def test_one_robot_answering_garbage_is_that_robots_error_never_a_500_of_the_fleet(
    monkeypatch, garbage
):
    """r1 answers garbage everywhere, r0 as a supervisor does: the page, its health, events,
    metrics and hard resets stay up, r1 shows why, and a Stop of all still reaches r0 and says
    r1's real status code (a robot's own `code` field never overrides it)."""
    weird = {"echo": "\ud800", "n": float("nan")}  # a 422 may echo these (the supervisor does)

    def call(url, method="GET", headers=None, body=None, timeout=2.0):
        robot, path = url.split("//")[1].split(".")[0], "/" + url.split("/", 3)[3]
        if robot == "r0":
            return 200, {"/api/status": STATUS["r0"], "/metrics": METRICS}.get(path, {"ok": 1})
        if path.endswith("/ack"):
            return 422, {"detail": [weird]}
        if path == "/api/stop":
            return 500, {"code": 200, "stopped": True}
        return 200, garbage if path != "/metrics" else "garbage {{{ 1"

    monkeypatch.setattr(fleet_board, "call", call)
    board = FleetBoard({r: f"http://{r}.test:1" for r in ("r0", "r1")})
    board.poll()
    client = TestClient(make_fleet_app(board))
    status = client.get("/api/status")
    assert status.status_code == 200 and status.json()["robots"]["r0"]["steps"] == 40
    assert "/api/status" in status.json()["robots"]["r1"]["error"]
    assert client.get("/health").json() == {"ok": False, "unreachable": ["r1"]}
    assert client.get("/api/hard-resets").status_code == 200
    families = {f.name for f in text_string_to_metric_families(client.get("/metrics").text)}
    assert "srrl_steps" in families  # r0's, r1's text left out
    ack = client.post("/api/hard-resets/r1-1/ack", content=b"{}")
    assert ack.status_code == 422 and ack.json()["detail"][0] == {"echo": "\ud800", "n": None}
    everyone = client.post("/api/stop")
    assert everyone.status_code == 500
    assert {r: a["code"] for r, a in everyone.json()["robots"].items()} == {"r0": 200, "r1": 500}


def test_a_robots_status_thread_survives_any_error_and_its_status_comes_back(monkeypatch):
    import threading
    import time

    answers = iter([RecursionError("deep"), RuntimeError("odd")])

    def call(url, method="GET", headers=None, body=None, timeout=2.0):
        err = next(answers, None)
        if err is not None:
            raise err
        return 200, STATUS["r0"] if url.endswith("/api/status") else {}

    monkeypatch.setattr(fleet_board, "call", call)
    monkeypatch.setattr(fleet_board, "POLL_S", 0.01)
    board, stop = FleetBoard({"r0": "http://r0.test:1"}), threading.Event()
    board.run(stop)
    deadline = time.monotonic() + 5
    while not board.reachable("r0") and time.monotonic() < deadline:
        time.sleep(0.01)
    stop.set()
    assert board.reachable("r0") and board.status()["robots"]["r0"]["steps"] == 40
    assert robot_of("r0-\u0663") == "" and robot_of("r0-3") == "r0"  # (an Arabic-Indic 3: 404)


def test_the_fleet_status_has_todays_fields_and_every_robot(fake_fleet):
    _, client, _ = fake_fleet
    s = client.get("/api/status").json()
    assert s["steps"] == 52 and s["hard_resets"] == 3 and s["mode"] == "held"
    assert [h["id"] for h in s["pending_hard_resets"]] == ["r1-2"]
    assert s["learner"] == {"forward": {"updates": 9}}
    r = s["robots"]
    assert (r["r0"]["mode"], r["r1"]["pending_hard_resets"], r["r1"]["deadman_stops"]) == (
        "forward", 1, 1,
    )  # fmt: skip
    assert r["r2"]["mode"] == "unreachable" and not r["r2"]["reachable"]
    assert client.get("/health").status_code == 503


def test_acks_go_to_the_robot_the_id_names_and_never_to_another(fake_fleet):
    _, client, calls = fake_fleet
    auth = {"Authorization": "Bearer t0ken"}
    calls.clear()
    assert client.post("/api/robots/r0/hard-resets/r1-2/ack", headers=auth).status_code == 409
    assert client.post("/api/robots/r9/hard-resets/r9-1/ack", headers=auth).status_code == 404
    assert client.post("/api/hard-resets/r7-1/ack", headers=auth).status_code == 404
    assert calls == []  # nothing was passed on
    assert client.post("/api/robots/r1/hard-resets/r1-2/ack", headers=auth).status_code == 200
    assert client.post("/api/hard-resets/r1-2/ack", headers=auth).status_code == 200
    assert calls == [("r1", "POST", "/api/hard-resets/r1-2/ack", "Bearer t0ken")] * 2
    r = client.post("/api/robots/r2/stop", json={"reason": "x"})
    assert r.status_code == 503 and "NOT delivered" in r.json()["detail"]
    everyone = client.post("/api/stop", json={"reason": "all"})
    assert everyone.status_code == 503  # r2 not reached: said, per robot
    assert {k: v["code"] for k, v in everyone.json()["robots"].items()} == {
        "r0": 200, "r1": 200, "r2": 503,
    }  # fmt: skip
    assert robot_of("lab-a-12") == "lab-a" and robot_of("r1-x") == ""


def test_metrics_label_every_series_by_robot(fake_fleet):
    _, client, _ = fake_fleet
    families = {f.name: f for f in text_string_to_metric_families(client.get("/metrics").text)}
    robots = sorted(s.labels["robot"] for s in families["srrl_steps"].samples)
    assert robots == ["r0", "r1"] and len(families["srrl_up"].samples) == 2
    assert merged_metrics({}) == b""


def test_a_fleet_names_each_supervisor_by_its_robot_and_the_actors_by_their_role():
    from services.supervisor.service import _robot_list
    from shared.runtime.flags import service_parser, spec_of

    sup = service_parser("t", "t").parse_args(["--robot", "r1", "--profile", "small"])
    sup.fleet = _robot_list("r0,r1,r2")
    actor = service_parser("t", "t", role=True).parse_args(["--role", "reset", "--robot", "r1"])
    actor.fleet = True
    assert spec_of(sup, "supervisor").name == "supervisor-r1"
    assert spec_of(actor, "actor").name == "actor-reset"
    with pytest.raises(argparse.ArgumentTypeError):
        _robot_list("r0,r0")


def test_the_fleet_page_asks_a_token_for_resume_only_where_a_robot_would(fake_fleet, monkeypatch):
    board, client, _ = fake_fleet
    assert client.get("/api/status").json()["resume_needs_token"] is True  # not said: assume so
    for robot in ("r0", "r1"):  # runs without tokens (--auto-ack); r2 is not reached
        monkeypatch.setitem(STATUS, robot, {**STATUS[robot], "resume_needs_token": False})
    board.poll()
    s = client.get("/api/status").json()
    assert s["resume_needs_token"] is False and not s["robots"]["r0"]["resume_needs_token"]


def test_an_action_that_went_out_unanswered_is_delivery_unknown_not_not_delivered():
    """A supervisor slower than the timeout (stalled, busy) still reads the request and carries
    it out: the page said 503 "NOT delivered" for a Resume after which the robot drove."""
    import http.server
    import socket
    import threading
    import time

    class Slow(http.server.BaseHTTPRequestHandler):
        def do_POST(self):
            time.sleep(0.6)
            self.send_response(200)
            self.end_headers()

        def log_message(self, *_):
            pass

    server = http.server.HTTPServer(("127.0.0.1", 0), Slow)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        closed = s.getsockname()[1]
    try:
        url = f"http://127.0.0.1:{server.server_port}/api/resume"
        assert fleet_board.call(url, "POST", body=b"", timeout=0.2)[0] == fleet_board.SENT
        assert fleet_board.call(f"http://127.0.0.1:{closed}/api/resume", "POST", body=b"")[0] == 0
    finally:
        server.shutdown()
        server.server_close()


def test_a_finished_robot_is_passed_over_and_the_shared_parts_come_from_live_robots(
    fake_fleet, monkeypatch
):
    """Once r2 has finished (its supervisor gone), Stop all is every live robot's 200, not 503;
    and the fleet's learners, actors and services are the live robots' figures, not the frozen
    last status of r2, which ran most steps."""
    board, client, calls = fake_fleet
    answer = {"r0": 0, "r1": fleet_board.SENT}

    monkeypatch.setitem(board._status, "r2", {"steps": 500, "mode": "finished", "max_steps": 500,
                                              "learner": {"forward": {"updates": 1}},
                                              "services": {"sim-r0": {"alive": True}}})  # fmt: skip
    s = client.get("/api/status").json()
    assert s["robots"]["r2"]["mode"] == "finished" and s["learner"] == {"forward": {"updates": 9}}
    calls.clear()
    everyone = client.post("/api/stop", json={"reason": "all"})
    assert everyone.status_code == 200 and everyone.json()["robots"]["r2"]["finished"] is True
    assert {robot for robot, *_ in calls} == {"r0", "r1"}
    real = fleet_board.call  # the fake of the fixture: now r0 is not reached, r1 does not answer
    monkeypatch.setattr(
        fleet_board,
        "call",
        lambda url, *a, **k: (
            (answer[r], {})
            if (r := url.split("//")[1].split(".")[0]) in answer
            else real(url, *a, **k)
        ),
    )
    assert client.post("/api/robots/r1/resume").status_code == 504
    assert "may have been carried out" in client.post("/api/robots/r1/resume").json()["detail"]
    assert client.post("/api/robots/r0/resume").status_code == 503
    assert client.post("/api/resume").status_code == 503  # not delivered outranks unknown
