"""The study flow in headless Chromium: the trial page's "Start trial" waits for the drawn scene
("Loading the scene…" until then); a hidden tab pauses the trial — the trial clock stands still,
a full-page "Paused — click to continue" overlay shows, a click continues, and the pause is
recorded with its duration; a second tab on the open trial page is told so; the break screen
between device blocks. Screenshots go to artifacts/."""

from __future__ import annotations

import time

import httpx
import pytest

from app.web.server import ServerSettings
from app.study.settings import StudySettings
from participants.storage import StudyStore
from participants.study import StudyConfig
from tests.conftest import LiveServer, scaled

pytestmark = pytest.mark.browser
CRED = "browser-researcher-credential-02"
#: a gamepad at rest (the page then sends zero deflection at 60 Hz); `__hide(bool)` fakes the
#: page being hidden / shown (document.hidden + visibilitychange, what a switch of tabs does)
INIT = """
SpeechSynthesis.prototype.speak = function (u) {};
const buttons = Array.from({length: 17}, () => ({pressed: false, touched: false, value: 0}));
Object.defineProperty(Navigator.prototype, 'getGamepads', {configurable: true, value: () =>
  [{id: 'Xbox 360 Controller (STANDARD GAMEPAD)', index: 0, connected: true, mapping: 'standard',
    timestamp: performance.now(), axes: [0, 0, 0, 0], buttons}, null, null, null]});
window.__hidden = false;
Object.defineProperty(Document.prototype, 'hidden', {configurable: true, get: () => window.__hidden});
window.__hide = (h) => { window.__hidden = h; document.dispatchEvent(new Event('visibilitychange')); };
"""


def server_with(tmp_path, **config):
    cfg = StudyConfig.shortened(seed=4, scenario_ids=("S1",), methods=("NA",), **config)
    settings = ServerSettings(study=StudySettings(
        db=str(tmp_path / "study.sqlite"), researcher_token=CRED, output_dir=str(tmp_path / "out"),
        config=cfg))
    return LiveServer(settings=settings).start()


def participant(server):
    return httpx.post(server.url + "/study/api/researcher/participants",
                      headers={"Authorization": f"Bearer {CRED}"}).json()


def test_start_waits_for_the_scene_and_a_hidden_tab_pauses_the_clock(browser, tmp_path, artifacts):
    server = server_with(tmp_path, trial_timeout_s=4.0)
    created = participant(server)
    ctx = browser.new_context(viewport={"width": 1280, "height": 800})
    ctx.add_init_script(INIT)
    page = ctx.new_page()
    try:
        page.goto(server.url + created["link"])
        page.click("#agree")
        page.click("#phase-done")
        page.locator("h2", has_text="Practice").wait_for()
        page.click("#phase-done")
        page.locator("#start").click()
        page.wait_for_url("**/study/session/**", timeout=scaled(20) * 1000)
        trial_url = page.url
        go = page.locator("#study-go")
        go.wait_for(state="visible", timeout=scaled(60) * 1000)
        # whenever the button is enabled the scene is drawn; before that it says it is loading
        first = page.evaluate("""() => { const b = document.getElementById('study-go');
            return {disabled: b.disabled, text: b.textContent,
                    drawn: document.body.innerText.includes('How to steer')}; }""")
        assert first["disabled"] or first["drawn"], first
        if first["disabled"]:
            assert first["text"] == "Loading the scene…"
            page.screenshot(path=str(artifacts / "study_flow_loading.png"))
        page.wait_for_function("!document.getElementById('study-go').disabled", timeout=scaled(60) * 1000)
        assert page.evaluate("document.body.innerText.includes('How to steer')")
        assert go.inner_text() == "Start trial"
        # a second tab on the same open trial page is told so, and does not take the trial
        other = ctx.new_page()
        other.goto(trial_url)
        assert "open in another tab" in other.locator("#other-tab").inner_text()
        other.screenshot(path=str(artifacts / "study_flow_other_tab.png"))
        other.close()
        go.click()
        page.wait_for_function("window.iagfStudyLive.study && window.iagfStudyLive.study.t > 0.5",
                               timeout=scaled(30) * 1000)
        page.evaluate("window.__hide(true)")
        overlay = page.locator("#study-pause")
        overlay.wait_for(state="visible", timeout=scaled(20) * 1000)
        t1 = page.evaluate("window.iagfStudyLive.study.t")
        time.sleep(1.5)
        t2 = page.evaluate("window.iagfStudyLive.study.t")
        assert t2 == t1 and t1 < 4.0  # the trial clock stood still while hidden
        assert "Paused — click to continue" in overlay.inner_text()
        page.evaluate("window.__hide(false)")
        page.screenshot(path=str(artifacts / "study_flow_paused.png"))
        time.sleep(0.5)
        assert page.evaluate("window.iagfStudyLive.study.t") == t1  # visible again: still paused
        overlay.click()
        overlay.wait_for(state="hidden", timeout=scaled(20) * 1000)
        page.wait_for_function(f"window.iagfStudyLive.study.t > {t1} + 0.2", timeout=scaled(20) * 1000)
        # to the timeout, the commit and back home; a starved browser (2 shared cores) may stop
        # sending for over PAUSE_STALE_S, which pauses the trial again: continue each such pause
        deadline = time.monotonic() + scaled(90)
        while "/session/" in page.url and time.monotonic() < deadline:
            if overlay.is_visible():
                overlay.click()
            time.sleep(0.5)
        page.wait_for_url("**/study/", timeout=scaled(30) * 1000)
    finally:
        ctx.close()
        server.stop()
    store = StudyStore(tmp_path / "study.sqlite")
    p = store.participant_by_token(created["token"])
    row = store.trials(p.id)[0]
    pauses = store.events_of(p.id, "trial_pause")
    store.close()
    assert row.status == "timeout" and row.duration_s == pytest.approx(4.0, abs=2e-3)
    assert len(pauses) >= 1 and pauses[0]["data"]["reason"] in ("hidden", "stale")  # stale: a starved browser
    assert pauses[0]["data"]["duration_s"] >= 2.0 and pauses[0]["data"]["t"] == pytest.approx(t1, abs=0.05)


def test_the_break_screen_comes_between_device_blocks(browser, tmp_path, artifacts):
    from iagf.metrics import TrialMetrics
    from participants.questionnaires import CAS_KEYS, SUS_KEYS
    from participants.study_service import StudyService

    server = server_with(tmp_path, breaks=True)
    created = participant(server)
    # block 1 done through the service on the same database (its trial and its two forms)
    store = StudyStore(tmp_path / "study.sqlite")
    service = StudyService(store, store.study_ids()[-1], recordings_dir=tmp_path / "rec")
    p = service.authenticate(created["token"])
    service.consent(p, service.config.consent.version)
    service.phase_done(p, "tutorial"), service.phase_done(p, "practice")
    step = service.next_step(p)
    service.begin_trial(p, step["index"])
    nan = float("nan")
    service.end_trial(p, step["index"], status="timeout", duration_s=5.0,
                      metrics=TrialMetrics(nan, nan, nan, nan))
    while (step := service.next_step(p))["kind"] == "questionnaire":
        inst = step["instrument"]
        service.submit_questionnaire(
            p, device=step["device"], mode_label=step["mode_label"], instrument=inst,
            answers={k: 50.0 for k in CAS_KEYS} if inst == "CAS" else {k: 3 for k in SUS_KEYS},
            touched={k: True for k in CAS_KEYS} if inst == "CAS" else None)
    assert step["kind"] == "break"
    store.close()
    ctx = browser.new_context(viewport={"width": 1100, "height": 760})
    page = ctx.new_page()
    try:
        page.goto(server.url + created["link"])
        title = page.locator("#break-title")
        title.wait_for(timeout=scaled(20) * 1000)
        assert title.inner_text() == "Break — take a rest; continue when ready"
        page.screenshot(path=str(artifacts / "study_flow_break.png"))
        page.click("#break-done")
        page.locator("#start").wait_for(timeout=scaled(20) * 1000)  # the next block's first trial
        assert "trial 2 of 2" in page.locator("main").inner_text().lower()
    finally:
        ctx.close()
        server.stop()
