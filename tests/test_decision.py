"""The decision loop on the shipped weights: its algebra, its bad-input errors, and the model
card's validation figures re-checked on held-out simulated runs (fresh seeds, real MuJoCo)."""

from __future__ import annotations

import numpy as np
import pytest

from iagf.config import IAGFConfig
from iagf.decision import DecisionLoop, make_decision
from iagf.policies.kind import PolicyKind
from iagf.errors import IAGFError
from iagf.policies.analytic import AnalyticPolicies
from iagf.policies.encoder import CommandEncoder
from iagf.policies.observation import PolicyObservation
from iagf.policies.validation import validate

ITEMS = np.array([[0.60, 0.25], [0.70, -0.05], [0.34, -0.22]])
CFG = IAGFConfig()


def obs(x=(0.52, 0.0)):
    return PolicyObservation.make(x, 0.2, 0.0, ITEMS)


def test_blending_algebra_and_intended_direction():
    loop = make_decision("act")
    x = np.array([0.52, 0.0])
    v_h = np.array([0.02, 0.15])  # toward A
    for _ in range(8):
        out = loop.step(obs(x), v_h)
    assert out.updated and out.g_star == 0 and out.C > CFG.C_th
    np.testing.assert_allclose(out.posterior.sum(), 1.0)
    np.testing.assert_allclose(out.a_h, x + CFG.horizon * v_h)
    np.testing.assert_allclose(out.a_r, out.posterior @ out.a_g)
    assert out.beta == pytest.approx(CFG.beta_max * out.C)
    np.testing.assert_allclose(out.a_SA, (1 - out.beta) * out.a_h + out.beta * out.a_r)
    d = out.a_g[0] - x
    np.testing.assert_allclose(out.v_r_I, d / np.linalg.norm(d))
    np.testing.assert_allclose(loop.xd_dot(out, x), (out.a_SA - x) / CFG.horizon)
    assert out.sim_dir[0] > 0.9 > out.sim_dir[2]


def test_slow_command_does_not_update_posterior():
    loop = make_decision("analytic")
    before = loop.posterior.copy()
    out = loop.step(obs(), np.array([0.005, 0.0]))  # below min_speed = 0.01 m/s
    assert not out.updated
    np.testing.assert_array_equal(out.posterior, before)
    assert np.all(out.sim_enc == 0) and np.all(out.sim_dir == 0)
    out = loop.step(obs(), np.array([0.0, -0.1]))
    assert out.updated and not np.array_equal(out.posterior, before)


def test_bad_input_is_refused_and_changes_nothing():
    loop = make_decision("analytic")
    loop.step(obs(), np.array([0.1, 0.0]))
    before = loop.posterior.copy()
    with pytest.raises(IAGFError, match="v_h"):
        loop.step(obs(), np.array([np.nan, 0.0]))
    with pytest.raises(IAGFError, match="v_h"):
        loop.step(obs(), np.array([0.1, 0.0, 0.0]))
    with pytest.raises(IAGFError, match="items"):
        loop.step(PolicyObservation.make((0.5, 0.0), 0.2, 0.0, ITEMS[:2]), np.array([0.1, 0.0]))
    np.testing.assert_array_equal(loop.posterior, before)
    with pytest.raises(IAGFError, match="unknown policy 'mlp'.*analytic"):
        make_decision("mlp")
    assert PolicyKind.parse("act") is PolicyKind.ACT


def test_encoder_window_must_match_config():
    enc = CommandEncoder.load()
    with pytest.raises(IAGFError, match="window"):
        DecisionLoop(AnalyticPolicies(), enc, config=IAGFConfig(window=4))


@pytest.fixture(scope="module")
def held_out_act():
    # Seeds far from both `iagf-sa collect` (0..) and the model card's validation (9_000_000..).
    return validate(lambda: make_decision("act"), styles=("brisk", "hesitant"), layouts=("default",),
                    seed=7_300_000, config=CFG)


def test_goal_accuracy_at_half_path_on_held_out_runs(held_out_act):
    assert held_out_act.n_single == 6
    assert held_out_act.accuracy_at_half >= 0.9


def test_switch_latency_on_held_out_runs(held_out_act):
    lat = np.asarray(held_out_act.switch_latencies)
    assert lat.shape == (8,)
    print(f"median switch latency {np.median(lat):.2f} s, all {np.round(lat, 2)}")
    assert np.median(lat) <= 1.0


def test_policy_direction_agrees_with_goal_direction(held_out_act):
    assert held_out_act.direction_cosine_median >= 0.9
