"""`iagf-sa evaluate --dims 3` (issue #19): the simulated protocol through the 3-D trial on a tiny grid."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from iagf.errors import IAGFError
from participants.evaluate import DEFAULT_LAYOUT_3D, EvaluationConfig, jobs

SCRIPT = Path(sys.executable).parent / "iagf-sa"


def test_the_3d_config_defaults_to_the_shelf_and_refuses_what_cannot_run():
    cfg = EvaluationConfig(participants=1, dims=3, policy="analytic")
    assert cfg.layout_name == DEFAULT_LAYOUT_3D == "shelf"
    assert {j.dims for j in jobs(cfg)} == {3} and {j.layout for j in jobs(cfg)} == {"shelf"}
    assert EvaluationConfig(participants=1).layout_name == "default"
    with pytest.raises(IAGFError, match="dims"):
        EvaluationConfig(participants=1, dims=4)
    with pytest.raises(IAGFError, match="supports dims"):
        EvaluationConfig(participants=1, dims=2, layout="shelf", policy="analytic")
    with pytest.raises(IAGFError, match="unknown layout"):
        EvaluationConfig(participants=1, dims=3, layout="nowhere", policy="analytic")


def test_evaluate_dims_3_on_a_tiny_grid_writes_its_outputs(tmp_path):
    out = tmp_path / "eval3"
    run = subprocess.run(
        [str(SCRIPT), "evaluate", "--dims", "3", "--participants", "1", "--scenarios", "S1",
         "--tasks-per-scenario", "1", "--policy", "analytic", "--workers", "1", "--timeout", "30",
         "--out", str(out)],
        capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "in 3-D on layout shelf" in run.stdout and "H1: supported in" in run.stdout
    for name in ("simulated_trials.csv", "hypotheses.csv", "confidence_course.png"):
        assert (out / name).stat().st_size > 0, name
    assert "(participant 1, IAGF-SA, joystick, 3-D, layout shelf)" in (out / "report.html").read_text()
    df = pd.read_csv(out / "simulated_trials.csv", keep_default_na=False, na_values=[""])  # "NA" is a method
    assert len(df) == 6  # 1 participant × 1 task × 3 methods × 2 devices
    assert set(df["dims"]) == {3} and set(df["layout"]) == {"shelf"}
    assert set(df["method"]) == {"NA", "SA", "IAGF-SA"} and set(df["device"]) == {"joystick", "haptic"}
    done = df[df["status"] == "completed"]
    assert len(done) >= 5, df[["method", "device", "task", "outcome"]]
    for _, r in done.iterrows():
        assert 0 < r["completion_time"] <= 30 and 0 <= r["alignment_time"] <= r["completion_time"]
        assert 0 <= r["disagreement"] <= 2 and 0 < r["min_manipulability"] < 0.2
        assert all(math.isfinite(r[k]) for k in ("completion_time", "alignment_time"))


def test_evaluate_refuses_a_planar_only_layout_in_3d_by_name(tmp_path):
    from iagf.sim.scene import LAYOUTS

    planar_only = [n for n, lay in LAYOUTS.items() if 3 not in lay.dims]
    bad = ["--layout", planar_only[0]] if planar_only else ["--layout", "nowhere"]
    run = subprocess.run([str(SCRIPT), "evaluate", "--dims", "3", "--participants", "1", "--policy", "analytic",
                          *bad, "--out", str(tmp_path / "x")], capture_output=True, text=True, timeout=120)
    assert run.returncode == 2 and "evaluate:" in run.stderr and "layout" in run.stderr


def test_smoke_dims_3_grasps_the_shelf_item_under_each_method():
    run = subprocess.run([str(SCRIPT), "smoke", "--dims", "3", "--task", "B", "--policy", "analytic"],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "3-D on layout shelf" in run.stdout and "smoke: ok" in run.stdout
    for method in ("NA", "SA", "IAGF-SA"):
        assert any(line.startswith(method) and "success" in line for line in run.stdout.splitlines())
