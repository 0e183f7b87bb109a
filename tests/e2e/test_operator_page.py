"""The operator's page in a real browser (Debian's chromium driven by Playwright) against a
system started with `srrl up` in realtime, and the hard-reset protocol over HTTP.

Screenshots (desktop and phone width) go to the test's folder, or to $SRRL_SCREENSHOTS if set.
"""

from __future__ import annotations

import contextlib
import os
import time
from pathlib import Path

import httpx
import pytest

from .helpers import (
    CHROMIUM,
    SRRL,
    chromium,
    free_port,
    get_json,
    kill_group,
    start,
    stop,
    wait_for,
)

TOKEN = "e2e-operator-token-0123456789"
pytestmark = pytest.mark.skipif(
    not os.path.exists(CHROMIUM) and not os.environ.get("CI"),
    reason="Debian's chromium is not installed (apt-get install chromium); CI installs it",
)


def shots_dir(tmp_path: Path) -> Path:
    out = Path(os.environ.get("SRRL_SCREENSHOTS") or tmp_path / "screenshots")
    out.mkdir(parents=True, exist_ok=True)
    return out


def pending(url: str) -> list:
    return (get_json(f"{url}/api/status") or {}).get("pending_hard_resets") or []


def steps(url: str) -> int:
    return get_json(f"{url}/api/status")["steps"]


@pytest.mark.slow
@pytest.mark.timeout(420)
def test_operator_acks_a_hard_reset_and_stops_the_robot_in_a_browser(tmp_path):
    from playwright.sync_api import expect, sync_playwright

    port, shots = free_port(), shots_dir(tmp_path)
    url = f"http://127.0.0.1:{port}"
    cmd = [SRRL, "up", "--pacing", "realtime", "--profile", "small", "--max-steps", "100000"]
    env_token = {"SRRL_OPERATOR_TOKEN": TOKEN}
    os.environ.update(env_token)
    try:
        proc = start(
            [*cmd, "--out", str(tmp_path / "run"), "--http-port", str(port)], tmp_path / "up.log"
        )
    finally:
        del os.environ["SRRL_OPERATOR_TOKEN"]
    figures = {}
    try:
        wait_for(lambda: get_json(f"{url}/api/status"), 90, "the supervisor's API")
        with sync_playwright() as pw:
            browser = chromium(pw)
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            page.goto(url)
            expect(page.locator("#conn")).to_contain_text("live", timeout=30_000)
            # --- a hard reset: impossible to miss ---------------------------------------------
            expect(page.locator("#alarm")).to_be_visible(timeout=120_000)
            seen = time.time()
            hr = pending(url)[0]
            figures["request_to_page_s"] = seen - hr["requested_at"]
            assert "HARD RESET PENDING" in page.title()
            expect(page.locator("#mode")).to_have_text("held")
            page.screenshot(path=str(shots / "desktop-pending.png"), full_page=True)
            phone = browser.new_page(viewport={"width": 390, "height": 844}, is_mobile=True)
            phone.goto(url)
            expect(phone.locator("#alarm")).to_be_visible(timeout=10_000)
            phone.screenshot(path=str(shots / "phone-pending.png"), full_page=True)
            # --- no token, a wrong token: the robot stays held ----------------------------------
            ack_url = f"{url}/api/hard-resets/{hr['id']}/ack"
            held_at = steps(url)
            assert httpx.post(ack_url).status_code == 401
            assert (
                httpx.post(
                    ack_url, headers={"Authorization": "Bearer wrong-token-000000"}
                ).status_code
                == 403
            )
            time.sleep(1.0)
            assert steps(url) == held_at and pending(url), "the robot moved without a valid ack"
            # --- the operator types the token and clicks "Hard reset done" ----------------------
            page.fill("#token", TOKEN)
            clicked = time.monotonic()
            page.click(f"button[data-id='{hr['id']}']")
            wait_for(lambda: steps(url) > held_at, 30, "the robot to move after the ack", 0.01)
            figures["click_to_moving_s"] = time.monotonic() - clicked
            expect(page.locator("#alarm")).to_be_hidden(timeout=10_000)
            expect(page.locator("#audit")).to_contain_text("hard reset acked", timeout=10_000)
            expect(page.locator("#audit")).to_contain_text("by operator")
            first = int(page.locator("#counters dd").first.inner_text().replace(",", ""))
            wait_for(
                lambda: (
                    int(page.locator("#counters dd").first.inner_text().replace(",", "")) > first
                ),
                20,
                "the page's step counter",
            )
            # --- Stop holds the robot within one control period --------------------------------
            page.click("#stop")
            stopped = steps(url)
            time.sleep(1.0)
            assert steps(url) <= stopped + 1, "the robot moved on after Stop"
            expect(page.locator("#mode")).to_have_text("held", timeout=5_000)
            expect(page.locator("#reason")).to_contain_text("stopped")
            page.screenshot(path=str(shots / "desktop-stopped.png"), full_page=True)
            page.click("#resume")
            wait_for(lambda: steps(url) > stopped + 1, 30, "the robot to move after Resume")
            expect(page.locator("#audit")).to_contain_text("resume")
            browser.close()
        assert stop(proc, timeout=15) == 0
    finally:
        kill_group(proc)
    print("operator page figures:", figures, "screenshots:", shots)
    (tmp_path / "figures.txt").write_text(repr(figures))
    assert figures["request_to_page_s"] < 5.0
    assert figures["click_to_moving_s"] < 5.0


def lone_supervisor(tmp_path: Path, port: int, n: int = 1):
    """A supervisor alone (--auto-ack, no token): it waits for the others, its API serves."""
    cmd = [
        str(Path(SRRL).with_name("srrl-supervisor")),
        "--max-steps",
        "10",
        "--auto-ack",
        "--profile",
        "small",
        "--out",
        str(tmp_path / f"run{n}"),
        "--http-port",
        str(port),
        "--listen",
        f"tcp/127.0.0.1:{free_port()}",
    ]
    p = start(cmd, tmp_path / f"supervisor{n}.log")
    wait_for(lambda: get_json(f"http://127.0.0.1:{port}/api/status"), 60, "the supervisor's API")
    return p


@contextlib.contextmanager
def live_page(url: str):
    """The page at `url` in a headless chromium, once it says "live" (its event stream is up)."""
    from playwright.sync_api import expect, sync_playwright

    with sync_playwright() as pw:
        browser = chromium(pw)
        page = browser.new_page()
        page.goto(url)
        expect(page.locator("#conn")).to_contain_text("live", timeout=30_000)
        yield page
        browser.close()


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_the_page_reconnects_after_the_supervisor_restarts(tmp_path):
    from playwright.sync_api import expect

    port = free_port()
    url = f"http://127.0.0.1:{port}"

    def supervisor(n: int):
        return lone_supervisor(tmp_path, port, n)

    first = supervisor(1)
    try:
        with live_page(url) as page:
            assert stop(first) == 0
            expect(page.locator("#conn")).to_contain_text("reconnecting", timeout=10_000)
            second = supervisor(2)
            try:
                expect(page.locator("#conn")).to_contain_text("live", timeout=30_000)
            finally:
                stop(second)
    finally:
        kill_group(first)


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_without_tokens_the_pages_resume_releases_its_stop(tmp_path, monkeypatch):
    """--auto-ack and no operator token (simulation): the page's Stop holds the robot, and its
    Resume releases it as it was stopped — without asking for a token none could match."""
    from playwright.sync_api import expect

    monkeypatch.delenv("SRRL_OPERATOR_TOKEN", raising=False)
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    proc = lone_supervisor(tmp_path, port)
    try:
        with live_page(url) as page:
            expect(page.locator("#token")).to_have_value("")
            page.click("#stop")
            expect(page.locator("#reason")).to_contain_text("stopped", timeout=5_000)
            expect(page.locator("#resume")).to_be_visible()
            page.click("#resume")
            expect(page.locator("#message")).to_have_text("Resumed.", timeout=5_000)
            expect(page.locator("#resume")).to_be_hidden(timeout=5_000)
        assert get_json(f"{url}/api/status")["stopped"] is None
        audit = [(e["event"], e["by"]) for e in get_json(f"{url}/api/audit")]
        assert audit == [("stop", "anonymous"), ("resume", "anonymous")]
        assert stop(proc) == 0
    finally:
        kill_group(proc)
