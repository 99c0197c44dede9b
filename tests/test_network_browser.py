"""The participant's connection-quality indicator, in headless Chromium, over real networks.

The trial page (``web_assets/study/study-live.js``) grades its connection from its own measured
input→state round trip and the lease lapses it is told of, with the thresholds of
:func:`app.session.netstats.quality`. Checked by cause, not by speed (see the test).
"""

from __future__ import annotations

import math
import time

import httpx
import pytest

from app.web.server import ServerSettings
from app.study.settings import StudySettings
from participants.study import StudyConfig
from app.session.netstats import quality
from tests.conftest import STUDY_DEVICES, LiveServer, scaled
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
    ctx.add_init_script(STUDY_DEVICES)  # at rest: window.__drive unset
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


def _shown(page) -> tuple[str, float | None, int]:
    """The indicator's grade and what it was computed from (its round trip p95 [ms], lapses)."""
    loc = page.locator("#study-connection")
    rtt = loc.get_attribute("data-rtt")
    return (loc.get_attribute("data-quality"), float(rtt) if rtt else None,
            int(loc.get_attribute("data-lapses") or 0))


def _measured(page, timeout_s: float) -> tuple[str, float | None, int]:
    """The indicator once the page has measured a round trip (a bound on a hang)."""
    deadline = time.monotonic() + scaled(timeout_s)
    shown = _shown(page)
    while shown[1] is None and time.monotonic() < deadline:
        time.sleep(0.2)
        shown = _shown(page)
    assert shown[1] is not None, "the page measured no round trip"
    return shown


GRADES = [(None, 0.0), (40.0, 0.0), (200.0, 0.0), (200.1, 0.0), (150.0, 1.0), (399.0, 2.0),
          (400.0, 0.0), (100.0, 3.0)]


def test_the_connection_indicator_grades_round_trip_and_lapses(browser, study_server, artifacts):
    """What the grade shows follows from what the page measured, by the server's own rule —
    not how fast this machine is: the page's grade of every (round trip, lapses) pair equals
    ``app.session.netstats.quality``; behind a 125 ms one-way delay every round trip is ≥ 230 ms, so the
    grade is not "good"; three stalls over the lease are three lapses, so it is "poor"."""
    server = study_server
    new = lambda: httpx.post(server.url + "/study/api/researcher/participants",  # noqa: E731
                             headers={"Authorization": f"Bearer {CRED}"}).json()
    ctx, page = _open_trial(browser, server.url, new()["link"])
    try:
        for rtt, lapses in GRADES:  # the page's thresholds are the server's
            assert page.evaluate(f"window.iagfStudyLive.gradeOf({'null' if rtt is None else rtt}, "
                                 f"{lapses})") == quality(rtt, lapses), (rtt, lapses)
        grade, rtt, lapses = _measured(page, 20)
        assert grade == quality(rtt, lapses)  # direct on loopback: whatever the host's load gives
        assert page.locator("#study-connection").inner_text() == f"Connection: {grade}"
    finally:
        ctx.close()
    with NetProxyProcess(server.port, delay_s=0.125, jitter_s=0.01, stall_s=0.5, seed=2) as proxy:
        base = f"http://127.0.0.1:{proxy.port}"
        ctx, page = _open_trial(browser, base, new()["link"])
        try:
            grade, rtt, lapses = _measured(page, 30)
            rtts = page.evaluate("window.iagfInput.state.latencies")
            assert min(rtts) >= 2 * (0.125 - 0.01) * 1e3  # the delay is in every round trip ...
            assert grade in ("fair", "poor") and grade == quality(rtt, lapses)  # ... so not "good"
            tab = page.url.rsplit("/", 1)[-1]
            for _ in range(3):  # three stalls longer than the lease: three stale lapses
                # each from a live connection: a lapse is the page's live → stale transition, so
                # a stall that starts before the page has seen the lease back makes none
                deadline = time.monotonic() + scaled(15)
                while not page.evaluate("window.iagfStudyLive.net.live") and time.monotonic() < deadline:
                    time.sleep(0.1)
                assert page.evaluate("window.iagfStudyLive.net.live")
                before = page.evaluate("window.iagfStudyLive.net.lapses.length")
                proxy.stall()
                deadline = time.monotonic() + scaled(15)
                while (page.evaluate("window.iagfStudyLive.net.lapses.length") == before
                       and time.monotonic() < deadline):
                    time.sleep(0.1)
            assert page.evaluate("window.iagfStudyLive.net.lapses.length") >= 3
            deadline = time.monotonic() + scaled(5)
            while _shown(page)[0] != "poor" and time.monotonic() < deadline:
                time.sleep(0.2)
            assert _shown(page)[0] == "poor"
            page.screenshot(path=str(artifacts / "network-indicator-poor.png"))
            # the page's inputs carry its round trip (rtt) and the server accepted them
            st = httpx.get(f"{server.url}/api/sessions/{tab}",
                           headers={"Authorization": f"Bearer {CRED}"}).json()
            assert st["input_accepted"] > 0
            assert "rtt" not in (page.evaluate("window.iagfInput.state.lastError") or "")
        finally:
            ctx.close()


def test_the_dashboard_shows_each_recorded_trials_network(browser, study_server):
    """One live trial by the scripted participant; the dashboard's recorded-trials row shows the
    network summary the server stored for it (the same numbers, its grade)."""
    from participants.storage import StudyStore
    from tests.study_live_driver import Participant

    server = study_server
    created = httpx.post(server.url + "/study/api/researcher/participants",
                         headers={"Authorization": f"Bearer {CRED}"}).json()
    p = Participant(server.url, created["token"])
    step = p.next()
    p.call("POST", "/consent", json={"version": step["version"]})
    p.call("POST", "/phase/tutorial/done")
    step = p.call("POST", "/phase/practice/done").json()
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(1) as pool:  # its own thread: Playwright's loop runs in this one
        run = pool.submit(p.run_trial, step["index"]).result()
    p.close()
    assert run.last["study"]["state"] == "committed"
    store = StudyStore(server.app.state.iagf.settings.study.db)
    try:
        net = store.trial(store.participants(store.study_ids()[0])[0].id, step["index"]).network
    finally:
        store.close()
    assert net is not None
    ctx = browser.new_context()
    page = ctx.new_page()
    try:
        page.goto(server.url + "/study/researcher")
        page.fill("#cred", CRED)
        page.click("#login")
        page.click("button.show-recordings")
        label = page.locator("span.net").first
        label.wait_for(timeout=scaled(10) * 1000)
        text = label.inner_text()
        js_round = lambda v: math.floor(v + 0.5)  # noqa: E731  (Math.round)
        assert f"RTT {js_round(net['rtt_p50_ms'])}/{js_round(net['rtt_p95_ms'])} ms" in text, text
        assert f"{int(net['stale_lapses'])} lapse" in text and f"held {net['held_s']:.2f} s" in text
        assert label.get_attribute("data-quality") in ("good", "fair", "poor")
    finally:
        ctx.close()
