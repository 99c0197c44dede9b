"""The participant's connection-quality indicator, in headless Chromium, over real networks.

The trial page (``web_assets/study/study-live.js``) grades its connection from its own measured
input→state round trip and the lease lapses it is told of, with the thresholds of
:func:`app.netstats.quality`. Checked by cause, not by speed: the same page direct on loopback
says "good"; through :class:`tests.netproxy.NetProxyProcess` at 125 ms one-way (a ≥ 250 ms round
trip) it says "fair"; after three stalls longer than the lease (three stale lapses within a
minute) it says "poor". The page's ``rtt`` reaches the server in its inputs.
"""

from __future__ import annotations

import time

import httpx
import pytest

from app.server import ServerSettings
from app.study_live import StudySettings
from participants.study import StudyConfig
from tests.conftest import LiveServer, scaled
from tests.netproxy import NetProxyProcess

pytestmark = pytest.mark.browser
CRED = "net-browser-researcher-credential-1"


@pytest.fixture
def study_server(tmp_path):
    config = StudyConfig.shortened(seed=4, scenario_ids=("S2",), trial_timeout_s=30.0)
    settings = ServerSettings(study=StudySettings(
        db=str(tmp_path / "study.sqlite"), researcher_token=CRED, output_dir=str(tmp_path / "out"),
        config=config))
    server = LiveServer(settings=settings).start()
    yield server
    server.stop()


def _open_trial(browser, base: str, link: str):
    ctx = browser.new_context(viewport={"width": 1200, "height": 800})
    page = ctx.new_page()
    page.goto(base + link)
    page.click("#agree")
    page.click("#phase-done")
    page.locator("h2", has_text="Practice").wait_for(timeout=scaled(20) * 1000)
    page.click("#phase-done")
    page.locator("#start").click()
    page.wait_for_url("**/study/session/**", timeout=scaled(30) * 1000)
    page.locator("#study-go").wait_for(state="visible", timeout=scaled(60) * 1000)
    return ctx, page


def _quality_becomes(page, want: str, timeout_s: float) -> str:
    deadline = time.monotonic() + scaled(timeout_s)
    q = None
    while time.monotonic() < deadline:
        q = page.locator("#study-connection").get_attribute("data-quality")
        if q == want:
            return q
        time.sleep(0.2)
    return q


def test_the_connection_indicator_grades_round_trip_and_lapses(browser, study_server, artifacts):
    server = study_server
    new = lambda: httpx.post(server.url + "/study/api/researcher/participants",  # noqa: E731
                             headers={"Authorization": f"Bearer {CRED}"}).json()
    ctx, page = _open_trial(browser, server.url, new()["link"])
    try:
        assert _quality_becomes(page, "good", 20) == "good"
        assert page.locator("#study-connection").inner_text() == "Connection: good"
    finally:
        ctx.close()
    with NetProxyProcess(server.port, delay_s=0.125, jitter_s=0.01, stall_s=0.5, seed=2) as proxy:
        base = f"http://127.0.0.1:{proxy.port}"
        ctx, page = _open_trial(browser, base, new()["link"])
        try:
            got = _quality_becomes(page, "fair", 30)
            assert got == "fair", (got, page.evaluate("[window.iagfInput.state.latencies, "
                                                      "window.iagfStudyLive.net.lapses]"))
            rtts = page.evaluate("window.iagfInput.state.latencies")
            assert min(rtts) >= 2 * (0.125 - 0.01) * 1e3  # the grade's cause: the delay
            tab = page.url.rsplit("/", 1)[-1]
            for _ in range(3):  # three stalls longer than the lease: three stale lapses
                before = page.evaluate("window.iagfStudyLive.net.lapses.length")
                proxy.stall()
                deadline = time.monotonic() + scaled(15)
                while (page.evaluate("window.iagfStudyLive.net.lapses.length") == before
                       and time.monotonic() < deadline):
                    time.sleep(0.1)
            assert page.evaluate("window.iagfStudyLive.net.lapses.length") >= 3
            assert _quality_becomes(page, "poor", 10) == "poor"
            page.screenshot(path=str(artifacts / "network-indicator-poor.png"))
            # the page's inputs carry its round trip (rtt) and the server accepted them
            st = httpx.get(f"{server.url}/api/sessions/{tab}",
                           headers={"Authorization": f"Bearer {CRED}"}).json()
            assert st["input_accepted"] > 0
            assert "rtt" not in (page.evaluate("window.iagfInput.state.lastError") or "")
        finally:
            ctx.close()
