"""The study run live in the served app: one participant's whole (shortened) protocol through
the real HTTP and websocket API of a real uvicorn server over a real SQLite file.

Every trial runs on the server in the participant's session (``iagf.trial.Trial`` under the
scheduled method, task, device, seed and timeout), driven by a scripted participant that sends
device deflections over the input websocket (:mod:`tests.study_live_driver`); each trial ends
by a grasp or a timeout the server detects, its time series go to one MCAP file and it is
committed with server-computed metrics. Then questionnaires, export and analysis.

Time scale: the server's loop runs at 3 kHz of 1 ms physics steps here (3× real time, a
``SessionSettings.physics_hz`` option) so the six trials take seconds; participants get 1 kHz.
On a busy host the rate is divided by :func:`tests.conftest.host_factor` (at least 1 kHz), so
the scripted participant, who reacts to each state message, sees the trial at the pace it
would on a quiet one.
"""

from __future__ import annotations

import io
import json
import math
import zipfile

import httpx
import numpy as np
import pytest
import websockets.sync.client as wsc

from app.web.server import ServerSettings
from app.session.settings import SessionSettings
from app.study.settings import StudySettings
from participants.questionnaires import CAS_KEYS, SUS_KEYS
from participants.recording import read_trial
from participants.storage import StudyStore
from participants.study import StudyConfig
from tests.conftest import LiveServer, host_factor
from iagf.operators import OperatorParams
from tests.study_live_driver import FAST, Participant

#: An operator who steers to the goal but never presses grasp: the trial must time out.
NEVER_GRASPS = OperatorParams(pace=1.0, hesitation=0.0, grasp_radius=0.0)

CRED = "live-researcher-credential-0123"
R = {"Authorization": f"Bearer {CRED}"}
METHOD_NAMES = ("IAGF-SA", '"NA"', '"SA"')


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    d = tmp_path_factory.mktemp("live")
    config = StudyConfig.shortened(seed=5, scenario_ids=("S2",), trial_timeout_s=11.0)
    settings = ServerSettings(
        session=SessionSettings(physics_hz=max(1000.0, 3000.0 / host_factor())),
        study=StudySettings(db=str(d / "study.sqlite"), researcher_token=CRED,
                            output_dir=str(d / "out"), config=config))
    server = LiveServer(settings=settings).start()
    yield server, d, config
    server.stop()


def answer(p: Participant, step: dict, rng) -> None:
    form = step["form"]
    keys = CAS_KEYS if form["instrument"] == "CAS" else SUS_KEYS
    if form["instrument"] == "CAS":
        answers = {k: float(rng.integers(0, 101)) for k in keys}
        body = dict(answers=answers, touched={k: True for k in keys})
    else:
        body = dict(answers={k: int(rng.integers(1, 6)) for k in keys})
    r = p.call("POST", "/questionnaire", json=dict(device=step["device"], mode_label=step["mode_label"],
                                                   instrument=form["instrument"], **body))
    assert r.status_code == 200, r.text


def test_one_participant_whole_protocol_live(study, tmp_path):
    server, d, config = study
    rng = np.random.default_rng(1)
    created = httpx.post(server.url + "/study/api/researcher/participants", headers=R).json()
    p = Participant(server.url, created["token"])
    other = Participant(server.url, httpx.post(server.url + "/study/api/researcher/participants",
                                               headers=R).json()["token"])
    step = p.next()
    assert step["kind"] == "consent"
    assert p.call("POST", "/consent", json={"version": step["version"]}).json()["kind"] == "tutorial"
    assert p.call("POST", "/phase/tutorial/done").json()["kind"] == "practice"
    step = p.call("POST", "/phase/practice/done").json()

    # bad input on the live endpoints: refused, nothing changes
    assert p.call("POST", "/trials/3/live").status_code == 409  # not the next trial
    assert httpx.post(server.url + "/study/api/me/trials/0/live").status_code == 401  # no token
    assert p.call("POST", "/live/not-a-tab-of-yours-0000/go").status_code == 404
    assert httpx.get(server.url + "/study/session/unknown-tab-0000000000").status_code == 404
    with pytest.raises(Exception):
        with wsc.connect(server.url.replace("http", "ws") + "/study/session/unknown-tab-0000000000",
                         subprotocols=["viser-v1.1.1"]) as ws:
            ws.recv(timeout=5)

    runs = []
    form_steps = 0
    while step["kind"] != "done":
        if step["kind"] == "trial":
            assert "method" not in step
            b = p.bind(step["index"])  # a first attempt, abandoned before it starts
            assert other.call("GET", f"/live/{b['tab']}").status_code == 404  # not theirs
            assert other.call("POST", f"/live/{b['tab']}/go").status_code == 404
            assert p.call("POST", f"/live/{b['tab']}/go").status_code == 409  # scene not connected
            page = httpx.get(server.url + b["url"])
            assert page.status_code == 200 and 'data-tab="%s"' % b["tab"] in page.text
            assert "IAGF-SA" not in page.text
            last = step["index"] == config.n_trials - 1
            run = p.run_trial(step["index"], seed=len(runs), params=NEVER_GRASPS if last else FAST)
            s = run.last["study"]
            assert s["state"] == "committed", s
            assert s["outcome"] in (("timeout",) if last else ("success", "timeout"))
            assert run.hello["method"] == step["mode_label"]
            for m in run.states:  # the page never learns the method
                assert m["method"] == step["mode_label"]
                assert not any(n in json.dumps(m) for n in METHOD_NAMES)
            assert run.viser_frames > 0
            runs.append((step, run))
            # the superseded first attempt cannot be resumed
            assert p.call("POST", f"/live/{b['tab']}/go").status_code == 409
        else:
            assert step["kind"] == "questionnaire"
            if form_steps == 0:  # an invalid form: 422 naming the field, nothing stored
                bad = p.call("POST", "/questionnaire", json=dict(
                    device=step["device"], mode_label=step["mode_label"], instrument="CAS",
                    answers={**{k: 50 for k in CAS_KEYS}, "Q3": 101},
                    touched={k: True for k in CAS_KEYS}))
                assert bad.status_code == 422 and bad.json()["detail"][0]["loc"][-1] == "Q3"
                nxt = p.next()
                assert (nxt["kind"], nxt["instrument"], nxt["remaining"]) == (
                    "questionnaire", step["instrument"], step["remaining"])
            answer(p, step, rng)
            form_steps += 1
        step = p.next()
    assert len(runs) == config.n_trials == 6
    assert form_steps == 2 * 3 * 2  # CAS + SUS per method per device block

    # the store: every trial ended by the server, with its MCAP file and server metrics
    store = StudyStore(d / "study.sqlite")
    try:
        pid = store.participant_by_token(created["token"]).id
        trials = store.trials(pid)
        assert {t.status for t in trials} <= {"completed", "timeout"}
        assert trials[-1].status == "timeout" and trials[-1].duration_s == pytest.approx(config.trial_timeout_s, abs=2e-3)
        # the success path ran (how many of the five succeed depends on how fast the scripted
        # operator's closed loop is on this host, not on the server: evaluated headless)
        assert sum(t.status == "completed" for t in trials[:-1]) >= 1
        assert {t.method.value for t in trials} == {"NA", "SA", "IAGF-SA"}
        assert len(store.answers(pid)) == 2 * 3 * (8 + 10)
        for t in trials:
            assert t.attempts == 2  # the abandoned first attempt + the live run
            rec = read_trial(t.mcap_path)
            assert rec.spec["method"] == t.method.value and rec.spec["task"] == t.task.id
            assert rec.spec["index"] == t.index and rec.spec["participant"] == created["code"]
            n = rec.series["t"].size
            assert n > 20 and np.all(np.diff(rec.series["t"]) > 0)
            assert rec.series["posterior"].shape == (n, 3)
            assert set(rec.field_mode) <= {"none", "passive", "active"}
            kinds = [e["kind"] for e in rec.events]
            assert rec.outcome["status"] == t.status
            if t.status == "completed":
                assert "switch_prompt" in kinds and kinds[-1] == "grasp_success"
                assert sum("switch_prompt" in ev for ev in rec.step_events) == 1
                assert math.isfinite(t.metrics.completion_time)
            else:
                assert kinds[-1] == "timeout" and math.isnan(t.metrics.completion_time)
            assert abs(rec.outcome["duration_s"] - t.duration_s) < 1e-9
            # the stored metrics are the pipeline's, recomputable from the recording
            goal = rec.spec["goal_xy"][t.task.final_goal]
            again = rec.metrics(goal)
            assert again.disagreement == pytest.approx(t.metrics.disagreement, abs=1e-9)
            assert again.min_manipulability == pytest.approx(t.metrics.min_manipulability, rel=1e-9)
            if t.method.value == "NA":
                assert np.all(rec.series["beta"] == 0.0) and np.all(rec.series["f_c"] == 0.0)
            if t.method.value == "SA":
                assert np.all(rec.series["f_c"] == 0.0)
        assert any(np.any(read_trial(t.mcap_path).series["f_c"] != 0.0)
                   for t in trials if t.method.value == "IAGF-SA")
        # prompts the participant heard are the schedule's next goals
        for step_, run in runs:
            t = trials[step_["index"]]
            assert [pr["goal"] for pr in run.prompts] == list(t.task.goals[1:len(run.prompts) + 1])
    finally:
        store.close()

    # the researcher: progress, exports, analysis
    prog = httpx.get(server.url + "/study/api/researcher/progress", headers=R).json()
    row = next(r for r in prog["participants"] if r["code"] == created["code"])
    assert row["trials_done"] == 6 and row["forms_done"] == 12 and row["next"] == "done"
    for anon in (False, True):
        r = httpx.get(server.url + "/study/api/researcher/export", headers=R,
                      params={"anonymised": anon}, timeout=60)
        assert r.status_code == 200
        names = zipfile.ZipFile(io.BytesIO(r.content)).namelist()
        assert any(n.endswith(".csv") for n in names) and any(n.endswith(".parquet") for n in names)
        if anon:
            blob = b"".join(zipfile.ZipFile(io.BytesIO(r.content)).read(n) for n in names
                            if n.endswith(".csv"))
            assert created["code"].encode() not in blob
    r = httpx.post(server.url + "/study/api/researcher/analyze", headers=R, timeout=120)
    assert r.status_code == 200, r.text
    files = r.json()["files"]
    assert "report.html" in files and any(f.endswith(".png") for f in files)
    rep = httpx.get(server.url + "/study/api/researcher/analysis/report.html", headers=R)
    assert rep.status_code == 200 and "<html" in rep.text.lower()
    assert httpx.get(server.url + "/study/api/researcher/analysis/report.html").status_code == 401
    p.close()
    other.close()
