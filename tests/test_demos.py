"""Demonstrations collected in the real MuJoCo simulator: styles, format, manifest."""

from __future__ import annotations

import json

import numpy as np
import pytest

from iagf.demos import (
    EPISODE_KEYS,
    STYLES,
    EpisodeSpec,
    OperatorStyle,
    collect,
    episode_specs,
    iter_episodes,
    read_manifest,
    run_episode,
    style_by_name,
)
from iagf.errors import IAGFError


def test_collect_writes_documented_format(tmp_path):
    m = collect(tmp_path, reps=1, seed=5, layouts=("default",), styles=("brisk",), progress=False)
    assert m["format_version"] == 1 and m["counts"]["total"] == 3
    assert m["counts"]["per_goal"] == {"A": 1, "B": 1, "C": 1}
    assert m == read_manifest(tmp_path)
    assert json.loads((tmp_path / "manifest.json").read_text())["styles"].keys() == {"brisk"}
    eps = list(iter_episodes(tmp_path))
    for entry, ep in eps:
        assert set(ep) == set(EPISODE_KEYS)
        T = ep["t"].shape[0]
        assert ep["x"].shape == (T, 2) and ep["items"].shape == (T, 3, 2) and T == entry["steps"]
        np.testing.assert_allclose(ep["a"], ep["x"] + 0.1 * ep["v"])
        g = int(ep["goal"])
        # The demonstrator ends at its goal and grasps it.
        assert np.linalg.norm(ep["x"][-1] - ep["items"][-1, g]) < 0.02
        assert ep["gripper"][-1] == 1.0 and ep["gripper"][0] == 0.0
        assert np.all(np.linalg.norm(ep["v"], axis=1) <= 0.25 + 1e-9)
    assert sum(e["success"] for e, _ in eps) >= 2
    # Same seed, same data.
    again = run_episode(EpisodeSpec(goal=0, style="brisk", layout="default", seed=eps[0][0]["seed"]))
    np.testing.assert_allclose(again["x"], eps[0][1]["x"])


def test_styles_differ_and_bad_names_are_refused():
    assert len({(s.peak_speed, s.curvature, s.hesitation, s.noise) for s in STYLES}) == len(STYLES) >= 4
    with pytest.raises(IAGFError, match="unknown operator style 'lazy'"):
        style_by_name("lazy")
    with pytest.raises(IAGFError, match="peak_speed"):
        OperatorStyle("x", peak_speed=0.5, curvature=0, hesitation=0, pause_s=0, noise=0)
    with pytest.raises(IAGFError, match="reps"):
        episode_specs(0)
    specs = episode_specs(2)
    assert len(specs) == 2 * 2 * len(STYLES) * 3 and len({s.seed for s in specs}) == len(specs)


def test_missing_dataset_says_what_to_run(tmp_path):
    with pytest.raises(IAGFError, match="iagf-sa collect"):
        read_manifest(tmp_path)
