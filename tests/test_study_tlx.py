"""NASA-TLX (Hart & Staveland 1988) as the study's optional third instrument: scoring on known
values, every validation error (unit and through the real FastAPI app over a real SQLite file:
HTTP 422 naming the field, nothing stored), the protocol (off by default; one TLX per method
after each device block, blind), storage, export (plain and anonymised) and the analysis
(rANOVA + Bonferroni per device, the figure in the report)."""

from __future__ import annotations

import io
import json
import math
import zipfile

import numpy as np
import pandas as pd
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from app.study.compose import compose_study
from iagf.metrics import trial_metrics
from participants.analysis import analyze, export, tlx_stats, tlx_table
from participants.questionnaires import (
    SUS_KEYS, TLX_KEYS, TLX_PAIR_KEYS, TLX_PAIRS, QuestionnaireError, definition, raw_tlx,
    tlx_weights, validate, validate_tlx, weighted_tlx,
)
from participants.schedule import make_schedule, mode_label_to_method
from participants.storage import StudyStore
from participants.study import StudyConfig, TLXMode
from participants.study_service import StudyService

from tests.study_synth import questionnaire_forms, trial_series

CRED = "researcher-credential-tlx-0123456789"
R = {"Authorization": f"Bearer {CRED}"}


# --- scoring ---------------------------------------------------------------------------------
def test_scales_pairs_and_anchors():
    d = definition("TLX", tlx_weighted=True)
    names = [i["name"] for i in d["items"]]
    assert names == ["Mental Demand", "Physical Demand", "Temporal Demand", "Performance", "Effort",
                     "Frustration"]
    anchors = {i["name"]: i["anchors"] for i in d["items"]}
    assert anchors["Performance"] == ["Perfect", "Failure"]
    assert all(a == ["Very Low", "Very High"] for n, a in anchors.items() if n != "Performance")
    assert len(TLX_PAIRS) == 15 and len({frozenset(p) for p in TLX_PAIRS}) == 15
    assert [p["key"] for p in d["pairs"]] == list(TLX_PAIR_KEYS)
    assert "pairs" not in definition("TLX")


def test_raw_and_weighted_scores_on_known_values():
    r = [10, 20, 30, 40, 50, 60]
    assert raw_tlx(r) == 35.0
    assert raw_tlx([0] * 6) == 0.0 and raw_tlx([100] * 6) == 100.0
    # (5·10 + 4·20 + 3·30 + 2·40 + 1·50 + 0·60) / 15 = 350 / 15
    assert weighted_tlx(r, [5, 4, 3, 2, 1, 0]) == pytest.approx(350 / 15)
    # equal ratings: any valid weights give the rating itself
    assert weighted_tlx([70] * 6, [3, 3, 3, 2, 2, 2]) == pytest.approx(70.0)
    # the wins of the pairwise choices: MD beats everyone, PD everyone but MD, …
    first = {k: k.split("-")[0] for k in TLX_PAIR_KEYS}
    assert tlx_weights(first) == {"MD": 5, "PD": 4, "TD": 3, "PE": 2, "EF": 1, "FR": 0}
    second = {k: k.split("-")[1] for k in TLX_PAIR_KEYS}
    assert tlx_weights(second) == {"MD": 0, "PD": 1, "TD": 2, "PE": 3, "EF": 4, "FR": 5}


@pytest.mark.parametrize("weights, field, msg", [
    ([5, 4, 3, 2, 1, 1], "weights", "sum to 15"),
    ([3, 3, 3, 3, 3, 3], "weights", "sum to 15"),
    ([6, 4, 3, 2, 0, 0], "weights.MD", r"\[0, 5\]"),
    ([-1, 5, 5, 5, 1, 0], "weights.MD", r"\[0, 5\]"),
    ([5, 4, 3, 2, 0.5, 0.5], "weights.EF", "integer"),
    ([5, 4, 3, 2, 1, math.nan], "weights.FR", "finite"),
    ([5, 4, 3, 2, 1], "weights", "6 weights"),
])
def test_weights_are_checked(weights, field, msg):
    with pytest.raises(QuestionnaireError, match=msg) as ei:
        weighted_tlx([50] * 6, weights)
    assert ei.value.field == field


def form(v=50):
    return {k: v for k in TLX_KEYS}, {k: True for k in TLX_KEYS}


def pairs_first():
    return {k: k.split("-")[0] for k in TLX_PAIR_KEYS}


@pytest.mark.parametrize("mutate, field, msg", [
    (lambda a, t, p: a.pop("TD"), "answers.TD", "missing"),
    (lambda a, t, p: a.update(XX=3), "answers.XX", "unexpected field"),
    (lambda a, t, p: a.update(MD=101), "answers.MD", r"\[0, 100\]"),
    (lambda a, t, p: a.update(PE=-1), "answers.PE", r"\[0, 100\]"),
    (lambda a, t, p: a.update(EF=50.5), "answers.EF", "integer"),
    (lambda a, t, p: a.update(FR=10 ** 400), "answers.FR", "401 digits"),
    (lambda a, t, p: a.update(FR=-10 ** 30), "answers.FR", "31 digits"),
    (lambda a, t, p: a.update(MD=math.nan), "answers.MD", "finite"),
    (lambda a, t, p: a.update(MD=math.inf), "answers.MD", "finite"),
    (lambda a, t, p: a.update(MD="50"), "answers.MD", "number"),
    (lambda a, t, p: a.update(MD=True), "answers.MD", "number"),
    (lambda a, t, p: a.update(MD=None), "answers.MD", "number"),
    (lambda a, t, p: t.update(PD=False), "answers.PD", "Physical Demand: slider was not moved"),
    (lambda a, t, p: t.update(PD=1), "touched.PD", "true or false"),
    (lambda a, t, p: t.pop("FR"), "touched.FR", "missing"),
    (lambda a, t, p: p.pop("MD-PD"), "pairs.MD-PD", "missing"),
    (lambda a, t, p: p.update({"PD-MD": "MD"}), "pairs.PD-MD", "unexpected field"),
    (lambda a, t, p: p.update({"MD-MD": "MD"}), "pairs.MD-MD", "unexpected field"),
    (lambda a, t, p: p.update({"TD-PE": "MD"}), "pairs.TD-PE", "'TD' or 'PE'"),
    (lambda a, t, p: p.update({"TD-PE": 0}), "pairs.TD-PE", "'TD' or 'PE'"),
    (lambda a, t, p: p.update({"TD-PE": None}), "pairs.TD-PE", "'TD' or 'PE'"),
])
def test_tlx_validation_errors(mutate, field, msg):
    a, t = form()
    p = pairs_first()
    mutate(a, t, p)
    with pytest.raises(QuestionnaireError, match=msg) as ei:
        validate_tlx(a, t, p, weighted=True)
    assert ei.value.field == field and str(ei.value).startswith(field)


def test_tlx_form_shape_errors():
    a, t = form()
    for args, kw, field in (
        (([1, 2], t), {}, "answers"),
        ((a, None), {}, "touched"),
        ((a, t, None), {"weighted": True}, "pairs"),  # the weighted TLX needs its pairs
        ((a, t, pairs_first()), {"weighted": False}, "pairs"),  # the raw TLX refuses them
        ((a, t, [["MD", "PD"]]), {"weighted": True}, "pairs"),
    ):
        with pytest.raises(QuestionnaireError) as ei:
            validate_tlx(*args, **kw)
        assert ei.value.field == field, (args, kw)
    with pytest.raises(QuestionnaireError) as ei:
        validate("SUS", {k: 3 for k in SUS_KEYS}, None, pairs_first())
    assert ei.value.field == "pairs"


def test_valid_forms_and_their_stored_items():
    a, t = form()
    a.update(MD=0, FR=100)
    raw = validate("TLX", a, t)
    assert dict(raw.answers) == {**{k: 50.0 for k in TLX_KEYS}, "MD": 0.0, "FR": 100.0}
    w = validate("TLX", a, t, pairs_first(), tlx_weighted=True)
    items = dict(w.answers)
    assert len(items) == 6 + 15 + 6 and all(len(k) <= 8 for k in items)  # fits answers.item
    assert items["MD-PD"] == 0.0 and items["wMD"] == 5.0 and items["wFR"] == 0.0
    assert sum(items[f"w{k}"] for k in TLX_KEYS) == 15


# --- config ----------------------------------------------------------------------------------
def test_config_is_off_by_default_and_round_trips():
    c = StudyConfig()
    assert c.tlx is TLXMode.OFF and c.instruments == ("CAS", "SUS")
    w = StudyConfig.shortened(tlx="weighted")
    assert w.tlx is TLXMode.WEIGHTED and w.instruments == ("CAS", "SUS", "TLX")
    assert StudyConfig.from_json(w.to_json()) == w and json.loads(w.to_json())["tlx"] == "weighted"
    old = json.loads(StudyConfig().to_json())
    del old["tlx"]  # a study stored before the TLX existed
    assert StudyConfig.from_json(json.dumps(old)).tlx is TLXMode.OFF
    with pytest.raises(Exception, match="StudyConfig.tlx"):
        StudyConfig(tlx="nasa")


# --- through the HTTP API ---------------------------------------------------------------------
def tlx_form(method: str, rng) -> tuple[dict, dict, dict]:
    """Synthetic TLX answers with a known effect: workload NA > SA > IAGF-SA."""
    mean = {"NA": 62.0, "SA": 50.0, "IAGF-SA": 33.0}[method]
    a = {k: int(np.clip(round(rng.normal(mean, 9)), 0, 100)) for k in TLX_KEYS}
    order = list(rng.permutation(TLX_KEYS))
    p = {key: (x if order.index(x) < order.index(y) else y) for key, (x, y) in zip(TLX_PAIR_KEYS, TLX_PAIRS)}
    return a, {k: True for k in TLX_KEYS}, p


def make_env(tmp_path, tlx):
    store = StudyStore(tmp_path / "study.sqlite")
    app = FastAPI()
    study = compose_study(store, researcher_token=CRED, output_dir=tmp_path / "out",
                          config=StudyConfig.shortened(seed=5, scenario_ids=("S1",), tlx=tlx),
                          accept_client_trial_reports=True)
    app.include_router(study.router)
    return store, app, study.service


@pytest.fixture
def weighted(tmp_path):
    store, app, service = make_env(tmp_path, "weighted")
    with TestClient(app) as client:
        yield client, service, store
    store.close()


def enrol(client) -> dict:
    return {"X-Participant-Token": client.post("/study/api/researcher/participants", headers=R).json()["token"]}


def advance(client, service, h, rng, *, until_tlx=False, tlx_rng=None):
    """Drive one participant: consent, phases, trials, forms; stop at the first TLX if asked."""
    step = client.get("/study/api/me/next", headers=h).json()
    step = client.post("/study/api/me/consent", headers=h, json={"version": step["version"]}).json()
    client.post("/study/api/me/phase/tutorial/done", headers=h)
    step = client.post("/study/api/me/phase/practice/done", headers=h).json()
    p = service.authenticate(h["X-Participant-Token"])
    forms = []
    while step["kind"] != "done":
        if step["kind"] == "trial":
            i = step["index"]
            client.post(f"/study/api/me/trials/{i}/start", headers=h)
            spec = service.store.trial(p.id, i)
            t, x, a_h, a_r, m, tg, goal = trial_series(spec.method.value, spec.task.goals, rng)
            met = trial_metrics(t, x, a_h, a_r, m, goal, t_grasp=tg).as_dict()
            step = client.post(f"/study/api/me/trials/{i}/complete", headers=h,
                               json={"status": "completed", "duration_s": float(t[-1]), "metrics": met}).json()
            continue
        assert step["kind"] == "questionnaire", step
        forms.append(step)
        if until_tlx and step["instrument"] == "TLX":
            return step, forms
        method = mode_label_to_method(make_schedule(service.config, p.ordinal), step["mode_label"]).value
        body = {"device": step["device"], "mode_label": step["mode_label"], "instrument": step["instrument"]}
        if step["instrument"] == "TLX":
            a, t_, pr = tlx_form(method, tlx_rng or rng)
            body.update(answers=a, touched=t_, pairs=pr)
        else:
            cas, sus = questionnaire_forms(method, rng)
            resp = cas if step["instrument"] == "CAS" else sus
            body["answers"] = dict(resp.answers)
            if step["instrument"] == "CAS":
                body["touched"] = dict(resp.touched)
        r = client.post("/study/api/me/questionnaire", headers=h, json=body)
        assert r.status_code == 200, r.text
        step = r.json()
    return step, forms


def test_one_tlx_per_method_after_each_block_and_blind(weighted):
    client, service, store = weighted
    rng = np.random.default_rng(0)
    step, forms = advance(client, service, enrol(client), rng)
    assert step["kind"] == "done"
    # 2 devices × 3 modes × (CAS, SUS, TLX), grouped per mode, right after that device's trials
    assert len(forms) == 18
    assert [f["instrument"] for f in forms[:3]] == ["CAS", "SUS", "TLX"]
    assert len({f["device"] for f in forms[:9]}) == 1 and forms[0]["device"] != forms[9]["device"]
    tlx = [f for f in forms if f["instrument"] == "TLX"]
    assert [f["mode_label"] for f in tlx] == ["Mode 1", "Mode 2", "Mode 3"] * 2
    # blind: the TLX form is the same for every method; only the "Mode k" label differs
    assert all(f["form"] == tlx[0]["form"] for f in tlx) and tlx[0]["form"]["weighted"] is True
    text = json.dumps(tlx)
    assert not any(m in text for m in ("IAGF", '"NA"', '"SA"', "method"))
    prog = client.get("/study/api/researcher/progress", headers=R).json()["participants"][0]
    assert prog["forms_done"] == prog["forms_total"] == 18


def test_tlx_errors_are_422_naming_the_field_and_store_nothing(weighted):
    client, service, store = weighted
    h = enrol(client)
    rng = np.random.default_rng(1)
    step, _ = advance(client, service, h, rng, until_tlx=True)
    p = service.authenticate(h["X-Participant-Token"])
    before = store.answers(p.id)
    base = {"device": step["device"], "mode_label": step["mode_label"], "instrument": "TLX"}
    cases = [
        (lambda a, t, pr: a.pop("PE"), ["answers", "PE"], "missing"),
        (lambda a, t, pr: a.update(MD=101), ["answers", "MD"], "[0, 100]"),
        (lambda a, t, pr: a.update(TD=-5), ["answers", "TD"], "[0, 100]"),
        (lambda a, t, pr: a.update(EF=33.3), ["answers", "EF"], "integer"),
        (lambda a, t, pr: a.update(FR=10 ** 300), ["answers", "FR"], "301 digits"),
        (lambda a, t, pr: a.update(MD="high"), ["answers", "MD"], "number"),
        (lambda a, t, pr: t.update(EF=False), ["answers", "EF"], "Effort: slider was not moved"),
        (lambda a, t, pr: pr.pop("EF-FR"), ["pairs", "EF-FR"], "missing"),
        (lambda a, t, pr: pr.update({"FR-EF": "EF"}), ["pairs", "FR-EF"], "unexpected field"),
        (lambda a, t, pr: pr.update({"MD-PD": "TD"}), ["pairs", "MD-PD"], "'MD' or 'PD'"),
    ]
    for mutate, loc, msg in cases:
        a, t, pr = {k: 40 for k in TLX_KEYS}, {k: True for k in TLX_KEYS}, pairs_first()
        mutate(a, t, pr)
        r = client.post("/study/api/me/questionnaire", headers=h, json={**base, "answers": a, "touched": t, "pairs": pr})
        assert r.status_code == 422, (loc, r.text)
        d = r.json()["detail"][0]
        assert d["loc"] == ["body", *loc] and msg in d["msg"], (loc, d)
    ok = {**base, "answers": {k: 40 for k in TLX_KEYS}, "touched": {k: True for k in TLX_KEYS}}
    r = client.post("/study/api/me/questionnaire", headers=h, json=ok)  # weighted study: pairs required
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "pairs"]
    # NaN and Infinity as JSON literals (what a hand-made request can send)
    for lit in ("NaN", "Infinity"):
        raw = json.dumps({**ok, "pairs": pairs_first()}).replace('"MD": 40', f'"MD": {lit}')
        r = client.post("/study/api/me/questionnaire", headers={**h, "Content-Type": "application/json"},
                        content=raw)
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "answers", "MD"], r.text
        assert "finite" in r.json()["detail"][0]["msg"]
    assert store.answers(p.id) == before  # nothing stored by any refused form
    good = {**ok, "pairs": pairs_first(), "answers": {**ok["answers"], "MD": 90, "PE": 10}}
    assert client.post("/study/api/me/questionnaire", headers=h, json=good).status_code == 200
    rows = [r for r in store.answers(p.id) if r["instrument"] == "TLX"]
    assert len(rows) == 27
    vals = {r["item"]: r["value"] for r in rows}
    assert vals["MD"] == 90 and vals["PE"] == 10 and vals["wMD"] == 5 and vals["MD-PD"] == 0
    assert client.post("/study/api/me/questionnaire", headers=h, json=good).status_code == 409  # once per mode
    nxt = client.get("/study/api/me/next", headers=h).json()
    assert nxt["instrument"] == "CAS" and nxt["mode_label"] == "Mode 2"


def test_tlx_is_refused_where_the_study_does_not_use_it(tmp_path):
    for tlx in ("off", "raw"):
        (tmp_path / tlx).mkdir()
        store, app, service = make_env(tmp_path / tlx, tlx)
        with TestClient(app) as client:
            h = enrol(client)
            step, forms = advance(client, service, h, np.random.default_rng(2), until_tlx=tlx == "raw")
            p = service.authenticate(h["X-Participant-Token"])
            before = store.answers(p.id)
            if tlx == "off":  # the paper's protocol: CAS and SUS only, no TLX form is ever due
                assert step["kind"] == "done" and len(forms) == 12
                assert {f["instrument"] for f in forms} == {"CAS", "SUS"}
                body = {"device": forms[0]["device"], "mode_label": "Mode 1", "instrument": "TLX",
                        "answers": {k: 40 for k in TLX_KEYS}, "touched": {k: True for k in TLX_KEYS}}
                r = client.post("/study/api/me/questionnaire", headers=h, json=body)
                assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "instrument"]
                assert "does not use the NASA-TLX" in r.json()["detail"][0]["msg"]
                assert store.answers(p.id) == before
            else:  # raw TLX: the form has no pairs and refuses them
                assert "pairs" not in step["form"] and step["form"]["weighted"] is False
                body = {"device": step["device"], "mode_label": step["mode_label"], "instrument": "TLX",
                        "answers": {k: 40 for k in TLX_KEYS}, "touched": {k: True for k in TLX_KEYS}}
                r = client.post("/study/api/me/questionnaire", headers=h, json={**body, "pairs": pairs_first()})
                assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "pairs"]
                assert store.answers(p.id) == before
                assert client.post("/study/api/me/questionnaire", headers=h, json=body).status_code == 200
                rows = [r for r in store.answers(p.id) if r["instrument"] == "TLX"]
                assert sorted(r["item"] for r in rows) == sorted(TLX_KEYS)
        store.close()


def test_export_and_analysis_over_http(weighted, tmp_path):
    client, service, store = weighted
    rng = np.random.default_rng(3)
    for _ in range(4):
        assert advance(client, service, enrol(client), rng)[0]["kind"] == "done"
    codes = [p["code"] for p in client.get("/study/api/researcher/progress", headers=R).json()["participants"]]
    for anonymised in (False, True):
        r = client.get(f"/study/api/researcher/export?anonymised={str(anonymised).lower()}", headers=R)
        z = zipfile.ZipFile(io.BytesIO(r.content))
        assert {"tlx_scores.csv", "tlx_scores.parquet"} <= set(z.namelist())
        scores = pd.read_parquet(io.BytesIO(z.read("tlx_scores.parquet")))
        answers = pd.read_parquet(io.BytesIO(z.read("answers.parquet")))
        assert len(scores) == 4 * 2 * 3 and (answers["instrument"] == "TLX").sum() == 4 * 6 * 27
        assert scores["raw_tlx"].between(0, 100).all() and scores["weighted_tlx"].between(0, 100).all()
        if anonymised:
            text = "".join(z.read(n).decode() for n in z.namelist() if n.endswith(".csv"))
            assert not any(c in text for c in codes)
            assert set(scores["participant"]) == set(answers["participant"])  # same random ids
            assert "participant_id" not in scores.columns
    r = client.post("/study/api/researcher/analyze", headers=R)
    assert {"tlx.png", "tlx_anova.csv", "tlx_pairwise.csv", "tlx_scores.csv"} <= set(r.json()["files"])
    png = client.get("/study/api/researcher/analysis/tlx.png", headers=R)
    assert png.content[:8] == b"\x89PNG\r\n\x1a\n"
    rep = client.get("/study/api/researcher/analysis/report.html", headers=R).text
    assert "NASA-TLX" in rep and "Hart &amp; Staveland 1988" in rep


# --- analysis ----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def tlx_frames(tmp_path_factory):
    """12 participants, weighted TLX with a known effect (NA > SA > IAGF-SA), in a real SQLite store."""
    store = StudyStore(tmp_path_factory.mktemp("tlx") / "study.sqlite")
    sid = store.create_study(StudyConfig.shortened(seed=9, tlx="weighted"))
    rng = np.random.default_rng(7)
    for _ in range(12):
        p, _tok = store.create_participant(sid)
        for dev in ("joystick", "haptic"):
            for meth in ("NA", "SA", "IAGF-SA"):
                cas, sus = questionnaire_forms(meth, rng)
                store.submit_answers(p.id, device=dev, method=meth, response=cas)
                store.submit_answers(p.id, device=dev, method=meth, response=sus)
                a, t, pr = tlx_form(meth, rng)
                store.submit_answers(p.id, device=dev, method=meth,
                                     response=validate("TLX", a, t, pr, tlx_weighted=True))
    f = store.frames(sid)
    store.close()
    return f


def test_tlx_table_scores_match_the_formulas(tlx_frames):
    t = tlx_table(tlx_frames)
    assert len(t) == 12 * 2 * 3
    a = tlx_frames["answers"]
    row = t.iloc[5]
    g = a[(a.participant_id == row.participant_id) & (a.device == row.device) & (a.method == row.method)
          & (a.instrument == "TLX")].set_index("item")["value"]
    assert row.raw_tlx == pytest.approx(np.mean([g[k] for k in TLX_KEYS]))
    assert row.weighted_tlx == pytest.approx(sum(g[f"w{k}"] * g[k] for k in TLX_KEYS) / 15)


def test_known_workload_effect_is_found(tlx_frames, tmp_path):
    tests, pairs = tlx_stats(tlx_table(tlx_frames))
    assert set(tests["dv"]) == {"raw_tlx", "weighted_tlx", *TLX_KEYS}
    assert len(tests) == 2 * 8 and (tests["n"] == 12).all()
    raw = tests[tests["dv"] == "raw_tlx"]
    assert (raw["p"] < 0.001).all() and raw["p_spher"].notna().all()
    sel = pairs[(pairs["dv"] == "raw_tlx") & (pairs[["A", "B"]].apply(set, axis=1) == {"NA", "IAGF-SA"})]
    assert len(sel) == 2 and (sel["p_corr"] < 0.01).all() and (sel["stars"] != "ns").all()
    out = analyze(tlx_frames, tmp_path / "an")
    assert out["tlx"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out["tlx"].stat().st_size > 20_000
    report = out["report"].read_text()
    assert "NASA-TLX" in report and report.count("data:image/png;base64,") == 2  # CAS/SUS + TLX
    csv = pd.read_csv(out["tlx_anova"], keep_default_na=False, na_values=[""])
    assert set(csv["device"]) == {"joystick", "haptic"}


def test_analysis_and_export_without_tlx_are_unchanged(tmp_path):
    store = StudyStore(tmp_path / "s.sqlite")
    sid = store.create_study(StudyConfig.shortened(seed=1))
    p, _ = store.create_participant(sid)
    cas, sus = questionnaire_forms("SA", np.random.default_rng(0))
    store.submit_answers(p.id, device="joystick", method="SA", response=cas)
    frames = store.frames(sid)
    store.close()
    out = analyze(frames, tmp_path / "an")
    assert not any(k.startswith("tlx") for k in out) and "NASA-TLX" not in out["report"].read_text()
    assert not any(q.name.startswith("tlx") for q in export(frames, tmp_path / "ex"))


def test_a_corrupted_stored_form_is_refused_not_scored(tlx_frames):
    frames = {k: v.copy() for k, v in tlx_frames.items()}
    a = frames["answers"]
    victim = a[(a.instrument == "TLX") & (a.item == "wMD")].index[0]
    a.loc[victim, "value"] = a.loc[victim, "value"] + 1  # weights now sum to 16
    with pytest.raises(QuestionnaireError, match="sum to 15"):
        tlx_table(frames)


# --- storage: SQLite file and a real PostgreSQL (which enforces answers.item's VARCHAR(8)) ------
@pytest.fixture(scope="module")
def pg_server():
    from tests.study_pg import start_postgres

    server = start_postgres()
    if isinstance(server, str):
        pytest.skip(f"PostgreSQL test skipped: {server}")
    yield server
    server.stop()


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_weighted_tlx_is_stored_durably(backend, request, tmp_path):
    if backend == "sqlite":
        url = str(tmp_path / "study.sqlite")
    else:
        from tests.study_pg import new_database

        url = new_database(request.getfixturevalue("pg_server"), f"tlx_{abs(hash(tmp_path)) % 10**8}")
    store = StudyStore(url)
    config = StudyConfig.shortened(seed=2, tlx="weighted")
    sid = store.create_study(config)
    p, _ = store.create_participant(sid)
    a, t, pr = tlx_form("SA", np.random.default_rng(4))
    store.submit_answers(p.id, device="haptic", method="SA", response=validate("TLX", a, t, pr, tlx_weighted=True))
    store.close()
    store = StudyStore(url)  # a fresh connection sees the committed form and the study's TLX mode
    try:
        assert store.study_config(sid).tlx is TLXMode.WEIGHTED
        assert ("haptic", "SA", "TLX") in store.answered(p.id)
        rows = {r["item"]: r["value"] for r in store.answers(p.id)}
        assert len(rows) == 27 and {k: rows[k] for k in TLX_KEYS} == {k: float(v) for k, v in a.items()}
        service = StudyService(store, sid, recordings_dir=tmp_path / "rec")
        assert service.config.instruments == ("CAS", "SUS", "TLX")
        scores = tlx_table(store.frames(sid))
        assert scores["raw_tlx"].iloc[0] == pytest.approx(np.mean(list(a.values())))
    finally:
        store.close()
