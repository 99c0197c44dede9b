"""Statistics, figures, report and exports on synthetic data with a known effect."""

import numpy as np
import pandas as pd
import pytest

from iagf.metrics import trial_metrics
from participants.analysis import analyze, anonymise, cell_means, export, rm_anova, stars, trial_table
from participants.storage import StudyStore
from participants.study import StudyConfig

from tests.study_synth import questionnaire_forms, trial_series


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    """12 participants through the shortened protocol in a real SQLite store."""
    store = StudyStore(tmp_path_factory.mktemp("an") / "study.sqlite")
    sid = store.create_study(StudyConfig.shortened(seed=9))
    rng = np.random.default_rng(42)
    for _ in range(12):
        p, _tok = store.create_participant(sid)
        skill = rng.uniform(0.8, 1.25)
        for tr in store.trials(p.id):
            t, x, a_h, a_r, m, tg, goal = trial_series(tr.method.value, tr.task.goals, rng, skill=skill)
            timeout = rng.random() < 0.03
            met = trial_metrics(t, x, a_h, a_r, m, goal, t_grasp=None if timeout else tg)
            store.start_trial(p.id, tr.index)
            store.finish_trial(p.id, tr.index, status="timeout" if timeout else "completed",
                               metrics=met, duration_s=float(t[-1]))
        for dev in ("joystick", "haptic"):
            for meth in ("NA", "SA", "IAGF-SA"):
                cas, sus = questionnaire_forms(meth, rng)
                store.submit_answers(p.id, device=dev, method=meth, response=cas)
                store.submit_answers(p.id, device=dev, method=meth, response=sus)
    f = store.frames(sid)
    store.close()
    return f


def read(path):
    # the method "NA" must not be read as a missing value
    return pd.read_csv(path, keep_default_na=False, na_values=[""])


def test_known_effect_is_found(frames, tmp_path):
    out = analyze(frames, tmp_path / "analysis")
    obj = read(out["objective_anova"])
    pw = read(out["objective_pairwise"])
    assert len(obj) == 2 * 3 * 4  # devices × scenarios × metrics
    assert obj["n"].max() == 12 and obj["n"].min() >= 10  # a timeout drops that cell
    ct = obj[obj["dv"] == "completion_time"]
    assert (ct["p"] < 0.001).all(), ct[["device", "scenario", "p"]]
    # every cell reports its sphericity check; p is the GG-corrected one where violated
    assert obj["p_spher"].notna().all()
    viol = obj[~obj["sphericity"].astype(bool)]
    assert np.allclose(viol["p"], viol["p_GG_corr"])
    ok = obj[obj["sphericity"].astype(bool)]
    assert np.allclose(ok["p"], ok["p_unc"])
    sel = pw[(pw["dv"] == "completion_time")]
    iagf_na = sel[((sel["A"] == "IAGF-SA") & (sel["B"] == "NA")) | ((sel["A"] == "NA") & (sel["B"] == "IAGF-SA"))]
    assert len(iagf_na) == 6 and (iagf_na["p_corr"] < 0.01).all()
    # SA vs NA has no built-in disagreement effect
    dis = pw[(pw["dv"] == "disagreement") & (pw[["A", "B"]].apply(set, axis=1) == {"NA", "SA"})]
    assert (dis["p_corr"] > 0.05).mean() >= 0.8
    assert (read(out["sus_anova"])["p"] < 0.001).all()
    cas = read(out["cas_anova"])
    assert len(cas) == 2 * 8 and (cas["p"] < 0.001).all()
    for key in ("objective_joystick", "objective_haptic", "subjective"):
        assert out[key].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out[key].stat().st_size > 20_000
    report = out["report"].read_text()
    assert report.count("data:image/png;base64,") == 3 and "Greenhouse" in report
    assert "src='http" not in report and "<script" not in report


def test_cell_means_average_trials_first(frames):
    tt = trial_table(frames)
    cm = cell_means(tt)
    assert len(cm) == 12 * 2 * 3 * 3
    one = tt[(tt.participant_id == tt.participant_id.iloc[0]) & (tt.device == "haptic")
             & (tt.scenario == "S2") & (tt.method == "SA")]
    row = cm[(cm.participant_id == one.participant_id.iloc[0]) & (cm.device == "haptic")
             & (cm.scenario == "S2") & (cm.method == "SA")]
    assert row["disagreement"].iloc[0] == pytest.approx(one["disagreement"].mean())


def test_rm_anova_with_too_few_participants():
    df = pd.DataFrame(dict(participant_id=[1, 1, 1], method=["NA", "SA", "IAGF-SA"], y=[1.0, 2.0, 3.0]))
    row, pw = rm_anova(df, "y")
    assert np.isnan(row["p"]) and "needs >= 2 participants" in row["note"] and pw.empty


def test_stars():
    assert [stars(p) for p in (0.0005, 0.005, 0.03, 0.2, float("nan"))] == ["***", "**", "*", "ns", ""]


def test_exports_plain_and_anonymised(frames, tmp_path):
    plain = export(frames, tmp_path / "plain")
    assert {p.name for p in plain} == {f"{t}.{e}" for t in frames for e in ("csv", "parquet")}
    back = pd.read_parquet(tmp_path / "plain" / "trials.parquet")
    assert len(back) == 12 * 18 and back["completion_time"].notna().sum() > 180
    export(frames, tmp_path / "anon", anonymised=True)
    codes = set(frames["participants"]["code"])
    for p in (tmp_path / "anon").glob("*.csv"):
        text = p.read_text()
        assert not any(c in text for c in codes), p
        assert "token" not in text and "mcap_path" not in text
    an = anonymise(frames)
    ids = set(an["participants"]["participant"])
    assert len(ids) == 12 and all(i.startswith("anon-") for i in ids)
    assert set(an["trials"]["participant"]) == ids and set(an["answers"]["participant"]) == ids
    assert "participant_id" not in an["trials"].columns and "submitted_at" not in an["answers"].columns
    an2 = anonymise(frames)
    assert set(an2["participants"]["participant"]) != ids  # fresh ids each export
