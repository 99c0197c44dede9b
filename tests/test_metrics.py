"""The four objective metrics on hand-computed series."""

import math

import numpy as np
import pytest

from iagf.errors import IAGFError
from iagf.metrics import (
    alignment_time, disagreement, min_manipulability, task_completion_time, trial_metrics,
)


def test_completion_time():
    t = [1.0, 1.5, 2.0, 4.0]
    assert task_completion_time(t, t_grasp=3.0) == 2.0
    assert math.isnan(task_completion_time(t, t_grasp=None))


def test_disagreement_hand_computed():
    u_h = [[1, 0], [1, 0], [0, 1], [0, 0], [1, 0]]
    u_r = [[1, 0], [0, 1], [0, -1], [1, 0], [0, 0]]
    # valid samples 0,1,2: cos = 1, 0, -1 → mean 0 → disagreement 1
    assert disagreement(u_h, u_r) == pytest.approx(1.0)
    assert disagreement([[2, 0]], [[3, 0]]) == pytest.approx(0.0)
    assert disagreement([[1, 0]], [[-1, 0]]) == pytest.approx(2.0)
    assert disagreement([[1, 1]], [[1, 0]]) == pytest.approx(1 - 1 / np.sqrt(2))
    assert math.isnan(disagreement([[0, 0]], [[1, 0]]))


def test_alignment_time_final_stay_only():
    t = np.arange(10) * 1.0
    # near (≤5 cm) at samples 1-2 (earlier pass), away 3-5, near 6..9; grasp at t=8.5
    d = [0.2, 0.01, 0.02, 0.3, 0.3, 0.3, 0.04, 0.03, 0.0, 0.0]
    x = np.stack([d, np.zeros(10)], axis=1)
    assert alignment_time(t, x, [0, 0], t_grasp=8.5) == pytest.approx(8.5 - 6.0)
    assert alignment_time(t, x, [0, 0], t_grasp=4.0) == 0.0
    assert alignment_time(t, x, [0, 0], t_grasp=2.0) == pytest.approx(1.0)
    # a bigger radius joins the stays
    assert alignment_time(t, x, [0, 0], t_grasp=8.5, radius=0.5) == pytest.approx(8.5)
    assert math.isnan(alignment_time(t, x, [0, 0], t_grasp=None))


def test_min_manipulability_up_to_grasp():
    t = [0, 1, 2, 3]
    m = [0.08, 0.05, 0.06, 0.01]
    assert min_manipulability(t, m, t_grasp=2.5) == 0.05
    assert min_manipulability(t, m, t_grasp=None) == 0.01


def test_trial_metrics_straight_approach():
    # 0.1 s steps, moving along +x at 0.05 m per step toward goal (0.5, 0); robot agrees.
    n = 11
    t = np.arange(n) * 0.1
    x = np.stack([np.arange(n) * 0.05, np.zeros(n)], axis=1)
    a_h = x + [0.05, 0.0]
    a_r = x + [0.05, 0.05]  # 45° off
    m = np.linspace(0.09, 0.04, n)
    tm = trial_metrics(t, x, a_h, a_r, m, [0.5, 0.0], t_grasp=1.0)
    assert tm.completion_time == pytest.approx(1.0)
    assert tm.disagreement == pytest.approx(1 - np.cos(np.pi / 4))
    assert tm.alignment_time == pytest.approx(0.1)  # x within 5 cm from t = 0.9 (0.45 m)
    assert tm.min_manipulability == pytest.approx(0.04)
    assert set(tm.as_dict()) == {"completion_time", "disagreement", "alignment_time", "min_manipulability"}


@pytest.mark.parametrize("call, msg", [
    (lambda: task_completion_time([0, 1, 1], t_grasp=0.5), "strictly increasing"),
    (lambda: task_completion_time([], t_grasp=None), "at least one"),
    (lambda: task_completion_time([0, 1], t_grasp=2.0), "t_grasp must lie"),
    (lambda: task_completion_time([0, 1], t_grasp=math.nan), "t_grasp must be a finite"),
    (lambda: disagreement([[1, 0]], [[1, 0], [1, 0]]), "u_r must have shape"),
    (lambda: disagreement([[1, math.nan]], [[1, 0]]), "u_h must be finite"),
    (lambda: alignment_time([0, 1], [[0, 0], [0, 0]], [0, 0], t_grasp=1, radius=0), "radius"),
    (lambda: alignment_time([0, 1], [[0, 0]], [0, 0], t_grasp=1), "x must have shape"),
    (lambda: min_manipulability([0, 1], [0.1], t_grasp=None), "m must have shape"),
    (lambda: trial_metrics([0, 1], [[0, 0]] * 2, [[0, 0]] * 2, [[0, 0]], [1, 1], [0, 0], t_grasp=None),
     "a_r must have shape"),
])
def test_metrics_reject_bad_input(call, msg):
    with pytest.raises(IAGFError, match=msg):
        call()
