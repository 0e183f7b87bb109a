"""`srrl eval`'s parts without a robot: Table 3's figures from the episodes, and the operator's
acknowledgement of a hard reset (token-checked, as in training)."""

from __future__ import annotations

import threading

import pytest
from fastapi.testclient import TestClient

from services.evaluator.episodes import Tally, table
from services.evaluator.web import Asks, make_app
from shared.config.operators import Tokens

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
