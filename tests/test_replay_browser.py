"""The replay page in headless Chromium: the ``iagf-sa replay`` server (real uvicorn, real viser)
over a real recording; Play, Pause and scrubbing the timeline change what the server's scene
for that tab holds (the node poses it sent), asserted on the server, never on timing."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from tests.conftest import _free_port, scaled

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def replay_server(tmp_path_factory):
    import uvicorn

    from app.watch.replay import REPLAY_LEASE  # noqa: F401  (the module the server uses)
    from app.watch.replay_server import replay_app
    from app.session.trial_engine import TrialEngine
    from app.web.viewer import MAX_VISER_MESSAGE_BYTES
    from iagf.command import HumanCommand
    from participants.recording import RecordedSample, TrialFrame, TrialRecorder

    path = tmp_path_factory.mktemp("replay") / "trial.mcap"
    eng = TrialEngine("IAGF-SA", policy="analytic", seed=2)
    tr = eng.trial
    rec = TrialRecorder(path, spec={"layout": tr.spec.layout, "seed": tr.spec.seed,
                                    "method": "IAGF-SA", "participant": "P-test", "index": 0})
    for k in range(3000):
        v = np.array([0.1, 0.05]) if k < 1500 else np.array([0.0, -0.1])
        tr.set_command(HumanCommand.from_velocity(v, max_speed=tr.config.max_speed))
        eng.tick()
        if k % 25 == 0:
            rec.frame(TrialFrame.of_trial(tr, grasp=False))
        if k == 1500:
            rec.event(tr.t, "switch_prompt", goal="C")
    for s in tr.samples[:-1]:
        rec.write(RecordedSample.of_step(s))
    rec.close(status="timeout", t_grasp=None, duration_s=tr.t)

    api, hub, rid = replay_app(path)
    port = _free_port()
    server = uvicorn.Server(uvicorn.Config(api, host="127.0.0.1", port=port, log_level="warning",
                                           ws_max_size=MAX_VISER_MESSAGE_BYTES))
    th = threading.Thread(target=server.run, daemon=True)
    th.start()
    deadline = time.monotonic() + 30
    while not server.started:
        assert time.monotonic() < deadline and th.is_alive(), "the replay server did not start"
        time.sleep(0.05)
    yield f"http://127.0.0.1:{port}", hub, rid
    server.should_exit = True
    th.join(timeout=20)
    hub.stop()


def _wait(pred, what: str, timeout: float = 60.0):
    deadline = time.monotonic() + scaled(timeout)
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


def test_replay_page_play_pause_scrub(replay_server, browser, artifacts):
    base, hub, rid = replay_server
    ctx = browser.new_context(viewport={"width": 1400, "height": 900})
    page = ctx.new_page()
    try:
        page.goto(base + "/")  # redirects to the replay page
        assert f"/replay/{rid}" in page.url
        view = _wait(lambda: next((v for v in hub.views(rid) if v.shown > 0), None), "the replay scene")
        d0 = view.describe()
        assert d0["index"] == 0 and not d0["playing"]
        assert d0["scene"]["bodies"] and "panda_hand" in d0["poses"]
        hand0 = np.array(d0["poses"]["panda_hand"])
        last = len(view.replay.frames) - 1

        page.get_by_role("button", name="Play").click()
        _wait(lambda: view.playing and view.index >= 10, "playback to advance")
        page.get_by_role("button", name="Pause").click()
        _wait(lambda: not view.playing, "pause")
        d1 = view.describe()
        assert d1["index"] >= 10 and d1["slider"] == pytest.approx(d1["t"], abs=1e-3)
        assert np.linalg.norm(np.array(d1["poses"]["panda_hand"]) - hand0) > 1e-3
        assert d1["plot_points"] > 0
        i_paused = d1["index"]
        time.sleep(0.5)
        assert view.index == i_paused  # paused: the frame holds

        slider = page.get_by_role("slider").first
        slider.focus()
        page.keyboard.press("End")  # scrub to the end
        _wait(lambda: view.index == last, "the scrub to the last frame")
        d2 = view.describe()
        assert d2["t"] == pytest.approx(view.replay.duration, abs=1e-3)
        expected = view.replay.snapshot(last)
        hand_i = expected.body_names.index("panda_hand")
        np.testing.assert_allclose(d2["poses"]["panda_hand"], expected.body_pos[hand_i], atol=1e-7)
        page.keyboard.press("Home")  # and back to the start
        _wait(lambda: view.index == 0, "the scrub to the first frame")
        np.testing.assert_allclose(view.describe()["poses"]["panda_hand"], hand0, atol=1e-7)
        page.screenshot(path=str(artifacts / "replay_page.png"))

        view.speed_box.value = "4×"  # the speed box's callback sets the player's factor
        assert view.speed == 4.0
        view.speed_box.value = "0.25×"
        assert view.speed == 0.25
    finally:
        ctx.close()


# ------------------------------------------------------------------ the dashboard's Replay button
from tests.test_replay import CRED, recorded  # noqa: E402,F401  (a recorded study trial)


@pytest.fixture(scope="module")
def study_server(recorded):  # noqa: F811
    import uvicorn
    from fastapi import FastAPI

    from app.study.compose import compose_study
    from app.web.viewer import MAX_VISER_MESSAGE_BYTES

    _path, _snaps, _engine, _service, store, d = recorded
    api = FastAPI()
    study = compose_study(store, researcher_token=CRED, output_dir=d)
    api.include_router(study.router)
    port = _free_port()
    server = uvicorn.Server(uvicorn.Config(api, host="127.0.0.1", port=port, log_level="warning",
                                           ws_max_size=MAX_VISER_MESSAGE_BYTES))
    th = threading.Thread(target=server.run, daemon=True)
    th.start()
    deadline = time.monotonic() + 30
    while not server.started:
        assert time.monotonic() < deadline and th.is_alive(), "the study server did not start"
        time.sleep(0.05)
    yield f"http://127.0.0.1:{port}", study
    server.should_exit = True
    th.join(timeout=20)
    study.replays.stop()


def test_dashboard_replay_button_opens_the_trial(study_server, browser):
    base, study = study_server
    ctx = browser.new_context(viewport={"width": 1400, "height": 900})
    page = ctx.new_page()
    try:
        page.goto(base + "/study/researcher")
        page.fill("#cred", CRED)
        page.click("#login")
        page.click("button.show-recordings")
        button = page.locator("button.replay").first
        assert "Replay 1" in button.inner_text()
        with ctx.expect_page() as popup:
            button.click()
        replay_page = popup.value
        replay_page.wait_for_url("**/study/replay/**", timeout=scaled(30) * 1000)
        rid = replay_page.url.rsplit("/", 1)[-1]
        view = _wait(lambda: next((v for v in study.replays.views(rid) if v.shown > 0), None),
                     "the replay scene of the dashboard's trial")
        assert view.replay.summary()["index"] == 0 and len(view.replay.frames) > 40
    finally:
        ctx.close()
