"""The configuration carries the paper's values and refuses invalid ones."""

from __future__ import annotations

import dataclasses

import pytest

from iagf.config import IAGFConfig
from iagf.errors import IAGFError


def test_paper_values_are_the_defaults():
    c = IAGFConfig()
    assert (c.K_p, c.K_d, c.d1, c.alpha, c.window) == (80.0, 10.0, 2.0, 4.0, 6)
    assert 0 < c.m_crit < c.m_th and 0 < c.C_th < 1
    assert c.policy_period == pytest.approx(0.05)


def test_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        IAGFConfig().K_p = 1.0  # type: ignore[misc]


@pytest.mark.parametrize(
    "kwargs, words",
    [
        (dict(K_p=-1), "K_p must be > 0"),
        (dict(C_th=1.0), "C_th"),
        (dict(m_th=0.01, m_crit=0.02), "m_crit < m_th"),
        (dict(gamma=2), "gamma"),
        (dict(window=0), "window"),
        (dict(d1=float("nan")), "d1 must be finite"),
        (dict(K="150"), "K must be a number"),
    ],
)
def test_invalid_values(kwargs, words):
    with pytest.raises(IAGFError) as exc:
        IAGFConfig(**kwargs)
    assert words in str(exc.value)
