"""Recursive Bayesian goal inference and confidence."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from iagf.errors import IAGFError
from iagf.inference import confidence, update_posterior


def test_update_hand_value():
    prior = np.array([0.5, 0.3, 0.2])
    enc = np.array([1.0, 0.0, -1.0])
    dirs = np.array([0.5, 0.5, 0.0])
    g = 0.3
    w = prior * np.exp(g * enc + (1 - g) * dirs)
    assert update_posterior(prior, enc, dirs, gamma=g) == pytest.approx(w / w.sum())


def test_switch_prob_mixes_prior_with_uniform_first():
    prior = np.array([1.0, 0.0, 0.0])
    enc = dirs = np.array([-1.0, 1.0, 0.0])
    # eps = 0: the paper exactly; a zero prior stays zero, the change of intent is locked out
    assert update_posterior(prior, enc, dirs, gamma=0.5)[1] == 0.0
    eps = 0.1
    mixed = 0.9 * prior + eps / 3
    w = mixed * np.exp(enc)
    got = update_posterior(prior, enc, dirs, gamma=0.5, switch_prob=eps)
    assert got == pytest.approx(w / w.sum())
    # repeated evidence for goal 1 makes it the most probable within a few updates
    p = prior
    for k in range(20):
        p = update_posterior(p, enc, dirs, gamma=0.5, switch_prob=0.02)
        if confidence(p)[0] == 1:
            break
    assert confidence(p)[0] == 1 and k < 10


def test_confidence():
    assert confidence([0.5, 0.3, 0.2]) == (0, pytest.approx(0.2))
    assert confidence([0.1, 0.2, 0.7]) == (2, pytest.approx(0.5))
    assert confidence([0.4, 0.4, 0.2]) == (0, pytest.approx(0.0))
    assert confidence([1.0]) == (0, 1.0)


sims = st.lists(st.floats(-1, 1), min_size=3, max_size=3)


@settings(max_examples=300, deadline=None)
@given(
    raw=st.lists(st.floats(0.001, 1.0), min_size=3, max_size=3),
    enc=sims,
    dirs=sims,
    gamma=st.floats(0, 1),
    eps=st.floats(0, 0.5),
)
def test_posterior_stays_a_distribution(raw, enc, dirs, gamma, eps):
    prior = np.array(raw) / np.sum(raw)
    p = update_posterior(prior, enc, dirs, gamma=gamma, switch_prob=eps)
    assert p.shape == (3,)
    assert np.all(p >= 0) and np.all(np.isfinite(p))
    assert p.sum() == pytest.approx(1.0)
    g, C = confidence(p)
    assert 0 <= C <= 1 and p[g] == p.max()


def test_evidence_moves_mass_toward_the_better_matching_goal():
    prior = np.full(3, 1 / 3)
    p = update_posterior(prior, [0.9, 0.1, -0.5], [0.8, 0.0, -0.2], gamma=0.5)
    assert p[0] > p[1] > p[2]


@pytest.mark.parametrize(
    "kwargs, words",
    [
        (dict(prior=[0.5, 0.6, 0.1], sim_enc=[0, 0, 0], sim_dir=[0, 0, 0], gamma=0.5), "sum to 1"),
        (dict(prior=[-0.5, 1.5, 0.0], sim_enc=[0, 0, 0], sim_dir=[0, 0, 0], gamma=0.5), "non-negative"),
        (dict(prior=[np.nan, 0.5, 0.5], sim_enc=[0, 0, 0], sim_dir=[0, 0, 0], gamma=0.5), "finite"),
        (dict(prior=[0.5, 0.5], sim_enc=[0, 0, 0], sim_dir=[0, 0], gamma=0.5), "sim_enc must have shape (2,)"),
        (dict(prior=[0.5, 0.5], sim_enc=[0, 0], sim_dir=[0, 2], gamma=0.5), "[-1, 1]"),
        (dict(prior=[0.5, 0.5], sim_enc=[0, np.inf], sim_dir=[0, 0], gamma=0.5), "sim_enc must be finite"),
        (dict(prior=[0.5, 0.5], sim_enc=[0, 0], sim_dir=[0, 0], gamma=1.5), "gamma"),
        (dict(prior=[0.5, 0.5], sim_enc=[0, 0], sim_dir=[0, 0], gamma=0.5, switch_prob=1.0), "switch_prob"),
        (dict(prior=[], sim_enc=[], sim_dir=[], gamma=0.5), "non-empty"),
    ],
)
def test_invalid_arguments(kwargs, words):
    with pytest.raises(IAGFError) as exc:
        update_posterior(**kwargs)
    assert words in str(exc.value)


def test_confidence_rejects_non_distribution():
    with pytest.raises(IAGFError, match="sum to 1"):
        confidence([0.2, 0.2])
