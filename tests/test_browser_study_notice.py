"""The server's word on the input shown on a study trial page (issue 20), in real Chromium.

In a study whose dead-man is on, the server moves the arm only while the gamepad's LB is held
(``app.session.input.InputLease.restrict(require_enable=True)``) and its state message says so
(``study.input.notice``). The trial page shows that notice while it stands and hides it once
LB is held — the participant learns why the arm does not move instead of guessing.
"""

from __future__ import annotations

import httpx
import pytest
from tests.conftest import LiveServer, scaled

from app.web.server import ServerSettings
from app.study.settings import StudySettings
from participants.study import StudyConfig

pytestmark = pytest.mark.browser
CRED = "browser-researcher-credential-03"

#: A standard gamepad whose stick is pushed up; LB (button 4) held while window.__lb.
PAD = """
window.__lb = false;
Object.defineProperty(Navigator.prototype, 'getGamepads', {configurable: true, value: () =>
  [{id: 'Study pad (STANDARD GAMEPAD)', index: 0, connected: true, mapping: 'standard',
    timestamp: performance.now(), axes: [0, -0.6, 0, 0],
    buttons: Array.from({length: 17}, (_, i) => i === 4 && window.__lb
      ? {pressed: true, touched: true, value: 1} : {pressed: false, touched: false, value: 0})},
   null, null, null]});
"""


@pytest.fixture
def study_server(tmp_path):
    config = StudyConfig.shortened(seed=5, scenario_ids=("S1",), trial_timeout_s=30.0, deadman=True)
    settings = ServerSettings(study=StudySettings(
        db=str(tmp_path / "study.sqlite"), researcher_token=CRED, output_dir=str(tmp_path / "out"),
        config=config))
    server = LiveServer(settings=settings).start()
    yield server
    server.stop()


def test_the_trial_page_shows_the_servers_dead_man_notice_until_lb_is_held(browser, study_server, artifacts):
    server = study_server
    ctx = page = None
    try:
        # device order is counterbalanced across participants: take the first whose first block
        # is the gamepad's (the dead-man is a gamepad button); each in its own browser context
        for _ in range(4):
            if ctx is not None:
                ctx.close()
            ctx = browser.new_context(viewport={"width": 1280, "height": 800})
            ctx.add_init_script(PAD)
            page = ctx.new_page()
            page.set_default_timeout(scaled(60) * 1000)
            created = httpx.post(server.url + "/study/api/researcher/participants",
                                 headers={"Authorization": f"Bearer {CRED}"}).json()
            page.goto(server.url + created["link"])
            page.click("#agree")
            page.click("#phase-done")  # tutorial
            page.locator("h2", has_text="Practice").wait_for()
            page.click("#phase-done")  # practice
            page.locator("#start").wait_for()
            if page.evaluate("window.iagfStudyStep")["device"] == "joystick":
                break
        else:
            raise AssertionError("no participant of four starts with the gamepad block")
        page.locator("#start").click()
        page.wait_for_url("**/study/session/**", timeout=scaled(20) * 1000)
        notice = page.locator("#study-input-notice")
        notice.wait_for(state="visible", timeout=scaled(90) * 1000)
        assert "Hold LB" in notice.inner_text()
        page.screenshot(path=str(artifacts / "browser_study_deadman_notice.png"))
        page.evaluate("window.__lb = true")
        notice.wait_for(state="hidden", timeout=scaled(30) * 1000)
    finally:
        if ctx is not None:
            ctx.close()
