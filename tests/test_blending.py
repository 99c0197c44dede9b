"""Action blending and the confidence-driven arbitration β(C)."""

from __future__ import annotations

import numpy as np
import pytest

from iagf.blending import beta_from_confidence, blend, robot_action
from iagf.errors import IAGFError


def test_blend_hand_values():
    assert blend([1.0, 0.0], [0.0, 1.0], beta=0.25) == pytest.approx([0.75, 0.25])
    assert blend([1.0, 2.0, 3.0], [3.0, 2.0, 1.0], beta=0.0) == pytest.approx([1, 2, 3])
    assert blend([1.0, 2.0], [3.0, 4.0], beta=1.0) == pytest.approx([3, 4])


def test_beta_schedule_monotone_and_bounded():
    Cs = np.linspace(0, 1, 101)
    b = [beta_from_confidence(c, beta_max=0.7, C0=0.1) for c in Cs]
    assert b[0] == 0 and b[10] == 0 and b[-1] == pytest.approx(0.7)
    assert np.all(np.diff(b) >= 0)
    assert beta_from_confidence(0.55, beta_max=0.7, C0=0.1) == pytest.approx(0.35)


def test_robot_action_is_posterior_weighted():
    a = robot_action([0.5, 0.25, 0.25], [[1, 0], [0, 1], [0, 0]])
    assert a == pytest.approx([0.5, 0.25])


@pytest.mark.parametrize(
    "call, words",
    [
        (lambda: blend([1, 0], [0, 1], beta=1.5), "beta must lie in [0, 1]"),
        (lambda: blend([1, 0], [0, 1], beta=float("nan")), "beta"),
        (lambda: blend([1, 0], [0, 1, 2], beta=0.5), "a_r must have dimension 2"),
        (lambda: blend([np.inf, 0], [0, 1], beta=0.5), "a_h must be finite"),
        (lambda: beta_from_confidence(1.1), "C must lie in [0, 1]"),
        (lambda: beta_from_confidence(0.5, C0=1.0), "C0"),
        (lambda: robot_action([0.5, 0.5], [[1, 0]]), "actions must have shape"),
    ],
)
def test_invalid_arguments(call, words):
    with pytest.raises(IAGFError) as exc:
        call()
    assert words in str(exc.value)
