"""`srrl eval`'s operator page in a real browser (Debian's chromium driven by Playwright), served
as the evaluator serves it: Stop needs no token, Resume an operator's, and a hard reset waits for
"Hard reset done" with one."""

from __future__ import annotations

import shutil

import pytest

from services.evaluator.web import Asks, make_app, serve_http
from shared.config.operators import Tokens
from shared.runtime.net import free_port
from shared.storage.audit import AuditLog

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"  # Debian's: Playwright downloads none
TOKEN = "evaluation-page-token-0123456789"


@pytest.mark.timeout(120)
def test_stop_resume_and_a_hard_reset_on_the_evaluation_page(tmp_path):
    sync_api = pytest.importorskip("playwright.sync_api", reason="dev extra: playwright")
    asks, port = Asks("r0", 4, AuditLog(tmp_path / "audit.jsonl")), free_port()
    server = serve_http(make_app(asks, Tokens({"ana": TOKEN})), "127.0.0.1", port)
    try:
        with sync_api.sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
            page = browser.new_page()
            page.goto(f"http://127.0.0.1:{port}/")
            expect = sync_api.expect
            expect(page.locator("#progress")).to_have_text("0 of 4 forward episodes")
            page.fill("#reason", "a person in the corridor")
            page.click("#stop")  # no token typed: anyone may stop the robot
            expect(page.locator("#stopped")).to_be_visible()
            expect(page.locator("#msg")).to_have_text("stopped: the robot is held")
            expect(page.locator("#why")).to_have_text("by anonymous: a person in the corridor")
            assert asks.is_stopped()
            page.click("#resume")  # without a token: refused, still stopped
            expect(page.locator("#msg")).to_contain_text("operator token required")
            assert asks.is_stopped()
            page.fill("#token", TOKEN)
            page.click("#resume")
            expect(page.locator("#stopped")).to_be_hidden()
            assert not asks.is_stopped() and asks.stops[0]["resumed_by"] == "ana"
            rid, acked = asks.ask("forward violation")
            expect(page.locator("#alarm")).to_be_visible()
            expect(page.locator("#cause")).to_have_text(f"{rid}: forward violation")
            page.click("#done")
            expect(page.locator("#alarm")).to_be_hidden()
            assert acked.is_set() and asks.acked[0]["acked_by"] == "ana"
            server.should_exit = True  # the evaluator gone: the page says so, not its last state
            expect(page.locator("#contact")).to_have_text("no contact with the evaluator")
            browser.close()
    finally:
        server.should_exit = True
    # each on disk (fsync'ed before the page's answer), as training's audit log
    entries = AuditLog(tmp_path / "audit.jsonl").entries()
    assert [(e["event"], e.get("by")) for e in entries] == [
        ("stop", "anonymous"), ("resume", "ana"), ("hard_reset_requested", None),
        ("hard_reset_acked", "ana"),
    ]  # fmt: skip
    assert entries[0]["reason"] == "a person in the corridor" and entries[2]["id"] == rid
    assert entries[2]["episodes_done"] == 0 and entries[3]["waited_s"] > 0  # training's fields
    assert entries[3]["auto"] is False
