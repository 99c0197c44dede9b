"""A participant's live trial in headless Chromium: from the personal link through consent and
the phases to the 3-D trial page, which hides the method and the researcher overlay; a faked
gamepad steers toward the announced goal and the server's switch prompt reaches the page,
which names the new goal aloud (``speechSynthesis.speak`` is wrapped by an init script)."""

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
CRED = "browser-researcher-credential-01"

#: Wrap speech and fake a gamepad whose stick points at the goal the page was told to pursue.
INIT = """
window.__spoken = [];
SpeechSynthesis.prototype.speak = function (u) { window.__spoken.push(u.text); };
window.__autopilot = false;
function stick() {
  const s = window.iagfStudyLive && window.iagfStudyLive.study, srv = window.iagfInput && window.iagfInput.state.server;
  if (!window.__autopilot || !s || !srv || !s.started) return [0, 0];
  const g = s.goals[s.target], dx = g[0] - srv.x[0], dy = g[1] - srv.x[1], n = Math.hypot(dx, dy);
  if (n < 0.01) return [0, 0];
  const k = Math.min(1, n / 0.05) * 0.9;
  return [-dy / n * k, -dx / n * k];  // standard mapping: u_x = -axis1, u_y = -axis0
}
const buttons = Array.from({length: 17}, () => ({pressed: false, touched: false, value: 0}));
Object.defineProperty(Navigator.prototype, 'getGamepads', {configurable: true, value: () => {
  const a = stick();
  return [{id: 'Xbox 360 Controller (STANDARD GAMEPAD)', index: 0, connected: true, mapping: 'standard',
           timestamp: performance.now(), axes: [a[0], a[1], 0, 0], buttons}, null, null, null];
}});
"""


@pytest.fixture
def study_server(tmp_path):
    config = StudyConfig.shortened(seed=4, scenario_ids=("S2",), trial_timeout_s=30.0)
    settings = ServerSettings(study=StudySettings(
        db=str(tmp_path / "study.sqlite"), researcher_token=CRED, output_dir=str(tmp_path / "out"),
        config=config))
    server = LiveServer(settings=settings).start()
    yield server, tmp_path
    server.stop()


def test_participant_page_hides_the_method_and_speaks_the_switch_prompt(browser, study_server, artifacts):
    server, tmp = study_server
    created = httpx.post(server.url + "/study/api/researcher/participants",
                         headers={"Authorization": f"Bearer {CRED}"}).json()
    ctx = browser.new_context(viewport={"width": 1400, "height": 900})
    ctx.add_init_script(INIT)
    page = ctx.new_page()
    try:
        page.goto(server.url + created["link"])
        assert "#t=" not in page.url  # the token leaves the address bar at once
        page.click("#agree")
        page.click("#phase-done")  # tutorial
        page.locator("h2", has_text="Practice").wait_for()
        page.click("#phase-done")  # practice
        page.locator("#start").click()  # open the first trial
        page.wait_for_url("**/study/session/**", timeout=scaled(20) * 1000)
        tab = page.url.rsplit("/", 1)[-1]
        go = page.locator("#study-go")
        go.wait_for(state="visible", timeout=scaled(60) * 1000)  # the scene is connected, the trial ready
        hud = page.locator("#study-hud").inner_text().lower()
        assert "mode 1" in hud and "trial 1 of 6" in hud and "back to" not in hud
        # the page's "start" waits for its own scene connection; the server builds the session's
        # view on its publisher thread (slower on a busy machine): wait for that, not a time
        deadline = time.monotonic() + scaled(60)
        while True:
            status = httpx.get(f"{server.url}/api/sessions/{tab}",
                               headers={"Authorization": f"Bearer {CRED}"}).json()
            if (status.get("scene") or {}).get("built") or time.monotonic() > deadline:
                break
            time.sleep(0.2)
        assert status["method"].startswith("Mode ") and status["state"]["method"] == status["method"]
        scene = status["scene"]
        assert scene["built"] and scene["participant"] and scene["panel"] is False
        assert not any(v["visible"] for v in scene["overlay"].values())
        assert not any(scene["arrows"].values())
        # "Start trial" is enabled once the page has drawn the scene (study-live.js sceneWatch)
        page.wait_for_function("!document.getElementById('study-go').disabled", timeout=scaled(120) * 1000)
        go.click()
        page.evaluate("window.__autopilot = true")
        deadline = time.monotonic() + scaled(40)
        while time.monotonic() < deadline and len(page.evaluate("window.__spoken")) < 2:
            time.sleep(0.2)
        spoken = page.evaluate("window.__spoken")
        store = StudyStore(tmp / "study.sqlite")
        trial = store.trials(store.participant_by_token(created["token"]).id)[0]
        store.close()
        assert spoken[:2] == [f"Go to item {trial.task.goals[0]}", f"Switch to item {trial.task.goals[1]}"]
        page.locator("#study-goal", has_text=f"Switch to item {trial.task.goals[1]}").wait_for(timeout=scaled(5) * 1000)
        text = page.evaluate("document.body.innerText")
        for hidden in ("IAGF", "NA ", "SA ", "Field overlay", "IntGF", "Method"):
            assert hidden not in text, hidden
        assert page.evaluate("window.iagfInput.state.server.method") == trial.mode_label
        page.screenshot(path=str(artifacts / "study_live_trial.png"))
    finally:
        ctx.close()
