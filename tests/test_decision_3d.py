"""The decision step in 3-D: the numpy path computes the compiled kernel's equations
(checked where both run: the plane), and in 3-D it infers the goal the human heads for, also
when two goals share the horizontal heading and differ only in height."""

from __future__ import annotations

import numpy as np
import pytest

from iagf.config import IAGFConfig
from iagf.decision import DecisionLoop, make_decision
from iagf.errors import IAGFError
from iagf.policies.analytic import AnalyticPolicies
from iagf.policies.encoder import CommandEncoder, EncoderHyper, encoder_shapes
from iagf.policies.observation import PolicyObservation

ITEMS_2D = np.array([[0.60, 0.25], [0.70, -0.05], [0.34, -0.22]])
FIELDS = ("posterior", "a_h", "a_r", "a_SA", "a_g", "v_r_I", "sim_enc", "sim_dir")


def _random_encoder(dims: int, seed: int = 0) -> CommandEncoder:
    """An encoder of the shipped architecture with random weights (a stand-in for the trained one
    where a test weighs sim_enc by γ = 0 or checks only algebra)."""
    h = EncoderHyper(dims=dims)
    rng = np.random.default_rng(seed)
    w = {k: rng.normal(scale=0.3, size=s).astype(np.float32) for k, s in encoder_shapes(h).items()}
    return CommandEncoder(w, {"hyper": h.__dict__, "normalisation": {"max_speed": 0.25}})


def _commands(rng, n):
    """Random commands: mostly informative, some below min_speed, headings that change."""
    heading = rng.normal(size=2)
    for k in range(n):
        if k % 37 == 0:
            heading = rng.normal(size=2)
        r = rng.random()
        if r < 0.12:
            yield rng.normal(size=2) * 0.002  # no direction: no update
        else:
            yield heading / np.linalg.norm(heading) * rng.uniform(0.03, 0.25) + rng.normal(size=2) * 0.02


@pytest.mark.parametrize("kind,config", [("act", IAGFConfig()), ("analytic", IAGFConfig()),
                                         ("act", IAGFConfig(switch_prob=0.0, eta=1.0, beta_C0=0.2, gamma=0.8))])
def test_numpy_path_equals_the_compiled_kernel_in_the_plane(kind, config):
    """The 3-D path's numpy equations against the planar kernel on the same planar inputs."""
    compiled = make_decision(kind, config=config)
    other = make_decision(kind, config=config)
    numpy_loop = DecisionLoop(other.policies, other.encoder, config=config, numpy_path=True)
    assert numpy_loop.numpy_path and not compiled.numpy_path and numpy_loop.dims == 2
    rng = np.random.default_rng(11)
    x = np.array([0.52, 0.0])
    held = updated = 0
    for k, v in enumerate(_commands(rng, 320)):
        if k in (150, 151):  # a reset (twice in a row) in the middle
            compiled.reset()
            numpy_loop.reset()
        obs = PolicyObservation.make(x, 0.2, 0.0, ITEMS_2D)
        a, b = compiled.step(obs, v), numpy_loop.step(obs, v)
        assert a.updated == b.updated and a.g_star == b.g_star
        updated += a.updated
        held += not a.updated
        for name in FIELDS:
            np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=0, atol=1e-12, err_msg=name)
        assert abs(a.C - b.C) <= 1e-12 and abs(a.beta - b.beta) <= 1e-12
        np.testing.assert_allclose(numpy_loop._win, compiled._win, rtol=0, atol=1e-12)
        assert numpy_loop._count == compiled._count
        x = np.clip(x + 0.05 * (a.a_SA - x) + rng.normal(size=2) * 0.002, [0.25, -0.4], [0.8, 0.4])
    assert updated > 200 and held > 20


def _loop3(items_like, *, gamma=0.0, encoder=None):
    cfg = IAGFConfig(gamma=gamma)
    pol = AnalyticPolicies(horizon=cfg.horizon, v_peak=0.8 * cfg.max_speed, dims=3)
    return DecisionLoop(pol, encoder or _random_encoder(3), config=cfg)


def _follow(loop, items, x0, goal, steps=20, speed=0.12):
    """The human heads straight for items[goal] from x0; the arm follows a_h exactly."""
    x = np.array(x0, dtype=float)
    out = None
    for _ in range(steps):
        d = items[goal] - x
        v = speed * d / np.linalg.norm(d)
        out = loop.step(PolicyObservation.make(x, x[2], 0.0, items), v)
        x_seen, x = x, out.a_h
    return out, x_seen


# A (desk) and B (raised) on the same horizontal heading from the start, C elsewhere.
ITEMS_STACKED = np.array([[0.70, 0.10, 0.14], [0.70, 0.10, 0.36], [0.36, -0.22, 0.16]])
START = np.array([0.50, 0.0, 0.25])


@pytest.mark.parametrize("goal", [0, 1, 2])
def test_3d_posterior_goes_to_the_goal_the_human_heads_for(goal):
    loop = _loop3(ITEMS_STACKED)
    out, x = _follow(loop, ITEMS_STACKED, START, goal)
    assert out.g_star == goal and out.posterior[goal] > 0.8
    assert out.a_h.shape == out.a_r.shape == out.a_SA.shape == out.v_r_I.shape == (3,)
    assert out.a_g.shape == (3, 3) and out.posterior.shape == (3,)
    # the intended direction is π_{g*}'s, a unit 3-vector pointing at the goal (analytic: straight)
    d = ITEMS_STACKED[goal] - x
    assert np.linalg.norm(out.v_r_I) == pytest.approx(1.0)
    assert out.v_r_I @ d / np.linalg.norm(d) > 0.99


def test_goals_on_one_horizontal_heading_are_told_apart_by_height():
    """A and B lie on the same horizontal heading; only the vertical component separates them."""
    h_a, h_b = (ITEMS_STACKED[g, :2] - START[:2] for g in (0, 1))
    assert np.allclose(h_a, h_b)
    for goal, other in ((0, 1), (1, 0)):
        loop = _loop3(ITEMS_STACKED)
        out, _ = _follow(loop, ITEMS_STACKED, START, goal, steps=8)
        assert out.posterior[goal] > 3 * out.posterior[other]
        # the same horizontal command without a vertical part cannot tell them apart
        flat = _loop3(ITEMS_STACKED)
        d = ITEMS_STACKED[goal] - START
        v = 0.12 * np.array([d[0], d[1], 0.0]) / np.linalg.norm(d[:2])
        for _ in range(4):
            o = flat.step(PolicyObservation.make(START, START[2], 0.0, ITEMS_STACKED), v)
        assert o.posterior[0] == pytest.approx(o.posterior[1], abs=1e-9)


def test_3d_blend_algebra_and_xd_dot():
    loop = _loop3(ITEMS_STACKED, gamma=0.5)
    x = START.copy()
    v = np.array([0.1, 0.05, -0.04])
    for _ in range(6):
        out = loop.step(PolicyObservation.make(x, x[2], 0.0, ITEMS_STACKED), v)
    cfg = loop.config
    np.testing.assert_allclose(out.a_h, x + cfg.horizon * v)
    np.testing.assert_allclose(out.a_r, out.posterior @ out.a_g)
    assert out.beta == pytest.approx(cfg.beta_max * max(0.0, (out.C - cfg.beta_C0) / (1 - cfg.beta_C0)))
    np.testing.assert_allclose(out.a_SA, (1 - out.beta) * out.a_h + out.beta * out.a_r)
    np.testing.assert_allclose(loop.xd_dot(out, x), (out.a_SA - x) / cfg.horizon)
    assert loop._win.shape == (4, cfg.window, 3)


def test_3d_bad_input_is_refused_and_changes_nothing():
    loop = _loop3(ITEMS_STACKED)
    obs = PolicyObservation.make(START, START[2], 0.0, ITEMS_STACKED)
    loop.step(obs, np.array([0.1, 0.0, 0.02]))
    post, win, count = loop.posterior.copy(), loop._win.copy(), loop._count
    for bad in ([0.1, 0.0], [np.nan, 0.0, 0.0], "up"):
        with pytest.raises(IAGFError, match="v_h"):
            loop.step(obs, bad)
    with pytest.raises(IAGFError, match="dimension"):
        loop.step(PolicyObservation.make(START[:2], 0.25, 0.0, ITEMS_STACKED[:, :2]), np.array([0.1, 0.0, 0.0]))
    act = loop.policies.act
    loop.policies.act = lambda o: np.array([[np.nan, 0.0, 0.0], [0.5, 0.1, 0.2], [0.4, -0.1, 0.2]])
    with pytest.raises(IAGFError, match="finite"):
        loop.step(obs, np.array([0.1, 0.0, 0.02]))
    loop.policies.act = act
    np.testing.assert_array_equal(loop.posterior, post)
    np.testing.assert_array_equal(loop._win, win)
    assert loop._count == count
    # mismatched parts and the planar kernel for a 3-D loop are refused by name
    with pytest.raises(IAGFError, match="encoder embeds 2-D"):
        DecisionLoop(AnalyticPolicies(dims=3), _random_encoder(2))
    with pytest.raises(IAGFError, match="planar"):
        DecisionLoop(AnalyticPolicies(dims=3), _random_encoder(3), numpy_path=False)
    with pytest.raises(IAGFError, match="dims"):
        make_decision("analytic", dims=4)
    with pytest.raises(IAGFError, match="items must have shape"):
        PolicyObservation.make(START, 0.25, 0.0, ITEMS_2D)


def test_shipped_3d_encoder_with_analytic_policies_follows_height():
    """make_decision("analytic", dims=3): the trained 3-D encoder, default γ; the stacked goals."""
    for goal in (0, 1):
        loop = make_decision("analytic", dims=3)
        out, _ = _follow(loop, ITEMS_STACKED, START, goal, steps=15)
        assert loop.dims == 3 and out.g_star == goal and out.posterior[goal] > 0.8


def test_height_blind_reference_cannot_tell_stacked_goals_apart():
    """The model card's reference (a planar loop on the plane projection) sees A and B as one."""
    from iagf.policies.validation import PlaneProjectedLoop

    blind = PlaneProjectedLoop(make_decision("analytic"))
    x = START.copy()
    for _ in range(10):  # heading for B (raised) in 3-D
        d = ITEMS_STACKED[1] - x
        v = 0.12 * d / np.linalg.norm(d)
        out = blind.step(PolicyObservation.make(x, x[2], 0.0, ITEMS_STACKED), v)
        x = x + blind.loop.config.horizon * v
    assert out.updated and out.posterior[0] == pytest.approx(out.posterior[1], abs=1e-12)
    assert out.posterior[2] < out.posterior[0]
    assert out.a_g.shape == (3, 3) and out.a_h.shape == (2,)
    with pytest.raises(ValueError, match="planar"):
        PlaneProjectedLoop(_loop3(ITEMS_STACKED))
