"""The operator's protocol without a network: tokens, audit log, hard resets, stop and resume."""

from __future__ import annotations

import json
import threading

import pytest

from services.supervisor.operator import Conflict, Operator
from shared.config.operators import Tokens, operator_tokens
from shared.storage.audit import AuditLog

TOKEN = "s3cret-operator-token"


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def operator(tmp_path, auto_ack=False, clock=None):
    return Operator(
        "r0",
        AuditLog(tmp_path / "audit.jsonl"),
        auto_ack,
        clock=clock or Clock(),
        wall=lambda: 1_700_000_000.0,
    )


def test_tokens_from_file_and_env(tmp_path, monkeypatch):
    f = tmp_path / "tokens"
    f.write_text("# operators\nalice: aaaaaaaaaaaaaaaaaaaa\nbbbbbbbbbbbbbbbbbbbbbbbb\n")
    monkeypatch.setenv("SRRL_OPERATOR_TOKEN", "cccccccccccccccccccc")
    tokens = Tokens.load(f)
    assert tokens.who("Bearer aaaaaaaaaaaaaaaaaaaa") == "alice"
    assert tokens.who("Bearer bbbbbbbbbbbbbbbbbbbbbbbb") == "token-3"
    assert tokens.who("Bearer cccccccccccccccccccc") == "operator"
    for bad in (None, "", "Bearer", "Bearer nope", "Basic aaaaaaaaaaaaaaaaaaaa", "aaaa"):
        assert tokens.who(bad) is None


def test_short_tokens_and_missing_tokens_are_refused(tmp_path, monkeypatch):
    with pytest.raises(ValueError, match="too short"):
        Tokens({"x": "short"})
    monkeypatch.delenv("SRRL_OPERATOR_TOKEN", raising=False)
    with pytest.raises(ValueError, match="SRRL_OPERATOR_TOKEN"):
        operator_tokens(None, auto_ack=False)
    assert not operator_tokens(None, auto_ack=True)  # simulation: no token needed
    with pytest.raises(ValueError, match="cannot read"):
        Tokens.load(tmp_path / "missing")


def test_a_token_file_names_each_operator_once_with_a_token_of_their_own(tmp_path):
    f = tmp_path / "tokens"
    f.write_text("alice: aaaaaaaaaaaaaaaaaaaa\nalice: bbbbbbbbbbbbbbbbbbbb\n")
    with pytest.raises(ValueError, match="tokens:2: 'alice' is named twice"):
        Tokens.load(f)  # (the second line replaced the first: alice's old token stopped working)
    f.write_text("alice: aaaaaaaaaaaaaaaaaaaa\nbob: aaaaaaaaaaaaaaaaaaaa\n")
    with pytest.raises(ValueError, match="'bob' has the token of 'alice'"):
        Tokens.load(f)  # (the audit log could not tell them apart)


def test_ack_is_idempotent_audited_and_measures_the_wait(tmp_path):
    clock = Clock()
    op = operator(tmp_path, clock=clock)
    hr = op.request_hard_reset("forward_violation", 123)
    assert op.pending()[0]["id"] == hr.id and hr.state == "pending"
    clock.t += 42.0
    assert op.snapshot()["held_s"] == pytest.approx(42.0)  # counted while it waits
    changed, entry = op.ack(hr.id, "alice")
    assert changed and entry.state == "done" and entry.acked_by == "alice"
    assert entry.waited_s == pytest.approx(42.0)
    clock.t += 10.0
    changed, again = op.ack(hr.id, "alice")
    assert not changed and again.waited_s == pytest.approx(42.0)
    assert op.held_s == pytest.approx(42.0)
    with pytest.raises(KeyError):
        op.ack("r0-99", "alice")
    lines = [json.loads(x) for x in (tmp_path / "audit.jsonl").read_text().splitlines()]
    assert [e["event"] for e in lines] == ["hard_reset_requested", "hard_reset_acked"]
    assert lines[1]["by"] == "alice" and lines[1]["waited_s"] == pytest.approx(42.0)
    assert AuditLog(tmp_path / "audit.jsonl").recent[-1]["id"] == hr.id  # read back on restart


def test_auto_ack_is_immediate_and_logged_as_such(tmp_path):
    op = operator(tmp_path, auto_ack=True)
    hr = op.request_hard_reset("reset_timeout", 5)
    assert hr.state == "done" and hr.acked_by == "auto-ack"
    assert op.audit.recent[-1]["auto"] is True


def test_resume_refused_while_a_hard_reset_is_pending(tmp_path):
    op = operator(tmp_path)
    op.stop("lunch", "anonymous")
    hr = op.request_hard_reset("reset_violation", 7)
    with pytest.raises(Conflict, match=hr.id):
        op.resume("alice")
    op.ack(hr.id, "alice")
    op.resume("alice")
    assert op.stopped is None
    events = [e["event"] for e in op.audit.recent]
    assert events == ["stop", "hard_reset_requested", "hard_reset_acked", "resume"]


def test_a_stop_pressed_again_while_held_is_not_recorded(tmp_path):
    """Stop needs no token: a client pressing it in a loop must not grow the fsync'ed audit log
    (nor a Resume with nothing held)."""
    op = operator(tmp_path)
    first = op.stop("cable loose", "alice")
    for i in range(50):
        assert op.stop(f"again {i}", "anonymous") == first  # still alice's Stop
    op.resume("alice")
    op.resume("alice")
    op.stop("lunch", "bob")
    events = [(e["event"], e["by"]) for e in op.audit.entries()]
    assert events == [("stop", "alice"), ("resume", "alice"), ("stop", "bob")]
    assert op.stopped["reason"] == "lunch"


def test_the_loop_waits_for_the_ack_and_for_resume(tmp_path):
    op = operator(tmp_path)
    stop = threading.Event()
    hr = op.request_hard_reset("forward_violation", 1)
    released = []
    t = threading.Thread(target=lambda: released.append(op.wait_released(hr, stop, lambda: None)))
    t.start()
    t.join(0.2)
    assert t.is_alive()  # held: no ack yet
    op.stop("check", "anonymous")
    op.ack(hr.id, "alice")
    t.join(0.2)
    assert t.is_alive()  # acked but stopped: still held
    op.resume("alice")
    t.join(2.0)
    assert released == [True]
    stop.set()
    assert op.wait_released(op.request_hard_reset("reset_timeout", 2), stop, lambda: None) is False


def api(tmp_path, tokens, auto_ack):
    from fastapi.testclient import TestClient

    from services.supervisor.peers import Peers
    from services.supervisor.web.app import make_app
    from services.supervisor.web.view import StatusBoard

    board = StatusBoard("r0", "lockstep", Peers([], "digest"), "supervisor-r0")
    op = operator(tmp_path, auto_ack=auto_ack)
    return op, TestClient(make_app(board, op, tokens))


def test_without_tokens_anyone_who_may_stop_may_resume(tmp_path):
    """--auto-ack with no token (simulation): Stop is anyone's, so Resume must be too, else the
    robot stays held until Ctrl-C. A token typed anyway (none to check) changes nothing."""
    op, client = api(tmp_path, Tokens({}), auto_ack=True)
    assert client.get("/api/status").json()["resume_needs_token"] is False
    for headers in ({}, {"Authorization": f"Bearer {TOKEN}"}):
        assert client.post("/api/stop", json={"reason": "x"}).json()["by"] == "anonymous"
        assert op.stopped is not None
        r = client.post("/api/resume", headers=headers)
        assert r.status_code == 200 and r.json()["stopped"] is False and op.stopped is None
    events = [(e["event"], e["by"]) for e in op.audit.entries()]
    assert events == [("stop", "anonymous"), ("resume", "anonymous")] * 2
    op.request_hard_reset("forward_violation", 7)  # (auto-acked: nothing pending)
    assert client.post("/api/resume").status_code == 200


@pytest.mark.parametrize("auto_ack", [False, True])
def test_with_tokens_resume_needs_one_as_today(tmp_path, auto_ack):
    op, client = api(tmp_path, Tokens({"alice": TOKEN}), auto_ack=auto_ack)
    assert client.get("/api/status").json()["resume_needs_token"] is True
    assert client.post("/api/stop", json={"reason": "x"}).json()["by"] == "anonymous"
    assert client.post("/api/resume").status_code == 401
    wrong = {"Authorization": "Bearer not-the-token!!"}
    assert client.post("/api/resume", headers=wrong).status_code == 403
    assert op.stopped is not None  # still held
    good = {"Authorization": f"Bearer {TOKEN}"}
    assert client.post("/api/resume", headers=good).status_code == 200 and op.stopped is None
    assert op.audit.entries()[-1]["by"] == "alice"


def test_no_tokens_without_auto_ack_still_needs_a_token_to_resume(tmp_path):
    """(`srrl up` refuses such a run; an Operator wired so anyway does not open Resume.)"""
    op, client = api(tmp_path, Tokens({}), auto_ack=False)
    client.post("/api/stop", json={"reason": "x"})
    assert client.post("/api/resume").status_code == 401 and op.stopped is not None
