"""The guidance field (Eq. 2, IntGF, SinGF, hybrid, f_c) against hand-computed values and properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from iagf.errors import IAGFError
from iagf.field import (
    FieldMode,
    FieldSample,
    field_outline,
    fuse,
    guidance_force,
    intent_d2,
    intent_field,
    intent_mode,
    radial_length,
    singularity_d2,
    singularity_direction,
    singularity_field,
    singularity_mode,
)

P, A = FieldMode.PASSIVE, FieldMode.ACTIVE


def unit(*v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


# --- Eq. 2 -----------------------------------------------------------------------------------


def test_radial_length_hand_values_2d():
    # d = d1 - d2 cos(phi) passive, d1 + d2 cos(phi) active; v_r = x axis.
    v_r = [1.0, 0.0]
    for deg, c in [(0, 1.0), (60, 0.5), (90, 0.0), (180, -1.0)]:
        u = [math.cos(math.radians(deg)), math.sin(math.radians(deg))]
        assert radial_length(u, v_r, d1=2.0, d2=1.5, mode=P) == pytest.approx(2.0 - 1.5 * c)
        assert radial_length(u, v_r, d1=2.0, d2=1.5, mode=A) == pytest.approx(2.0 + 1.5 * c)


def test_radial_length_3d():
    u = unit(1, 1, 1)
    v_r = unit(0, 0, 1)
    assert radial_length(u, v_r, d1=2, d2=1, mode=P) == pytest.approx(2 - 1 / math.sqrt(3))


@pytest.mark.parametrize("dim", [2, 3])
def test_passive_shortest_and_active_longest_along_v_r(dim):
    rng = np.random.default_rng(dim)
    v_r = unit(*rng.normal(size=dim))
    d1, d2 = 2.0, 1.3
    for mode, pick, expected in [(P, np.argmin, d1 - d2), (A, np.argmax, d1 + d2)]:
        pts = field_outline(v_r, d1=d1, d2=d2, mode=mode, n=4000)
        r = np.linalg.norm(pts, axis=1)
        k = pick(r)
        assert r[k] == pytest.approx(expected, abs=2e-3 if dim == 3 else 1e-5)
        assert pts[k] / r[k] @ v_r == pytest.approx(1.0, abs=0.02)


def test_outline_shape_closed_curve_and_phi_range():
    pts = field_outline([0.0, 1.0], d1=2, d2=0.5, mode=P, n=8)
    assert pts.shape == (8, 2)
    # last sample is phi = pi, i.e. direction (-1, 0), radius d1 (orthogonal to v_r)
    assert pts[-1] == pytest.approx([-2.0, 0.0], abs=1e-12)
    # phi = -pi/2 + ... the sample pointing along -v_r has the longest passive radius d1 + d2
    assert np.max(np.linalg.norm(pts, axis=1)) == pytest.approx(2.5)
    assert field_outline(unit(1, 2, 3), d1=2, d2=1, mode=A, n=50).shape == (50, 3)


def test_isotropic_when_d2_zero():
    pts = field_outline([1.0, 0.0], d1=2, d2=0, mode=A, n=64)
    assert np.allclose(np.linalg.norm(pts, axis=1), 2.0)


# --- IntGF -------------------------------------------------------------------------------------


def test_intent_d2_hand_values():
    # C < C_th: d1*C/C_th ; C >= C_th: d1*(C - C_th)/(1 - C_th)
    assert intent_d2(0.0, C_th=0.4, d1=2) == 0.0
    assert intent_d2(0.2, C_th=0.4, d1=2) == pytest.approx(1.0)
    assert intent_d2(0.4, C_th=0.4, d1=2) == pytest.approx(0.0)
    assert intent_d2(0.7, C_th=0.4, d1=2) == pytest.approx(1.0)
    assert intent_d2(1.0, C_th=0.4, d1=2) == pytest.approx(2.0)
    assert intent_mode(0.39, C_th=0.4) is P
    assert intent_mode(0.4, C_th=0.4) is A


@pytest.mark.parametrize("C_th", [0.2, 0.4, 0.7])
def test_intent_d2_grows_with_C_in_each_mode(C_th):
    lo = np.linspace(0, C_th, 50, endpoint=False)
    hi = np.linspace(C_th, 1, 50)
    for seg in (lo, hi):
        d2 = [intent_d2(c, C_th=C_th, d1=2) for c in seg]
        assert np.all(np.diff(d2) > 0)
        assert all(0 <= v <= 2 for v in d2)


def test_intent_field_sign_rule_and_d_h():
    v_r = [1.0, 0.0]
    v_h = unit(1, 1)
    cos = 1 / math.sqrt(2)
    low = intent_field(v_h, v_r, C=0.2, C_th=0.4, d1=2)
    assert low.mode is P and low.source == "intent"
    assert low.d_h == pytest.approx(2 - 1.0 * cos)
    high = intent_field(v_h, v_r, C=0.7, C_th=0.4, d1=2)
    assert high.mode is A
    assert high.d_h == pytest.approx(2 + 1.0 * cos)
    # at C = C_th the sign is 0 in the paper and d2 = 0: isotropic d_h = d1
    assert intent_field(v_h, v_r, C=0.4, C_th=0.4, d1=2).d_h == pytest.approx(2.0)


# --- SinGF -------------------------------------------------------------------------------------


def test_singularity_d2_hand_values_and_literal_boundary():
    kw = dict(m_th=0.05, m_crit=0.025, d1=2.0)
    assert singularity_d2(0.08, **kw) == 0.0
    assert singularity_d2(0.05, **kw) == pytest.approx(0.0)
    assert singularity_d2(0.0375, **kw) == pytest.approx(1.0)
    assert singularity_d2(0.025, **kw) == pytest.approx(2.0)  # literal: d1 at m_crit
    assert singularity_d2(0.0125, **kw) == pytest.approx(1.0)
    assert singularity_d2(0.0, **kw) == pytest.approx(2.0)
    assert singularity_mode(0.0251, m_th=0.05, m_crit=0.025) is P
    assert singularity_mode(0.025, m_th=0.05, m_crit=0.025) is A
    assert singularity_mode(0.0500001, m_th=0.05, m_crit=0.025) is None


def test_singularity_d2_grows_as_m_falls_in_each_band():
    for seg in (np.linspace(0.05, 0.025, 40), np.linspace(0.0249, 0.0, 40)):
        d2 = [singularity_d2(m, m_th=0.05, m_crit=0.025, d1=2) for m in seg]
        assert np.all(np.diff(d2) > 0)


def test_singularity_field_modes():
    v_h, v_r = unit(1, 0), unit(0, 1)
    kw = dict(m_th=0.05, m_crit=0.025, d1=2.0)
    assert singularity_field(v_h, v_r, m=0.09, **kw) is None
    s = singularity_field(v_h, unit(1, 1), m=0.0375, **kw)
    assert s.mode is P and s.d_h == pytest.approx(2 - 1 / math.sqrt(2))
    s = singularity_field(v_h, unit(1, 1), m=0.0125, **kw)
    assert s.mode is A and s.d_h == pytest.approx(2 + 1 / math.sqrt(2))
    assert singularity_field(v_h, None, m=0.03, **kw) is None


def test_singularity_direction():
    # m rose: along the motion; m fell: against it; no motion: None
    assert singularity_direction(0.05, 0.06, [0, 0], [0.02, 0]) == pytest.approx([1, 0])
    assert singularity_direction(0.06, 0.05, [0, 0], [0, 0.01]) == pytest.approx([0, -1])
    assert singularity_direction(0.05, 0.04, [0.1, 0.1], [0.1, 0.1]) is None
    assert singularity_direction(0.05, 0.05, [0, 0], [0.1, 0]) is None
    v = singularity_direction(0.05, 0.04, [0, 0, 0], [1, 2, 2])
    assert v == pytest.approx(-np.array([1, 2, 2]) / 3)


# --- Hybrid --------------------------------------------------------------------------------------


def test_fuse_two_equal_fields():
    a = intent_field(unit(1, 0), unit(1, 1), C=0.2, C_th=0.4, d1=2)
    b = singularity_field(unit(1, 0), unit(1, 1), m=0.0375, m_th=0.05, m_crit=0.025, d1=2)
    assert a.d_h == pytest.approx(b.d_h)
    h = fuse(a, b, alpha=4)
    assert h.mode is P and h.source == "hybrid"
    assert h.d_h == pytest.approx(2 ** 0.25 * a.d_h)
    # the fused outline is the pointwise fusion, and its radius along v_h is d_h
    assert h.radius(unit(1, 0)) == pytest.approx(h.d_h)
    r_each = np.linalg.norm(a.outline(32), axis=1)
    assert np.linalg.norm(h.outline(32), axis=1) == pytest.approx(2 ** 0.25 * r_each)


def test_fuse_homogeneous_active_hand_value():
    a = intent_field(unit(1, 0), unit(1, 0), C=1.0, C_th=0.4, d1=2)  # d_h = 4
    b = singularity_field(unit(1, 0), unit(0, 1), m=0.0125, m_th=0.05, m_crit=0.025, d1=2)  # d_h = 2
    h = fuse(a, b, alpha=4)
    assert h.mode is A
    assert h.d_h == pytest.approx((4**4 + 2**4) ** 0.25)
    assert h.v_r == pytest.approx([1, 0])  # larger d2 leads


@pytest.mark.parametrize("C,m", [(0.2, 0.0125), (0.8, 0.04)])
def test_fuse_heterogeneous_keeps_stiffness_field(C, m):
    i = intent_field(unit(1, 0), unit(1, 1), C=C, C_th=0.4, d1=2)
    s = singularity_field(unit(1, 0), unit(0, 1), m=m, m_th=0.05, m_crit=0.025, d1=2)
    assert i.mode is not s.mode
    h = fuse(i, s, alpha=4)
    assert h.mode is A
    assert h is (i if i.mode is A else s)


def test_fuse_without_singular_field_is_intent():
    i = intent_field(unit(1, 0), unit(1, 1), C=0.5, C_th=0.4, d1=2)
    assert fuse(i, None, alpha=4) is i


# --- Guidance force --------------------------------------------------------------------------------


def test_guidance_force_hand_values():
    s = intent_field(unit(1, 0), unit(1, 0), C=0.2, C_th=0.4, d1=2)  # passive, d_h = 1
    f = guidance_force(s, K_p=80, K_d=10, x_d=[1, 1], x=[0, 0], x_dot=[0.1, -0.2])
    assert f == pytest.approx([-1.0, 2.0])
    s = intent_field(unit(1, 0), unit(1, 0), C=0.7, C_th=0.4, d1=2)  # active, d_h = 3
    f = guidance_force(s, K_p=80, K_d=10, x_d=[0.01, 0.0], x=[0.0, 0.0], x_dot=[5, 5])
    assert f == pytest.approx([2.4, 0.0])


unit2 = st.tuples(st.floats(-math.pi, math.pi), st.just(0)).map(lambda t: np.array([math.cos(t[0]), math.sin(t[0])]))
vel = st.lists(st.floats(-2, 2, allow_nan=False), min_size=2, max_size=2).map(np.array)


@settings(max_examples=200, deadline=None)
@given(vh=unit2, vr=unit2, C=st.floats(0, 0.399), m=st.floats(0.0251, 0.05), xdot=vel)
def test_passive_force_never_does_positive_work(vh, vr, C, m, xdot):
    i = intent_field(vh, vr, C=C, C_th=0.4, d1=2)
    s = singularity_field(vh, vr, m=m, m_th=0.05, m_crit=0.025, d1=2)
    h = fuse(i, s, alpha=4)
    assert h.mode is P
    f = guidance_force(h, K_p=80, K_d=10, x_d=[0, 0], x=[0, 0], x_dot=xdot)
    assert f @ xdot <= 1e-12


@settings(max_examples=200, deadline=None)
@given(vh=unit2, vr=unit2, C=st.floats(0, 1), d1=st.floats(0.1, 5))
def test_intent_field_matches_independent_formula(vh, vr, C, d1):
    C_th = 0.4
    d2 = d1 * C / C_th if C < C_th else d1 * C / (1 - C_th) - d1 * C_th / (1 - C_th)
    sign = np.sign(C - C_th)
    expected = d1 + sign * d2 * float(vh @ vr)
    got = intent_field(vh, vr, C=C, C_th=C_th, d1=d1)
    assert got.d_h == pytest.approx(expected, abs=1e-9)
    assert got.d1 - got.d2 - 1e-9 <= got.d_h <= got.d1 + got.d2 + 1e-9


# --- invalid arguments ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "call, words",
    [
        (lambda: radial_length([0, 0], [1, 0], d1=2, d2=1, mode=P), "zero vector"),
        (lambda: radial_length([2, 0], [1, 0], d1=2, d2=1, mode=P), "unit vector"),
        (lambda: radial_length([np.nan, 0], [1, 0], d1=2, d2=1, mode=P), "finite"),
        (lambda: radial_length([1, 0], [np.inf, 0], d1=2, d2=1, mode=P), "finite"),
        (lambda: radial_length([1, 0], [1, 0], d1=2, d2=-0.1, mode=P), "d2 must be >= 0"),
        (lambda: radial_length([1, 0], [1, 0], d1=2, d2=2.5, mode=P), "must not exceed d1"),
        (lambda: radial_length([1, 0], [1, 0, 0], d1=2, d2=1, mode=P), "dimension 2"),
        (lambda: radial_length([1, 0, 0, 0], [1, 0, 0, 0], d1=2, d2=1, mode=P), "dimension 2 or 3"),
        (lambda: radial_length([1, 0], [1, 0], d1=2, d2=1, mode="passive"), "FieldMode"),
        (lambda: field_outline([1, 0], d1=2, d2=1, mode=P, n=2), "n must be"),
        (lambda: intent_d2(1.2, C_th=0.4, d1=2), "C must lie in [0, 1]"),
        (lambda: intent_d2(-0.1, C_th=0.4, d1=2), "C must lie in [0, 1]"),
        (lambda: intent_d2(0.5, C_th=1.0, d1=2), "C_th"),
        (lambda: intent_field([1, 0], [1, 0], C=np.nan, C_th=0.4, d1=2), "C must be finite"),
        (lambda: singularity_d2(-0.01, m_th=0.05, m_crit=0.025, d1=2), "m (manipulability)"),
        (lambda: singularity_d2(0.01, m_th=0.02, m_crit=0.025, d1=2), "m_crit < m_th"),
        (lambda: singularity_field([0, 0], [1, 0], m=0.03, m_th=0.05, m_crit=0.025, d1=2), "v_h"),
        (lambda: singularity_direction(0.1, 0.2, [0, 0], [0, 0, 0]), "x_now must have dimension 2"),
        (lambda: singularity_direction(np.nan, 0.2, [0, 0], [1, 0]), "m_prev must be finite"),
        (lambda: fuse("x", None, alpha=4), "intent must be a FieldSample"),
        (lambda: fuse(intent_field([1, 0], [1, 0], C=0.5, C_th=0.4, d1=2), None, alpha=0), "alpha"),
        (lambda: guidance_force(None, K_p=80, K_d=10, x_d=[0, 0], x=[0, 0], x_dot=[0, 0]), "FieldSample"),
        (
            lambda: guidance_force(
                intent_field([1, 0], [1, 0], C=0.5, C_th=0.4, d1=2), K_p=80, K_d=10, x_d=[0, 0, 0], x=[0, 0], x_dot=[0, 0]
            ),
            "x_d must have dimension 2",
        ),
    ],
)
def test_invalid_arguments_raise_named_errors(call, words):
    with pytest.raises(IAGFError) as exc:
        call()
    assert words in str(exc.value)


def test_fuse_mismatched_dimensions():
    a = intent_field([1, 0], [1, 0], C=0.2, C_th=0.4, d1=2)
    b = singularity_field([1, 0, 0], [1, 0, 0], m=0.03, m_th=0.05, m_crit=0.025, d1=2)
    with pytest.raises(IAGFError, match="share a dimension"):
        fuse(a, b, alpha=4)


def test_fuse_refuses_a_negative_radial_length_by_name():
    """A sample whose d_h < 0 (not one Eq. 2 can give: a hand-made or rounded one) is refused
    by fuse with an error naming d_h, instead of a complex power mean."""
    import dataclasses

    v = np.array([1.0, 0.0])
    good = intent_field(v, v, C=0.2, C_th=0.4, d1=1.0)
    bad = dataclasses.replace(good, d_h=-2.220446049250313e-16)
    s = singularity_field(v, v, m=0.03, m_th=0.05, m_crit=0.025, d1=1.0)
    assert s.mode is good.mode
    for i, j in ((bad, s), (s, bad)):
        with pytest.raises(IAGFError, match="d_h >= 0"):
            fuse(i, j, alpha=4)
    assert isinstance(fuse(good, s, alpha=4).d_h, float)


def test_field_sample_is_frozen_and_serialisable():
    s = intent_field([1, 0], [0, 1], C=0.9, C_th=0.4, d1=2)
    assert isinstance(s, FieldSample)
    with pytest.raises(Exception):
        s.d_h = 3.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        s.v_r[0] = 5.0
    d = s.as_dict()
    assert d["mode"] == "active" and d["v_r"] == [0.0, 1.0]


def test_a_direction_along_v_r_whose_dot_rounds_above_one_gives_a_radius_of_zero_not_below():
    """uᵀv of a unit vector with itself can round to 1 + 2⁻⁵²; Eq. 2 with d1 = d2 then gave
    d_h = −2.2e-16 and fuse's power mean a complex number. The cosine is clipped to [−1, 1]."""
    from iagf.field import FieldMode, _sample, field_outline, fuse, radial_length

    v = np.array([-0.8288355951220819, 0.5594922307401815])
    assert float(v @ v) > 1.0  # the rounding this test is about
    s = _sample(v, v, d1=1.0, d2=1.0, mode=FieldMode.PASSIVE, source="intent")
    assert s.d_h == 0.0
    assert radial_length(v, v, d1=1.0, d2=1.0, mode=FieldMode.PASSIVE) == 0.0
    other = _sample(v, v, d1=1.0, d2=0.5, mode=FieldMode.PASSIVE, source="singular")
    fused = fuse(s, other, alpha=2.0)
    assert isinstance(fused.d_h, float) and fused.d_h == pytest.approx(0.5)
    assert np.all(np.isfinite(fused.outline(directions=np.array([v]))))
    assert np.all(field_outline(v, d1=1.0, d2=1.0, mode=FieldMode.PASSIVE, directions=np.array([v])) == 0.0)


# --- the decision step's unchecked path: the same floats as the checked functions -------------

from iagf.field import _dot, _singularity_direction, field_lengths, samples_of  # noqa: E402


def _same_sample(a, b):
    """Two FieldSamples (or None) equal to the last bit, components included."""
    if a is None or b is None:
        assert a is None and b is None
        return
    assert (a.mode, a.source, a.alpha) == (b.mode, b.source, b.alpha)
    assert (a.d1, a.d2, a.d_h) == (b.d1, b.d2, b.d_h)  # exact, not approx
    assert a.v_r.tobytes() == b.v_r.tobytes() and a.v_h.tobytes() == b.v_h.tobytes()
    assert not a.v_r.flags.writeable and not a.v_h.flags.writeable
    assert len(a.components) == len(b.components)
    for ca, cb in zip(a.components, b.components):
        _same_sample(ca, cb)


def _rand_unit(rng, D):
    v = rng.normal(size=D)
    return v / np.linalg.norm(v)


@pytest.mark.parametrize("D", [2, 3])
def test_field_lengths_and_samples_of_equal_the_checked_functions_bit_for_bit(D):
    """Every branch: IntGF passive / active / off, SinGF off / passive / active / no direction,
    homogeneous and heterogeneous fusion; C and m on their thresholds too."""
    rng = np.random.default_rng(7 + D)
    cfg = dict(C_th=0.4, m_th=0.05, m_crit=0.025, d1=2.0)
    Cs = [0.0, 0.2, 0.4, 0.7, 1.0]
    ms = [0.0, 0.01, 0.025, 0.04, 0.05, 0.08]
    seen = set()
    for _ in range(400):
        speed = rng.uniform(0.02, 0.3)
        v_h = rng.normal(size=D) * speed
        v_hat = v_h / np.linalg.norm(v_h)  # what the shell divides by its ‖v_h‖
        v_r_I = None if rng.random() < 0.15 else _rand_unit(rng, D)
        v_r_S = None if rng.random() < 0.15 else _rand_unit(rng, D)
        C = float(rng.choice(Cs)) if rng.random() < 0.3 else float(rng.uniform(0, 1))
        m = float(rng.choice(ms)) if rng.random() < 0.3 else float(rng.uniform(0, 0.08))
        alpha = float(rng.choice([1.0, 2.0, 4.0]))
        intent = intent_field(v_hat, v_r_I, C=C, C_th=0.4, d1=2.0) if v_r_I is not None else None
        singular = singularity_field(v_hat, v_r_S, m=m, m_th=0.05, m_crit=0.025, d1=2.0)
        fused = fuse(intent, singular, alpha=alpha) if intent is not None else singular
        lengths = field_lengths(
            tuple(v_hat.tolist()), None if v_r_I is None else tuple(v_r_I.tolist()),
            None if v_r_S is None else tuple(v_r_S.tolist()), C=C, m=m, alpha=alpha, **cfg)
        # the floats alone (what the decision step keeps until a field is read)
        assert lengths[2:] == ((None, None) if fused is None else (fused.mode, fused.d_h))
        # the samples built from them
        got = samples_of(lengths, d1=cfg["d1"], alpha=alpha)
        for g, want in zip(got, (intent, singular, fused)):
            _same_sample(g, want)
        seen.add((None if intent is None else intent.mode, None if singular is None else singular.mode,
                  None if fused is None else fused.source))
    # the draw reached every combination that exists
    assert {(i, s) for i, s, _ in seen} == {(i, s) for i in (None, P, A) for s in (None, P, A)}
    assert {f for *_, f in seen} == {None, "intent", "singularity", "hybrid"}


def test_dot_adds_as_numpys_dot_of_2_and_3_vectors():
    rng = np.random.default_rng(3)
    for D in (2, 3):
        for _ in range(2000):
            u, v = rng.normal(size=D) * 10.0 ** rng.integers(-6, 3), rng.normal(size=D)
            assert _dot(u.tolist(), v.tolist()) == float(u @ v)


def test_singularity_direction_of_any_dimension_is_the_unit_change():
    v = singularity_direction(0.05, 0.04, [0, 0, 0, 0], [1, 2, 2, 4])
    np.testing.assert_allclose(v, -np.array([1, 2, 2, 4]) / 5.0, rtol=1e-15)
    assert singularity_direction(0.04, 0.05, [0.2], [0.5]).tolist() == [1.0]


def test_unchecked_singularity_direction_equals_the_checked_one():
    rng = np.random.default_rng(5)
    for D in (2, 3):
        for _ in range(500):
            xp, xn = rng.normal(size=D) * 0.3, rng.normal(size=D) * 0.3
            if rng.random() < 0.1:
                xn = xp + 1e-11  # below eps: no direction
            mp, mn = rng.uniform(0, 0.1, size=2)
            if rng.random() < 0.1:
                mn = mp  # Δm = 0: no direction
            want = singularity_direction(mp, mn, xp, xn)
            got = _singularity_direction(float(mp), float(mn), tuple(xp.tolist()), tuple(xn.tolist()), 1e-9)
            if want is None:
                assert got is None
            else:
                assert np.array(got).tobytes() == want.tobytes()
