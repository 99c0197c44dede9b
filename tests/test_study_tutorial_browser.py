"""The live tutorial in headless Chromium: the participant page opens it, the 3-D page lists the
steps, a faked gamepad does them one by one, each is checked off only when the server has judged
it done, and "Continue" stays disabled until every step is; then the practice follows."""

from __future__ import annotations

import httpx
import pytest

from app.web.server import ServerSettings
from app.study.settings import StudySettings
from participants.storage import StudyStore
from participants.study import StudyConfig
from tests.conftest import LiveServer, scaled

pytestmark = pytest.mark.browser
CRED = "browser-researcher-credential-03"

#: A gamepad that does the step the page shows now: steer toward C, let go, grasp B, then go to
#: the item the page names (the switch prompt) and grasp it. `window.__pilot` turns it on.
INIT = """
SpeechSynthesis.prototype.speak = function (u) {};
window.__pilot = false;
const buttons = Array.from({length: 17}, () => ({pressed: false, touched: false, value: 0}));
function pilot() {
  buttons[0].pressed = false;
  const L = window.iagfStudyLive, s = L && L.study, srv = window.iagfInput && window.iagfInput.state.server;
  if (!window.__pilot || !s || !s.steps || !srv || !s.started) return [0, 0];
  const now = s.steps.find((x) => x.now);
  if (!now || now.id === "stop") return [0, 0];
  const item = now.id === "steer" ? "C" : now.id === "grasp" ? "B" : s.target;
  const g = s.goals[item], dx = g[0] - srv.x[0], dy = g[1] - srv.x[1], n = Math.hypot(dx, dy);
  const speed = Math.hypot(srv.x_dot[0], srv.x_dot[1]);
  if (n < 0.006) {
    if (now.id !== "steer" && speed < 0.02) buttons[0].pressed = (Math.floor(performance.now() / 300) % 2) === 0;
    return [0, 0];
  }
  const k = Math.min(1, n / 0.05) * 0.8;
  return [-dy / n * k, -dx / n * k];  // standard mapping: u_x = -axis1, u_y = -axis0
}
Object.defineProperty(Navigator.prototype, 'getGamepads', {configurable: true, value: () => {
  const a = pilot();
  return [{id: 'Xbox 360 Controller (STANDARD GAMEPAD)', index: 0, connected: true, mapping: 'standard',
           timestamp: performance.now(), axes: [a[0], a[1], 0, 0], buttons}, null, null, null];
}});
"""


def test_tutorial_steps_complete_only_when_done_and_continue_gates(browser, tmp_path, artifacts):
    config = StudyConfig.shortened(seed=4, scenario_ids=("S1",), methods=("NA",), guided_phases=True,
                                   tutorial_s=300.0)
    server = LiveServer(settings=ServerSettings(study=StudySettings(
        db=str(tmp_path / "study.sqlite"), researcher_token=CRED, output_dir=str(tmp_path / "out"),
        config=config))).start()
    created = httpx.post(server.url + "/study/api/researcher/participants",
                         headers={"Authorization": f"Bearer {CRED}"}).json()
    ctx = browser.new_context(viewport={"width": 1280, "height": 800})
    ctx.add_init_script(INIT)
    page = ctx.new_page()
    try:
        page.goto(server.url + created["link"])
        page.click("#agree")
        assert page.locator("#phase-done").count() == 0  # no "finished" before the tutorial is done
        page.click("#phase-open")
        page.wait_for_url("**/study/phase/**", timeout=scaled(20) * 1000)
        page.wait_for_function("!document.getElementById('study-go').disabled", timeout=scaled(90) * 1000)
        steps = page.locator("#study-steps li")
        # the list comes with the phase's first state message, which may follow the scene
        page.wait_for_function("document.querySelectorAll('#study-steps li').length === 4",
                               timeout=scaled(30) * 1000)
        assert steps.count() == 4
        assert page.locator("#study-steps li[data-done='true']").count() == 0
        page.click("#study-go")
        page.wait_for_function("window.iagfStudyLive.study && window.iagfStudyLive.study.started",
                               timeout=scaled(20) * 1000)
        cont = page.locator("#study-continue")
        assert cont.is_visible() and cont.is_disabled()
        page.screenshot(path=str(artifacts / "study_tutorial_start.png"))
        assert page.evaluate("fetch('/study/api/me/phase/tutorial/done', {method: 'POST', headers: "
                             "{'X-Participant-Token': sessionStorage.getItem('iagf-token')}}).then(r => r.status)") == 409
        page.evaluate("window.__pilot = true")
        seen = []
        for n in range(1, 5):  # the steps are checked off one by one, in order, and only then
            page.wait_for_function(f"document.querySelectorAll(\"#study-steps li[data-done='true']\").length >= {n}",
                                   timeout=scaled(120) * 1000)
            done = page.evaluate("Array.from(document.querySelectorAll(\"#study-steps li[data-done='true']\")).map(l => l.dataset.step)")
            seen.append(done)
            if len(done) < 4:
                assert cont.is_disabled()
            if n == 2:
                page.screenshot(path=str(artifacts / "study_tutorial_steps.png"))
        assert seen[-1] == ["steer", "stop", "grasp", "switch"]
        assert all(s == seen[-1][:len(s)] for s in seen)
        page.wait_for_function("!document.getElementById('study-continue').disabled", timeout=scaled(30) * 1000)
        page.screenshot(path=str(artifacts / "study_tutorial_done.png"))
        cont.click()
        page.wait_for_url("**/study/", timeout=scaled(30) * 1000)
        page.locator("h2", has_text="Practice").wait_for(timeout=scaled(20) * 1000)
        assert page.locator("#practice-list li").count() == 2  # one per mode and device (1 × 2)
        page.screenshot(path=str(artifacts / "study_practice_list.png"))
        text = page.evaluate("document.body.innerText")
        for hidden in ("IAGF", "NA ", "SA "):
            assert hidden not in text
    finally:
        ctx.close()
        server.stop()
    store = StudyStore(tmp_path / "study.sqlite")
    p = store.participant_by_token(created["token"])
    assert [e["data"]["step"] for e in store.events_of(p.id, "tutorial_step")] == ["steer", "stop", "grasp", "switch"]
    assert store.participant(p.id).tutorial_done
    store.close()
