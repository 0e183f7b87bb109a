"""The supervisor's HTTP API against a real Operator and StatusBoard (no bus): the operator's
protocol over HTTP, /health, /metrics, and schemathesis over the served OpenAPI schema."""

from __future__ import annotations

import schemathesis
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, settings
from prometheus_client.parser import text_string_to_metric_families
from schemathesis.checks import not_a_server_error

from services.supervisor.operator import Operator
from services.supervisor.peers import Peers
from services.supervisor.web.app import make_app
from services.supervisor.web.view import StatusBoard
from shared.config.operators import Tokens
from shared.storage.audit import AuditLog
from shared.transport.messages import Heartbeat

TOKEN = "s3cret-operator-token"
GOOD, WRONG = {"Authorization": f"Bearer {TOKEN}"}, {"Authorization": "Bearer not-the-token!!"}
REQUIRED = ["sim-r0", "learner-forward"]


def system(tmp_path):
    board = StatusBoard("r0", "realtime", Peers(REQUIRED, "digest"), "supervisor-r0")
    op = Operator("r0", AuditLog(tmp_path / "audit.jsonl"), False)
    return board, op, TestClient(make_app(board, op, Tokens({"alice": TOKEN})))


def test_ack_needs_a_valid_token_and_is_idempotent(tmp_path):
    _, op, client = system(tmp_path)
    hr = op.request_hard_reset("forward_violation", 10)
    url = f"/api/hard-resets/{hr.id}/ack"
    r = client.post(url)
    assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"
    assert client.post(url, headers=WRONG).status_code == 403
    assert client.post(url, headers={"Authorization": "Basic xyz"}).status_code == 401
    assert op.pending() and client.get("/api/status").json()["mode"] == "held"  # still held
    assert client.post("/api/hard-resets/r0-404/ack", headers=GOOD).status_code == 404
    first = client.post(url, headers=GOOD)
    assert first.status_code == 200 and first.json()["changed"] is True
    assert first.json()["hard_reset"]["acked_by"] == "alice"
    second = client.post(url, headers=GOOD)
    assert second.status_code == 200 and second.json()["changed"] is False
    assert "already" in second.json()["message"]
    listing = client.get("/api/hard-resets").json()
    assert [(h["id"], h["state"]) for h in listing] == [(hr.id, "done")]
    audit = client.get("/api/audit").json()
    assert [e["event"] for e in audit] == ["hard_reset_requested", "hard_reset_acked"]


STOP_BODIES = {  # a body the Stop cannot read → what it says; the robot is held all the same
    b"{not json": "cannot be read as JSON",
    b"\xff\xfe": "cannot be read as JSON",
    b"[" * 100_000: "cannot be read as JSON",  # (json.loads: a RecursionError, not a 500)
    b'{"reason": "\\ud800"}': "valid Unicode",  # JSON, but no text: a 500 of every status
    b"{" + b",".join(b'"k%d": 1' % i for i in range(10_000)) + b"}": "and 9997 more ignored",
    b"[1, 2]": "not a JSON object",
    b'{"reason": ""}': "reason must be a text",
    b'{"reason": 5}': "reason must be a text",
    b'{"reason": "x", "extra": 1}': "unknown field(s) 'extra' ignored",
    b'{"reason": "' + b"y" * 600 + b'"}': "cut to its first 500",
}


def test_a_stop_is_never_refused_other_malformed_bodies_are_422(tmp_path):
    _, op, client = system(tmp_path)
    for body, said in STOP_BODIES.items():
        r = client.post("/api/stop", content=body, headers={"Content-Type": "application/json"})
        assert r.status_code == 200 and r.json()["stopped"] and said in r.json()["note"], body
        assert len(r.json()["note"]) < 200  # a short note, whatever the body
        assert r.json()["reason"] in ("stop requested", "x", "y" * 500)
        assert client.get("/api/status").json()["mode"] == "held", body
        op.resume("alice")
    r = client.post("/api/stop", content=b'{"reason": "a', headers=WRONG)  # a wrong token too
    assert r.status_code == 200 and r.json()["by"] == "anonymous" and op.stopped
    assert r.json()["reason"] == "stop requested"
    op.resume("alice")
    hr = op.request_hard_reset("reset_timeout", 3)
    r = client.post(
        f"/api/hard-resets/{hr.id}/ack",
        content='{"note": [1]}',
        headers={**GOOD, "Content-Type": "application/json"},
    )
    assert r.status_code == 422 and op.pending()
    r = client.post(f"/api/hard-resets/{hr.id}/ack", content=b"{", headers=GOOD)
    assert r.status_code == 422 and op.pending()
    surrogate = b'{"note": "\\ud800"}'  # JSON, but no text: FastAPI's own 422 was a 500
    json_body = {**GOOD, "Content-Type": "application/json"}
    r = client.post(f"/api/hard-resets/{hr.id}/ack", content=surrogate, headers=json_body)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "note"]
    assert op.pending()
    refused = client.get("/api/status").json()["refused_requests"]
    assert refused == {"total": 3, "by_code": {"422": 3}}  # each refusal counted, no Stop
    samples = {
        s.name + str(sorted(s.labels.items())): s.value
        for f in text_string_to_metric_families(client.get("/metrics").text)
        for s in f.samples
    }
    assert samples["srrl_refused_requests_total[('code', '422')]"] == 3


def test_stop_any_time_resume_with_token_only_without_pending(tmp_path):
    _, op, client = system(tmp_path)
    r = client.post("/api/stop", json={"reason": "someone in the bay"})
    assert r.status_code == 200 and r.json()["by"] == "anonymous"
    status = client.get("/api/status").json()
    assert status["mode"] == "held" and "someone in the bay" in status["held_reason"]
    assert client.post("/api/resume").status_code == 401
    hr = op.request_hard_reset("forward_violation", 4)
    r = client.post("/api/resume", headers=GOOD)
    assert r.status_code == 409 and hr.id in r.json()["detail"]
    client.post(f"/api/hard-resets/{hr.id}/ack", headers=GOOD)
    assert client.post("/api/resume", headers=GOOD).status_code == 200
    assert client.get("/api/status").json()["stopped"] is None
    events = [e["event"] for e in client.get("/api/audit").json()]
    assert events[0] == "stop" and events[-1] == "resume"


def test_health_is_503_until_every_service_is_alive(tmp_path):
    board, _, client = system(tmp_path)
    r = client.get("/health")
    assert r.status_code == 503 and set(r.json()["missing"]) == set(REQUIRED)
    for name in REQUIRED:
        board.peers.on_alive(name, True)
        board.peers.on_heartbeat(Heartbeat("r0", 1, name, 1, "digest", {}))
    assert client.get("/health").status_code == 200
    board.peers.on_heartbeat(Heartbeat("r0", 2, "sim-r0", 1, "other", {}))
    assert client.get("/health").json()["config_mismatch"] == ["sim-r0"]


def test_metrics_in_prometheus_text_format(tmp_path):
    board, op, client = system(tmp_path)
    op.request_hard_reset("reset_violation", 9)
    board.update_loop(steps=9, hard_resets_by_cause={"reset_violation": 1})
    r = client.get("/metrics")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/plain")
    samples = {
        s.name + str(sorted(s.labels.items())): s.value
        for f in text_string_to_metric_families(r.text)
        for s in f.samples
    }
    assert samples["srrl_steps_total[('robot', 'r0')]"] == 9
    assert samples["srrl_pending_hard_resets[('robot', 'r0')]"] == 1
    assert samples["srrl_hard_resets_total[('cause', 'reset_violation'), ('robot', 'r0')]"] == 1
    assert any(k.startswith("srrl_control_latency_seconds_bucket") for k in samples)
    assert any(k.startswith("srrl_held_seconds_total") for k in samples)


def test_a_resuming_supervisor_shows_its_checkpoints_counters_before_the_loop_goes_on(tmp_path):
    """`srrl up --resume`: from the start of the page, the checkpoint's step and hard resets,
    not 0 — a Prometheus counter that dips to 0 and back reads as a reset of the counter."""
    from shared.srrl.counters import Counters, HardResetCause

    board, _, client = system(tmp_path)
    counters = Counters()
    for cause in (HardResetCause.RESET_TIMEOUT, HardResetCause.RESET_TIMEOUT):
        counters.request_hard_reset(cause)
    board.resuming(300, counters.state_dict())
    status = client.get("/api/status").json()
    assert (status["mode"], status["steps"], status["hard_resets"]) == ("resuming", 300, 2)
    samples = {
        s.name + str(sorted(s.labels.items())): s.value
        for f in text_string_to_metric_families(client.get("/metrics").text)
        for s in f.samples
    }
    assert samples["srrl_steps_total[('robot', 'r0')]"] == 300
    assert samples["srrl_hard_resets_total[('cause', 'reset_timeout'), ('robot', 'r0')]"] == 2


def test_page_and_its_assets_are_served_locally(tmp_path):
    _, _, client = system(tmp_path)
    page = client.get("/")
    assert page.status_code == 200 and "Hard reset" in page.text
    for asset in ("/static/common.js", "/static/app.js", "/static/app.css"):
        r = client.get(asset)
        assert r.status_code == 200 and "http://" not in r.text and "https://" not in r.text


# --- schemathesis: every operation in the schema, random inputs: no 5xx, responses conform ------
def _schema_app():
    """One app for the whole schema run, with a pending hard reset (in-memory audit log)."""
    board = StatusBoard("r0", "realtime", Peers(REQUIRED, "digest"), "supervisor-r0")
    op = Operator("r0", AuditLog(None), False)
    op.request_hard_reset("forward_violation", 1)
    return make_app(board, op, Tokens({"alice": TOKEN}))


schema = schemathesis.openapi.from_asgi("/openapi.json", _schema_app())


def test_openapi_schema_is_served(tmp_path):
    _, _, client = system(tmp_path)
    paths = client.get("/openapi.json").json()["paths"]
    assert {
        "/api/status",
        "/api/hard-resets/{reset_id}/ack",
        "/api/stop",
        "/api/resume",
        "/health",
        "/metrics",
    } <= set(paths)
    assert set(paths["/api/stop"]["post"]["responses"]) == {"200"}  # never a 422


@schema.parametrize()
@settings(max_examples=30, deadline=None, suppress_health_check=list(HealthCheck))
def test_api_conforms_to_its_schema(case):
    response = case.call()
    by_design = case.path == "/health" and response.status_code == 503  # until services are up
    assert response.status_code < 500 or by_design, response.text
    case.validate_response(response, excluded_checks=[not_a_server_error] if by_design else None)
