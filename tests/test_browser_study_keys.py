"""A study trial page's controls and the drive keys (issue 20), in real Chromium.

The participant opens a real trial page (the real study server, consent → tutorial → practice →
Start). Every control there is used — the input panel's header (collapse, expand), viser's
panel toggle, the SpaceMouse button where the block uses one, and the "Start trial" button is
given focus — then the drive keys are pressed: none of them reaches a control ("Start trial"
is not pressed by Space, the panel keeps its state), and none drives (a study drives with its
block's device only); the block's device then drives: the server's lease carries its motion.
"""

from __future__ import annotations

import time

import httpx
import pytest
from tests.conftest import STUDY_DEVICES as DEVICES, LiveServer, scaled

from app.web.server import ServerSettings
from app.study.settings import StudySettings
from participants.study import StudyConfig

pytestmark = pytest.mark.browser
CRED = "browser-researcher-credential-02"

KEYS = ["KeyW", "KeyA", "KeyS", "KeyD", "ArrowUp", "ArrowDown", "ArrowLeft", "ArrowRight", "Space"]


@pytest.fixture
def study_server(tmp_path):
    config = StudyConfig.shortened(seed=4, scenario_ids=("S2",), trial_timeout_s=30.0)
    settings = ServerSettings(study=StudySettings(
        db=str(tmp_path / "study.sqlite"), researcher_token=CRED, output_dir=str(tmp_path / "out"),
        config=config))
    server = LiveServer(settings=settings).start()
    yield server
    server.stop()


def lease_of(server, tab: str) -> dict | None:
    r = httpx.get(f"{server.url}/api/sessions/{tab}", headers={"Authorization": f"Bearer {CRED}"})
    return r.json().get("lease") if r.status_code == 200 else None


def test_drive_keys_reach_no_control_of_a_study_trial_page(browser, study_server, artifacts):
    server = study_server
    created = httpx.post(server.url + "/study/api/researcher/participants",
                         headers={"Authorization": f"Bearer {CRED}"}).json()
    ctx = browser.new_context(viewport={"width": 1400, "height": 900})
    ctx.add_init_script(DEVICES)
    page = ctx.new_page()
    page.set_default_timeout(scaled(60) * 1000)
    try:
        page.goto(server.url + created["link"])
        page.click("#agree")
        page.click("#phase-done")  # tutorial
        page.locator("h2", has_text="Practice").wait_for()
        page.click("#phase-done")  # practice
        page.locator("#start").click()
        page.wait_for_url("**/study/session/**", timeout=scaled(20) * 1000)
        tab = page.url.rsplit("/", 1)[-1]
        go = page.locator("#study-go")
        go.wait_for(state="visible")
        page.wait_for_function("!document.getElementById('study-go').disabled", timeout=scaled(120) * 1000)
        study = page.evaluate("window.iagfInput.study")
        panel = page.locator("#iagf-input-panel")
        # every control of the page, used
        head = panel.locator(".iagf-head")
        for _ in range(2):
            was = page.evaluate("document.getElementById('iagf-input-panel').classList.contains('collapsed')")
            head.click(force=True)
            page.wait_for_function(f"document.getElementById('iagf-input-panel').classList.contains('collapsed') !== {str(was).lower()}")
        if panel.locator("#iagf-connect-spacemouse").count():
            panel.locator("#iagf-connect-spacemouse").click(force=True)
        # each button as its own DOM node: a locator's nth=i re-resolves on every call, and the
        # panel toggle's first click hides the panel's buttons, so nth=i could then be "Start trial"
        for button in page.query_selector_all("button:visible"):
            if button.get_attribute("id") == "study-go":
                continue
            for _ in range(2):  # viser's own (panel toggle, …): used, then put back
                if button.is_visible():
                    button.click(force=True)
        assert page.evaluate("window.iagfStudyLive.phase") == "ready", "a click reached 'Start trial'"
        collapsed = page.evaluate("document.getElementById('iagf-input-panel').classList.contains('collapsed')")
        page.evaluate("document.getElementById('study-go').focus()")
        for k in KEYS:
            page.keyboard.press(k)
        time.sleep(0.5)
        phase = page.evaluate("window.iagfStudyLive.phase")
        assert phase == "ready", f"a drive key pressed the focused 'Start trial' (phase {phase})"
        assert page.evaluate("document.getElementById('iagf-input-panel').classList.contains('collapsed')") == collapsed
        if study:  # the page knows the block's device: the keys drive nothing
            page.keyboard.down("KeyW")
            time.sleep(0.5)
            assert page.evaluate("window.iagfInput.state.u") == [0, 0]
            page.keyboard.up("KeyW")
        # the block's device drives: the server's lease carries +x
        page.evaluate("window.__drive = true")
        deadline = time.monotonic() + scaled(30)
        lease = None
        while time.monotonic() < deadline:
            lease = lease_of(server, tab)
            if lease and lease["live"] and lease["u"][0] > 0.5:
                break
            time.sleep(0.05)
        else:
            raise AssertionError(f"the server never saw the device's command: {lease}")
        page.screenshot(path=str(artifacts / "browser_study_keys.png"))
    finally:
        ctx.close()
