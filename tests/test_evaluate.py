"""Headless evaluation with simulated participants (issue 6): smoke, metrics, figures, determinism."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from iagf.errors import IAGFError
from participants.evaluate import EvaluationConfig, evaluate, jobs, participant_params, summary_table

SCRIPT = Path(sys.executable).parent / "iagf-sa"


def test_smoke_command_passes():
    out = subprocess.run([str(SCRIPT), "smoke", "--policy", "act"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "smoke: ok" in out.stdout
    for method in ("NA", "SA", "IAGF-SA"):
        assert any(line.startswith(method) and "success" in line for line in out.stdout.splitlines())


def test_smoke_fails_loudly_on_an_impossible_trial():
    # a 0.5 s timeout cannot reach a grasp: every method must be reported and the exit non-zero
    out = subprocess.run([str(SCRIPT), "smoke", "--timeout", "0.5", "--policy", "analytic"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 1
    assert "smoke: FAILED" in out.stderr and "outcome timeout" in out.stderr


CFG = EvaluationConfig(participants=2, seed=7, trial_timeout_s=20, policy="analytic", tasks_per_scenario=1,
                       scenarios=("S1", "S2"))


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    a = evaluate(CFG, tmp_path_factory.mktemp("eval_a"), workers=1)
    b = evaluate(CFG, tmp_path_factory.mktemp("eval_b"), workers=2)
    return a, b


def test_every_metric_finite_and_in_range(two_runs):
    res, _ = two_runs
    df = pd.DataFrame(res.rows)
    assert len(df) == len(jobs(CFG)) == 2 * 2 * 3 * 2  # participants × scenarios × methods × devices
    assert set(df["method"]) == {"NA", "SA", "IAGF-SA"} and set(df["device"]) == {"joystick", "haptic"}
    done = df[df["status"] == "completed"]
    assert len(done) >= 0.9 * len(df), df[["method", "task", "outcome"]]
    for _, r in done.iterrows():
        assert 0 < r["completion_time"] <= CFG.trial_timeout_s
        assert 0 <= r["alignment_time"] <= r["completion_time"]
        assert 0 <= r["disagreement"] <= 2
        assert 0 < r["min_manipulability"] < 0.2
    assert all(math.isfinite(v) for v in df["disagreement"]) and all(math.isfinite(v) for v in df["min_manipulability"])


def test_every_figure_and_table_is_written(two_runs):
    res, _ = two_runs
    for key in ("objective_joystick", "objective_haptic", "report", "hypotheses", "objective_anova",
                "objective_pairwise", "trials_raw", "confidence_course"):
        path = res.files[key]
        assert path.exists() and path.stat().st_size > 0, key
    assert res.files["objective_joystick"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    html = res.files["report"].read_text()
    assert "<img" in html and "rANOVA" in html
    assert "Confidence, field mode and d_h in one S1, S2" in html and html.count("<img") >= 3
    hyp = res.hypotheses
    assert set(hyp["hypothesis"]) == {"H1", "H2"}
    assert "H1: supported in" in summary_table(hyp)


def test_same_seed_identical_tables_whatever_the_worker_count(two_runs):
    a, b = two_runs
    assert pd.DataFrame(a.rows).equals(pd.DataFrame(b.rows))
    pd.testing.assert_frame_equal(a.hypotheses, b.hypotheses)
    ta = pd.read_csv(a.files["objective_anova"])
    tb = pd.read_csv(b.files["objective_anova"])
    pd.testing.assert_frame_equal(ta, tb)


def test_participants_differ_and_are_reproducible():
    assert participant_params(0, 1) == participant_params(0, 1)
    assert participant_params(0, 1) != participant_params(0, 2)
    assert participant_params(0, 1) != participant_params(1, 1)


@pytest.mark.parametrize("kwargs, words", [
    (dict(participants=0), "participants"),
    (dict(trial_timeout_s=0), "trial_timeout_s"),
    (dict(policy="oracle"), "policy"),
])
def test_bad_configs(kwargs, words):
    with pytest.raises(IAGFError, match=words):
        EvaluationConfig(**kwargs)


def test_uncorrected_rm_anova_matches_pingouin():
    """The fallback used when there are too few participants for Mauchly's test agrees with
    pingouin's uncorrected F and p wherever pingouin can compute them."""
    import numpy as np
    import pingouin as pg

    from participants.analysis import _rm_anova_uncorrected

    rng = np.random.default_rng(0)
    rows = [dict(s=s, m=m, y=float(rng.normal(i * 0.5 + s * 0.1, 1.0))) for s in range(6) for i, m in enumerate("abc")]
    d = pd.DataFrame(rows)
    ours = _rm_anova_uncorrected(d, dv="y", within="m", subject="s").iloc[0]
    ref = pg.rm_anova(data=d, dv="y", within="m", subject="s", correction=False).iloc[0]
    assert ours["F"] == pytest.approx(ref["F"]) and ours["p_unc"] == pytest.approx(ref["p_unc"])
