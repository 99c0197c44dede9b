"""Property tests (hypothesis) on the math API the sessions drive: the hybrid field
(``iagf.field.fuse``), the guidance force, the human command from a device deflection, and the
blending of human and robot actions. Each property is the paper's statement or a closed form;
bad arguments must raise the library's own errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from iagf.blending import beta_from_confidence, blend, robot_action
from iagf.command import HumanCommand
from iagf.errors import CommandRefused, IAGFError
from iagf.field import FieldMode, FieldSample, fuse, guidance_force, intent_field, singularity_field

P, A = FieldMode.PASSIVE, FieldMode.ACTIVE
angle = st.floats(-math.pi, math.pi)
unit2 = angle.map(lambda t: np.array([math.cos(t), math.sin(t)]))
vec2 = st.lists(st.floats(-5, 5, allow_nan=False), min_size=2, max_size=2).map(np.array)
alpha = st.floats(0.1, 16)
mode = st.sampled_from([P, A])


@st.composite
def samples(draw, m=None):
    """A field sample straight from Eq. 2: mode, 0 <= d2 <= d1, unit v_h and v_r."""
    d1 = draw(st.floats(0.0, 5.0))
    d2 = draw(st.floats(0.0, 1.0)) * d1
    vh, vr, md = draw(unit2), draw(unit2), m or draw(mode)
    return FieldSample(mode=md, d1=d1, d2=d2, d_h=d1 + md.sign * d2 * min(1.0, max(-1.0, float(vh @ vr))),
                       v_r=vr, v_h=vh, source="intent")


SETTINGS = settings(max_examples=150, deadline=None)


# --- fuse ---------------------------------------------------------------------------------------

@SETTINGS
@given(i=samples(), a=alpha)
def test_fuse_without_a_singularity_field_is_the_intent_field(i, a):
    assert fuse(i, None, alpha=a) is i


@SETTINGS
@given(md=mode, data=st.data(), a=alpha)
def test_fuse_of_a_homogeneous_pair_is_the_alpha_norm(md, data, a):
    i, s = data.draw(samples(md)), data.draw(samples(md))
    h = fuse(i, s, alpha=a)
    expected = (i.d_h**a + s.d_h**a) ** (1 / a)
    assert h.mode is md and h.source == "hybrid" and h.alpha == a
    assert h.d_h == pytest.approx(expected, rel=1e-12, abs=1e-12)
    lo, hi = max(i.d_h, s.d_h), 2 ** (1 / a) * max(i.d_h, s.d_h)
    assert lo - 1e-12 <= h.d_h <= hi + 1e-9  # at least the stronger, at most 2^(1/α) of it
    lead = i if i.d2 >= s.d2 else s  # the stronger anisotropy gives d1, d2 and v_r
    assert (h.d1, h.d2) == (lead.d1, lead.d2) and np.array_equal(h.v_r, lead.v_r)
    # symmetric in its components (up to which one's v_h is kept; the same here)
    assert fuse(s, i, alpha=a).d_h == pytest.approx(h.d_h, rel=1e-12, abs=1e-12)
    assert math.isfinite(h.d_h)


@SETTINGS
@given(data=st.data(), a1=alpha, a2=alpha)
def test_fuse_weakens_toward_the_max_as_alpha_grows(data, a1, a2):
    i, s = data.draw(samples(P)), data.draw(samples(P))
    lo, hi = sorted((a1, a2))
    assert fuse(i, s, alpha=lo).d_h >= fuse(i, s, alpha=hi).d_h - 1e-9


@SETTINGS
@given(data=st.data(), a=alpha, active_first=st.booleans())
def test_fuse_of_a_heterogeneous_pair_keeps_the_stiffness_field(data, a, active_first):
    act, pas = data.draw(samples(A)), data.draw(samples(P))
    pair = (act, pas) if active_first else (pas, act)
    assert fuse(*pair, alpha=a) is act


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_fuse_refuses_a_bad_alpha(bad):
    i = intent_field([1, 0], [0, 1], C=0.5, C_th=0.4, d1=2)
    with pytest.raises(IAGFError, match="alpha"):
        fuse(i, i, alpha=bad)
    with pytest.raises(IAGFError, match="FieldSample"):
        fuse("intent", None, alpha=4)  # type: ignore[arg-type]


# --- guidance force -----------------------------------------------------------------------------

@SETTINGS
@given(s=samples(), K_p=st.floats(0, 500), K_d=st.floats(0, 100), x=vec2, x_d=vec2, xdot=vec2)
def test_guidance_force_closed_forms(s, K_p, K_d, x, x_d, xdot):
    f = guidance_force(s, K_p=K_p, K_d=K_d, x_d=x_d, x=x, x_dot=xdot)
    assert f.shape == (2,) and np.all(np.isfinite(f))
    if s.mode is P:  # damping: opposes the velocity, never does positive work, ignores x_d − x
        assert np.allclose(f, -K_d * s.d_h * xdot)
        assert f @ xdot <= 1e-9
        assert np.allclose(f, guidance_force(s, K_p=K_p, K_d=K_d, x_d=x, x=x_d, x_dot=xdot))
    else:  # stiffness: pulls toward x_d, ignores the velocity
        assert np.allclose(f, K_p * s.d_h * (x_d - x))
        assert f @ (x_d - x) >= -1e-9
        assert np.allclose(f, guidance_force(s, K_p=K_p, K_d=K_d, x_d=x_d, x=x, x_dot=-xdot))
    # linear in the gains
    f2 = guidance_force(s, K_p=2 * K_p, K_d=2 * K_d, x_d=x_d, x=x, x_dot=xdot)
    assert np.allclose(f2, 2 * f)


@SETTINGS
@given(vh=unit2, vr=unit2, C=st.floats(0, 1), m=st.floats(0.0, 0.2), xdot=vec2, x=vec2, x_d=vec2)
def test_the_pipeline_fields_give_a_finite_force(vh, vr, C, m, xdot, x, x_d):
    i = intent_field(vh, vr, C=C, C_th=0.4, d1=2)
    s = singularity_field(vh, vr, m=m, m_th=0.05, m_crit=0.025, d1=2)
    h = fuse(i, s, alpha=4)
    f = guidance_force(h, K_p=80, K_d=10, x_d=x_d, x=x, x_dot=xdot)
    assert np.all(np.isfinite(f)) and h.d_h >= 0


@pytest.mark.parametrize("kw", [dict(K_p=-1.0), dict(K_d=math.nan), dict(x=[math.nan, 0]),
                                dict(x_dot=[0, math.inf]), dict(x_d=[0, 0, 0])])
def test_guidance_force_refuses_bad_arguments(kw):
    s = intent_field([1, 0], [0, 1], C=0.5, C_th=0.4, d1=2)
    args = dict(K_p=80.0, K_d=10.0, x_d=[0.0, 0.0], x=[0.0, 0.0], x_dot=[0.0, 0.0]) | kw
    with pytest.raises(IAGFError):
        guidance_force(s, **args)


# --- the human command --------------------------------------------------------------------------

comp = st.floats(-1, 1)


@SETTINGS
@given(dx=comp, dy=comp, max_speed=st.floats(1e-3, 2.0), grasp=st.booleans())
def test_from_deflection_scales_into_the_speed_cap_keeping_direction(dx, dy, max_speed, grasp):
    cmd = HumanCommand.from_deflection([dx, dy], grasp=grasp, max_speed=max_speed)
    d = np.array([dx, dy])
    n = float(np.hypot(dx, dy))
    assert cmd.grasp is grasp and cmd.v.shape == (2,) and not cmd.v.flags.writeable
    assert np.hypot(*cmd.v) <= max_speed * (1 + 1e-9)
    if n <= 1.0:
        assert np.allclose(cmd.v, d * max_speed)  # inside the unit disc: exactly scaled
    else:
        assert np.allclose(cmd.v, d / n * max_speed)  # a square stick's corner: onto the circle
    if n > 0:
        assert float(cmd.v @ d) >= 0 and abs(cmd.v[0] * dy - cmd.v[1] * dx) <= 1e-9


@SETTINGS
@given(bad=st.one_of(
    st.tuples(st.floats(1.0001, 1e6), comp), st.tuples(comp, st.floats(-1e6, -1.0001)),
    st.tuples(st.sampled_from([math.nan, math.inf, -math.inf]), comp)))
def test_from_deflection_refuses_out_of_range_and_non_finite(bad):
    with pytest.raises(CommandRefused):
        HumanCommand.from_deflection(list(bad), max_speed=0.25)


@pytest.mark.parametrize("bad", [[0.1], [0.1, 0.2, 0.3], "ab", [[0.1, 0.2]] * 2, None])
def test_from_deflection_refuses_wrong_shapes(bad):
    with pytest.raises(CommandRefused):
        HumanCommand.from_deflection(bad, max_speed=0.25)


# --- blending -----------------------------------------------------------------------------------

@SETTINGS
@given(a_h=vec2, a_r=vec2, beta=st.floats(0, 1))
def test_blend_lies_on_the_segment_from_human_to_robot(a_h, a_r, beta):
    a = blend(a_h, a_r, beta=beta)
    assert np.allclose(a, a_h + beta * (a_r - a_h))
    total = np.linalg.norm(a_r - a_h)
    assert np.linalg.norm(a - a_h) + np.linalg.norm(a_r - a) == pytest.approx(total, abs=1e-9)
    assert np.array_equal(blend(a_h, a_r, beta=0.0), a_h)
    assert np.allclose(blend(a_h, a_r, beta=1.0), a_r)


@SETTINGS
@given(c1=st.floats(0, 1), c2=st.floats(0, 1), beta_max=st.floats(0, 1), C0=st.floats(0, 0.99))
def test_beta_from_confidence_is_monotone_and_bounded(c1, c2, beta_max, C0):
    lo, hi = sorted((c1, c2))
    b_lo = beta_from_confidence(lo, beta_max=beta_max, C0=C0)
    b_hi = beta_from_confidence(hi, beta_max=beta_max, C0=C0)
    assert 0.0 <= b_lo <= b_hi + 1e-15 <= beta_max + 1e-12
    assert beta_from_confidence(1.0, beta_max=beta_max, C0=C0) == pytest.approx(beta_max)
    assert beta_from_confidence(min(lo, C0), beta_max=beta_max, C0=C0) == 0.0


@SETTINGS
@given(w=st.lists(st.floats(0.01, 1), min_size=3, max_size=3),
       acts=st.lists(vec2, min_size=3, max_size=3), g=st.integers(0, 2))
def test_robot_action_is_a_convex_combination(w, acts, g):
    p = np.asarray(w) / np.sum(w)
    a = np.stack(acts)
    r = robot_action(p, a)
    assert np.all(r >= a.min(axis=0) - 1e-9) and np.all(r <= a.max(axis=0) + 1e-9)
    one_hot = np.eye(3)[g]
    assert np.allclose(robot_action(one_hot, a), a[g])


@pytest.mark.parametrize("call", [
    lambda: blend([0, 0], [1, 1], beta=1.5), lambda: blend([0, 0], [1, 1], beta=math.nan),
    lambda: blend([0, math.nan], [1, 1], beta=0.5), lambda: blend([0, 0], [1, 1, 1], beta=0.5),
    lambda: beta_from_confidence(-0.1), lambda: beta_from_confidence(0.5, C0=1.0),
    lambda: robot_action([0.5, 0.5], [[0, 0], [1, math.inf]]),
    lambda: robot_action([0.5, 0.6], [[0, 0], [1, 1]]),
])
def test_blending_refuses_bad_arguments(call):
    with pytest.raises(IAGFError):
        call()
