"""Study mode against a curious participant (issue 16): the method stays blind in everything the
participant's browser receives, free play and the researcher API stay closed, and two
concurrent binds of one trial cannot both run.

Real components: a real SQLite study, the real study service and trial engines (the paper's
pipeline, analytic policies), real uvicorn on a loopback port for the HTTP parts.
"""

from __future__ import annotations

import dataclasses
import secrets
import threading
from concurrent.futures import ThreadPoolExecutor

import httpx
import numpy as np
import pytest
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from app.session.input import LeasedCommand
from app.web.server import ServerSettings
from app.study.bindings import BindingState, LiveBinding
from app.study.live import StudyLive
from app.study.settings import StudySettings
from app.study.trial_engine import StudyTrialEngine
from app.web.viser_wire import SUBPROTOCOL, camera_message_bytes
from participants.storage import Conflict, Method, StudyStore
from participants.study import StudyConfig
from participants.study_service import StudyService
from tests.conftest import LiveServer

CRED = "study-attack-credential-" + secrets.token_hex(6)
R = {"Authorization": f"Bearer {CRED}"}
METHODS = ("NA", "SA", "IAGF-SA")


def participant_at_first_trial(service: StudyService):
    p, _ = service.create_participant()
    service.consent(p, service.next_step(p)["version"])
    service.phase_done(p, "tutorial")
    service.phase_done(p, "practice")
    step = service.next_step(p)
    assert step["kind"] == "trial"
    return p, step["index"]


@pytest.fixture
def service(tmp_path):
    store = StudyStore(tmp_path / "study.sqlite")
    svc = StudyService.open(store, StudyConfig.shortened(seed=3),
                            recordings_dir=tmp_path / "recordings")
    yield svc
    store.close()


# ------------------------------------------------------------------------ 3. blinding
def keys_of(obj, prefix=""):
    """Every field path of a JSON-able message with its value's type."""
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            out[prefix + k] = type(v).__name__
            out.update(keys_of(v, prefix + k + "."))
        return out
    return {}


def feedback_under(method: str, service: StudyService, p, row, *, rumble: bool) -> list[dict]:
    """The state messages a study page is sent while the participant pushes the same way."""
    trial = dataclasses.replace(row, method=Method(method))
    b = LiveBinding(tab=secrets.token_urlsafe(16), participant=p, trial=trial,
                    n_trials=service.config.n_trials)
    engine = StudyTrialEngine(b, service, policy="analytic", rumble=rumble)
    b.state = BindingState.READY
    b.go.set()
    out = []
    try:
        for k in range(600):  # 0.6 s of the trial
            engine.command(np.array([0.12, 0.04]), False)
            engine.tick()
            if k % 50 == 49:
                lease = LeasedCommand((0.6, 0.2), False, True, "live", k, 1234.5, None)
                snap = engine.observe(method=method, lease=lease)
                out.append(snap.input_feedback(t_echo=1234.5))
    finally:
        engine.abandon("test over")
        engine.writer.join(10)
    return out


@pytest.mark.parametrize("rumble", [False, True])
def test_every_state_field_is_the_same_under_every_method_but_the_motion(service, rumble) -> None:
    p, index = participant_at_first_trial(service)
    row = service.begin_trial(p, index)
    runs = {m: feedback_under(m, service, p, row, rumble=rumble) for m in METHODS}
    motion = {"x", "x_dot"} | ({"rumble"} if rumble else set())  # rumble: from the motion only
    ref = runs["NA"]
    for m in METHODS:
        assert len(runs[m]) == len(ref) == 12
        for a, b in zip(runs[m], ref):
            assert keys_of(a) == keys_of(b), m  # the same fields, of the same types
            assert "resistance" not in a and a["rumble"] >= 0.0
            assert a["method"] == row.mode_label
            for k in a:
                if k not in motion:
                    assert a[k] == b[k], (m, k, a[k], b[k])
            if not rumble:
                assert a["rumble"] == 0.0


def test_study_mode_serves_no_free_play_and_no_researcher_api_without_the_credential(tmp_path) -> None:
    settings = ServerSettings(study=StudySettings(db=str(tmp_path / "s.sqlite"),
                                                  researcher_token=CRED,
                                                  output_dir=str(tmp_path / "out"),
                                                  config=StudyConfig.shortened(seed=1),
                                                  policy="analytic"))
    server = LiveServer(settings=settings, with_view=False).start()
    try:
        tab = secrets.token_urlsafe(16)
        for path in ("/", f"/session/{tab}"):
            r = httpx.get(server.url + path)
            assert r.status_code == 403 and "Free play is closed" in r.text
            assert "IAGF-SA" not in r.text and "data-key" not in r.text
        with pytest.raises((InvalidStatus, ConnectionClosed)):
            with connect(server.url.replace("http", "ws") + f"/session/{tab}",
                         subprotocols=[SUBPROTOCOL]) as ws:
                ws.send(camera_message_bytes())
                ws.recv(timeout=10)
        assert not server.registry.live()
        for path in ("/api/sessions", f"/api/sessions/{tab}", "/study/api/researcher/progress"):
            assert httpx.get(server.url + path).status_code == 401, path
            assert httpx.get(server.url + path, headers=R).status_code in (200, 404), path
        assert httpx.get(server.url + "/study/").status_code == 200
    finally:
        server.stop()


def test_the_researcher_can_open_free_play_in_study_mode(tmp_path) -> None:
    settings = ServerSettings(study=StudySettings(db=str(tmp_path / "s.sqlite"),
                                                  researcher_token=CRED,
                                                  output_dir=str(tmp_path / "out"),
                                                  config=StudyConfig.shortened(seed=1),
                                                  policy="analytic", free_play=True))
    server = LiveServer(settings=settings, with_view=False).start()
    try:
        page = httpx.get(server.url + "/")
        assert page.status_code == 200 and 'data-key="' in page.text
    finally:
        server.stop()


# -------------------------------------------------------------------- 4. concurrent bind
def test_a_second_bind_while_one_is_in_progress_gets_a_conflict_and_changes_nothing(service) -> None:
    p, index = participant_at_first_trial(service)
    live = StudyLive(service, policy="analytic")
    entered, release = threading.Event(), threading.Event()
    begin = service.begin_trial
    calls = []

    def held_begin(*args, **kwargs):  # the real begin_trial, held open at its start
        calls.append(args)
        entered.set()
        assert release.wait(30)
        return begin(*args, **kwargs)

    service.begin_trial = held_begin
    with ThreadPoolExecutor(1) as pool:
        first = pool.submit(live.bind, p, index)
        assert entered.wait(30)
        with pytest.raises(Conflict, match="being started in another request"):
            live.bind(p, index)
        release.set()
        b = first.result(30)
    assert len(calls) == 1  # the refused bind never began the trial
    assert service.store.trial(p.id, index).attempts == 1
    assert live.binding(b.tab) is b and b.state == BindingState.WAITING
    # once it is done, a later bind supersedes the waiting one (a reload of the trial page)
    service.begin_trial = begin
    b2 = live.bind(p, index)
    assert b.state == BindingState.ABANDONED and b2.state == BindingState.WAITING


def test_two_simultaneous_live_posts_one_wins_the_other_gets_409(tmp_path) -> None:
    settings = ServerSettings(study=StudySettings(db=str(tmp_path / "s.sqlite"),
                                                  researcher_token=CRED,
                                                  output_dir=str(tmp_path / "out"),
                                                  config=StudyConfig.shortened(seed=1),
                                                  policy="analytic"))
    server = LiveServer(settings=settings, with_view=False).start()
    try:
        live = server.app.state.study.live
        service = live.service
        token = httpx.post(server.url + "/study/api/researcher/participants",
                           headers=R).json()["token"]
        p = service.authenticate(token)
        service.consent(p, service.next_step(p)["version"])
        service.phase_done(p, "tutorial")
        service.phase_done(p, "practice")
        index = service.next_step(p)["index"]
        entered, release = threading.Event(), threading.Event()
        begin = service.begin_trial

        def held_begin(*args, **kwargs):
            entered.set()
            assert release.wait(30)
            return begin(*args, **kwargs)

        service.begin_trial = held_begin
        h = {"X-Participant-Token": token}
        url = server.url + f"/study/api/me/trials/{index}/live"
        with ThreadPoolExecutor(1) as pool:
            first = pool.submit(httpx.post, url, headers=h, timeout=60)
            assert entered.wait(30)
            second = httpx.post(url, headers=h, timeout=60)
            release.set()
            first = first.result(60)
        assert first.status_code == 200 and second.status_code == 409
        assert "another request" in second.json()["detail"]
        assert first.json()["input_key"] and first.json()["tab"]
        assert service.store.trial(p.id, index).attempts == 1
    finally:
        server.stop()
