"""The study through its HTTP API (FastAPI TestClient, real SQLite file): scripted participants
from creation to analysis, researcher credential checks, and every questionnaire error → 422
with nothing stored."""

import io
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from app.study.compose import compose_study
from iagf.metrics import trial_metrics
from participants.questionnaires import CAS_KEYS, SUS_KEYS
from participants.schedule import make_schedule, mode_label_to_method
from participants.storage import StudyStore
from participants.study import StudyConfig, Task

from tests.study_synth import questionnaire_forms, trial_series

CRED = "researcher-credential-0123456789"


@pytest.fixture
def env(tmp_path):
    store = StudyStore(tmp_path / "study.sqlite")
    app = FastAPI()
    study = compose_study(store, researcher_token=CRED, output_dir=tmp_path / "out",
                          config=StudyConfig.shortened(seed=3), accept_client_trial_reports=True)
    app.include_router(study.router)
    with TestClient(app) as client:
        yield client, study.service, store, tmp_path
    store.close()


R = {"Authorization": f"Bearer {CRED}"}


def me(token):
    return {"X-Participant-Token": token}


def create(client):
    r = client.post("/study/api/researcher/participants", headers=R)
    assert r.status_code == 200
    body = r.json()
    assert body["link"] == f"/study/#t={body['token']}"
    return body


def run_participant(client, service, token, rng, *, stop_after_trials=None):
    """Drive one participant through consent, phases, trials and forms via HTTP."""
    h = me(token)
    step = client.get("/study/api/me/next", headers=h).json()
    assert step["kind"] == "consent" and step["text"]
    step = client.post("/study/api/me/consent", headers=h, json={"version": step["version"]}).json()
    assert step["kind"] == "tutorial"
    step = client.post("/study/api/me/phase/tutorial/done", headers=h).json()
    assert step["kind"] == "practice"
    step = client.post("/study/api/me/phase/practice/done", headers=h).json()
    p = service.authenticate(token)
    n_trials = 0
    seen_forms = []
    while step["kind"] != "done":
        if step["kind"] == "trial":
            assert "method" not in step and step["mode_label"].startswith("Mode ")
            i = step["index"]
            view = client.post(f"/study/api/me/trials/{i}/start", headers=h).json()
            assert view["status"] == "running" and "method" not in view
            spec = service.store.trial(p.id, i)  # what the app's session sees: the method
            t, x, a_h, a_r, m, tg, goal = trial_series(spec.method.value, spec.task.goals, rng)
            met = trial_metrics(t, x, a_h, a_r, m, goal, t_grasp=tg).as_dict()
            step = client.post(f"/study/api/me/trials/{i}/complete", headers=h,
                               json={"status": "completed", "duration_s": float(t[-1]), "metrics": met}).json()
            n_trials += 1
            if stop_after_trials is not None and n_trials == stop_after_trials:
                return step
        elif step["kind"] == "questionnaire":
            seen_forms.append((step["device"], step["mode_label"], step["instrument"]))
            method = mode_label_to_method(make_schedule(service.config, p.ordinal), step["mode_label"]).value
            cas, sus = questionnaire_forms(method, rng)
            resp = cas if step["instrument"] == "CAS" else sus
            body = {"device": step["device"], "mode_label": step["mode_label"], "instrument": step["instrument"],
                    "answers": dict(resp.answers)}
            if step["instrument"] == "CAS":
                body["touched"] = dict(resp.touched)
            r = client.post("/study/api/me/questionnaire", headers=h, json=body)
            assert r.status_code == 200, r.text
            step = r.json()
        else:
            raise AssertionError(step)
    assert n_trials == 18 and len(seen_forms) == 12
    # forms follow each device block: 6 after trial 9, 6 at the end
    assert len({d for d, _, _ in seen_forms[:6]}) == 1 and seen_forms[0][0] != seen_forms[6][0]
    return step


def test_scripted_participants_to_analysis(env):
    client, service, store, tmp = env
    rng = np.random.default_rng(0)
    tokens = [create(client)["token"] for _ in range(3)]
    for tok in tokens:
        assert run_participant(client, service, tok, rng)["kind"] == "done"
    prog = client.get("/study/api/researcher/progress", headers=R).json()
    assert [p["trials_done"] for p in prog["participants"]] == [18, 18, 18]
    assert all(p["forms_done"] == 12 and p["next"] == "done" for p in prog["participants"])
    # export (full and anonymised) as a zip of CSV + Parquet
    r = client.get("/study/api/researcher/export", headers=R)
    assert r.status_code == 200 and r.headers["content-type"] == "application/zip"
    z = zipfile.ZipFile(io.BytesIO(r.content))
    assert {"trials.csv", "trials.parquet", "answers.csv", "participants.parquet"} <= set(z.namelist())
    trials = pd.read_parquet(io.BytesIO(z.read("trials.parquet")))
    assert len(trials) == 54 and (trials["status"] == "completed").all()
    assert trials["completion_time"].notna().all()
    za = zipfile.ZipFile(io.BytesIO(client.get("/study/api/researcher/export?anonymised=true", headers=R).content))
    text = "".join(za.read(n).decode() for n in za.namelist() if n.endswith(".csv"))
    codes = [p["code"] for p in prog["participants"]]
    assert not any(c in text for c in codes) and not any(t in text for t in tokens)
    # analysis
    r = client.post("/study/api/researcher/analyze", headers=R)
    assert r.status_code == 200
    assert {"report.html", "objective_joystick.png", "objective_haptic.png", "subjective.png",
            "objective_anova.csv"} <= set(r.json()["files"])
    rep = client.get("/study/api/researcher/analysis/report.html", headers=R)
    assert rep.status_code == 200 and "rANOVA" in rep.text
    png = client.get("/study/api/researcher/analysis/subjective.png", headers=R)
    assert png.content[:4] == b"\x89PNG"
    assert client.get("/study/api/researcher/analysis/..%2Fstudy.sqlite", headers=R).status_code == 404


def test_researcher_routes_refuse_without_credential(env):
    client, *_ = env
    routes = [("post", "/study/api/researcher/participants"), ("get", "/study/api/researcher/progress"),
              ("get", "/study/api/researcher/export"), ("post", "/study/api/researcher/analyze"),
              ("get", "/study/api/researcher/analysis/report.html")]
    for method, path in routes:
        for headers in ({}, {"Authorization": "Bearer wrong"}, {"Authorization": CRED},
                        {"Authorization": f"Bearer {CRED}x"}):
            r = getattr(client, method)(path, headers=headers)
            assert r.status_code == 401, (path, headers, r.status_code)
    assert client.get("/study/api/researcher/progress", headers=R).json()["participants"] == []
    with pytest.raises(ValueError, match="at least 16"):
        compose_study(None, researcher_token="short", output_dir=".")


def test_participant_token_and_order_checks(env):
    client, service, store, _ = env
    assert client.get("/study/api/me/next").status_code == 401
    assert client.get("/study/api/me/next", headers=me("not-a-token")).status_code == 401
    tok = create(client)["token"]
    h = me(tok)
    assert client.post("/study/api/me/consent", headers=h, json={"version": "old"}).status_code == 409
    assert client.post("/study/api/me/consent", headers=h, json={"version": "x", "name": "Bob"}).status_code == 422
    assert client.post("/study/api/me/trials/0/start", headers=h).status_code == 409  # no consent yet
    v = client.get("/study/api/me/next", headers=h).json()["version"]
    assert client.post("/study/api/me/consent", headers=h, json={"version": v}).status_code == 200
    assert client.post("/study/api/me/consent", headers=h, json={"version": v}).status_code == 409
    assert client.post("/study/api/me/phase/practice/done", headers=h).status_code == 409
    assert client.post("/study/api/me/phase/lunch/done", headers=h).status_code == 404
    client.post("/study/api/me/phase/tutorial/done", headers=h)
    client.post("/study/api/me/phase/practice/done", headers=h)
    assert client.post("/study/api/me/trials/1/start", headers=h).status_code == 409
    assert client.post("/study/api/me/trials/0/start", headers=h).status_code == 200
    bad = {"status": "completed", "duration_s": 1.0,
           "metrics": {"completion_time": 1.0, "disagreement": 0.1, "alignment_time": 0.2}}
    r = client.post("/study/api/me/trials/0/complete", headers=h, json=bad)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "metrics", "min_manipulability"]
    bad["metrics"]["min_manipulability"] = 0.05
    bad["status"] = "won"
    assert client.post("/study/api/me/trials/0/complete", headers=h, json=bad).json()["detail"][0]["loc"] == ["body", "status"]
    p = service.authenticate(tok)
    assert store.trial(p.id, 0).status == "running"  # nothing stored by the refused reports
    # a questionnaire before the block ends is refused
    body = {"device": "joystick", "mode_label": "Mode 1", "instrument": "SUS", "answers": {k: 3 for k in SUS_KEYS}}
    assert client.post("/study/api/me/questionnaire", headers=h, json=body).status_code == 409
    assert store.answers(p.id) == []


def _to_questionnaire(client, service, tok):
    rng = np.random.default_rng(1)
    step = run_participant(client, service, tok, rng, stop_after_trials=9)
    assert step["kind"] == "questionnaire" and step["instrument"] == "CAS"
    return step


CAS_BAD = [
    (lambda a, t: a.pop("Q3"), ["body", "answers", "Q3"], "missing"),
    (lambda a, t: a.update(Q9=5), ["body", "answers", "Q9"], "unexpected"),
    (lambda a, t: a.update(Q1=101), ["body", "answers", "Q1"], "[0, 100]"),
    (lambda a, t: a.update(Q1=-1), ["body", "answers", "Q1"], "[0, 100]"),
    (lambda a, t: a.update(Q2="high"), ["body", "answers", "Q2"], "number"),
    (lambda a, t: t.update(Q7=False), ["body", "answers", "Q7"], "slider was not moved"),
    (lambda a, t: t.pop("Q8"), ["body", "touched", "Q8"], "missing"),
]


def test_questionnaire_errors_are_422_and_store_nothing(env):
    client, service, store, _ = env
    tok = create(client)["token"]
    step = _to_questionnaire(client, service, tok)
    p = service.authenticate(tok)
    h = me(tok)
    base = {"device": step["device"], "mode_label": step["mode_label"], "instrument": "CAS"}
    for mutate, loc, msg in CAS_BAD:
        a, t = {k: 60 for k in CAS_KEYS}, {k: True for k in CAS_KEYS}
        mutate(a, t)
        r = client.post("/study/api/me/questionnaire", headers=h, json={**base, "answers": a, "touched": t})
        assert r.status_code == 422, r.text
        d = r.json()["detail"][0]
        assert d["loc"] == loc and msg in d["msg"], (loc, d)
    r = client.post("/study/api/me/questionnaire", headers=h, json={**base, "answers": {k: 60 for k in CAS_KEYS}})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "touched"]
    r = client.post("/study/api/me/questionnaire", headers=h,
                    json={**base, "answers": {}, "touched": {}, "extra": 1})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == "extra"
    for key, val, loc in ((None, None, ["body", "answers", "SUS1"]), ("SUS1", 0, ["body", "answers", "SUS1"]),
                          ("SUS4", 6, ["body", "answers", "SUS4"]), ("SUS2", 2.5, ["body", "answers", "SUS2"])):
        a = {k: 3 for k in SUS_KEYS}
        if key is None:
            a.pop("SUS1")
        else:
            a[key] = val
        r = client.post("/study/api/me/questionnaire", headers=h, json={**base, "instrument": "SUS", "answers": a})
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == loc
    r = client.post("/study/api/me/questionnaire", headers=h, json={**base, "instrument": "NASA-TLX", "answers": {}})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "instrument"]
    ok = {**base, "answers": {k: 60 for k in CAS_KEYS}, "touched": {k: True for k in CAS_KEYS}}
    assert client.post("/study/api/me/questionnaire", headers=h, json={**ok, "mode_label": "Mode 9"}).status_code == 409
    assert store.answers(p.id) == []  # nothing stored by any refused form
    assert client.post("/study/api/me/questionnaire", headers=h, json=ok).status_code == 200
    assert len(store.answers(p.id)) == 8
    assert client.get("/study/api/me/next", headers=h).json()["instrument"] == "SUS"


def test_pages_and_assets_served(env):
    client, *_ = env
    page = client.get("/study/")
    assert page.status_code == 200 and "participant.js" in page.text
    assert "researcher.js" in client.get("/study/researcher").text
    js = client.get("/study/assets/participant.js")
    assert js.status_code == 200 and "X-Participant-Token" in js.text and "location.hash" in js.text
    assert "announceGoal" in client.get("/study/assets/study-audio.js").text
    # a path out of the assets folder to a file that exists there: refused, not served
    root = Path(__file__).resolve().parents[1]
    assert (root / "web_assets" / "study" / ".." / ".." / "app" / "study" / "routes.py").is_file()
    assert client.get("/study/assets/..%2F..%2Fapp%2Fstudy%2Froutes.py").status_code == 404
    assert client.get("/study/assets/nope.js").status_code == 404


def test_task_ids_in_descriptor_roundtrip():
    assert Task.parse("B>C>B").label == "B → C → B"


def test_the_study_is_composed_in_one_place_and_nothing_hangs_on_its_router(tmp_path):
    """compose_study builds store → service → live → router, each injected into the next: the
    router carries none of them, and live routes refuse to be built without the viser proxy."""
    from app.study.live import StudyLive
    from app.study.routes import study_router
    from app.watch.replay_server import ReplayHub
    from app.watch.spectate import SpectateHub

    store = StudyStore(tmp_path / "study.sqlite")
    try:
        study = compose_study(store, researcher_token=CRED, output_dir=tmp_path / "out",
                              config=StudyConfig.shortened(seed=3), live_policy="analytic",
                              serve_viser=lambda ws, tab: None)
        assert study.store is store and study.live is not None
        assert study.live.service is study.service and study.live.phases.service is study.service
        for name in ("service", "live", "replays", "spectate"):
            assert not hasattr(study.router, name), name
        with pytest.raises(ValueError, match="serve_viser"):
            study_router(study.service, researcher_token=CRED, output_dir=tmp_path / "out",
                         replays=ReplayHub(), spectate=SpectateHub(),
                         live=StudyLive(study.service, policy="analytic"))
    finally:
        store.close()
