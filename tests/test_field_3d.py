"""The guidance field on 3-vectors: it reduces to the planar field for vectors in the
desk plane, and matches Eq. 2's closed form d(u) = d1 ∓ d2·uᵀv_r off the plane."""

from __future__ import annotations

import math

import numpy as np
import pytest

from iagf.errors import IAGFError
from iagf.field import (
    FieldMode,
    active_damping,
    field_outline,
    fuse,
    guidance_force,
    intent_field,
    radial_length,
    singularity_direction,
    singularity_field,
    sphere_grid,
)

P, A = FieldMode.PASSIVE, FieldMode.ACTIVE
RNG = np.random.default_rng(19)


def planar(phi: float) -> np.ndarray:
    return np.array([math.cos(phi), math.sin(phi)])


def lift(v) -> np.ndarray:
    """A plane vector as the 3-D vector in the desk plane (z = 0)."""
    v = np.asarray(v, dtype=float)
    return np.concatenate([v, np.zeros(v.shape[:-1] + (1,))], axis=-1)


def random_unit3() -> np.ndarray:
    v = RNG.normal(size=3)
    return v / np.linalg.norm(v)


def random_rotation() -> np.ndarray:
    q, r = np.linalg.qr(RNG.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


# --- reduction to the plane ---------------------------------------------------------------------

@pytest.mark.parametrize("mode", [P, A])
def test_radial_length_of_in_plane_vectors_equals_the_planar_closed_form(mode):
    for _ in range(200):
        a, b = RNG.uniform(-math.pi, math.pi, 2)
        d1 = RNG.uniform(0.5, 3.0)
        d2 = RNG.uniform(0.0, d1)
        d3 = radial_length(lift(planar(a)), lift(planar(b)), d1=d1, d2=d2, mode=mode)
        d_2 = radial_length(planar(a), planar(b), d1=d1, d2=d2, mode=mode)
        closed = d1 + mode.sign * d2 * math.cos(a - b)
        assert d3 == pytest.approx(d_2, abs=1e-12) and d3 == pytest.approx(closed, abs=1e-12)


def test_intent_singularity_fuse_and_force_of_in_plane_vectors_equal_the_planar_ones():
    for _ in range(100):
        vh, vi, vs = (planar(p) for p in RNG.uniform(-math.pi, math.pi, 3))
        C = float(RNG.uniform(0, 1))
        m = float(RNG.uniform(0.0, 0.06))
        kw_s = dict(m=m, m_th=0.05, m_crit=0.025, d1=2.0)
        i2 = intent_field(vh, vi, C=C, C_th=0.4, d1=2.0)
        i3 = intent_field(lift(vh), lift(vi), C=C, C_th=0.4, d1=2.0)
        s2 = singularity_field(vh, vs, **kw_s)
        s3 = singularity_field(lift(vh), lift(vs), **kw_s)
        assert (i3.mode, i3.d2) == (i2.mode, i2.d2) and i3.d_h == pytest.approx(i2.d_h, abs=1e-12)
        assert (s2 is None) == (s3 is None)
        f2, f3 = fuse(i2, s2, alpha=4.0), fuse(i3, s3, alpha=4.0)
        assert f3.mode is f2.mode and f3.source == f2.source
        assert f3.d_h == pytest.approx(f2.d_h, abs=1e-12)
        x, x_d, x_dot, xd_dot = (RNG.normal(scale=0.1, size=2) for _ in range(4))
        D_a = active_damping(80.0 * f2.d_h, K=150.0, M=1.5, zeta=1.0) if f2.mode is A else 0.0
        g2 = guidance_force(f2, K_p=80, K_d=10, x_d=x_d, x=x, x_dot=x_dot, xd_dot=xd_dot, D_a=D_a)
        g3 = guidance_force(f3, K_p=80, K_d=10, x_d=lift(x_d), x=lift(x), x_dot=lift(x_dot),
                            xd_dot=lift(xd_dot), D_a=D_a)
        np.testing.assert_allclose(g3, lift(g2), atol=1e-12)


@pytest.mark.parametrize("mode", [P, A])
@pytest.mark.parametrize("n", [16, 64])
def test_the_3d_outlines_equator_is_the_planar_outline(mode, n):
    u, _ = sphere_grid(n_lat=7, n_lon=n)
    equator = slice(1 + 3 * n, 1 + 4 * n)  # the middle of 7 rings
    np.testing.assert_allclose(u[equator, 2], 0.0, atol=1e-15)
    v_r = planar(0.7)
    ring = field_outline(lift(v_r), d1=2.0, d2=1.3, mode=mode, directions=u)[equator]
    np.testing.assert_allclose(ring, lift(field_outline(v_r, d1=2.0, d2=1.3, mode=mode, n=n)), atol=1e-12)


def test_the_fused_3d_outlines_equator_is_the_fused_planar_outline():
    vh, vi, vs = planar(0.3), planar(1.1), planar(-2.0)
    i2 = intent_field(vh, vi, C=0.2, C_th=0.4, d1=2.0)
    s2 = singularity_field(vh, vs, m=0.04, m_th=0.05, m_crit=0.025, d1=2.0)
    i3 = intent_field(lift(vh), lift(vi), C=0.2, C_th=0.4, d1=2.0)
    s3 = singularity_field(lift(vh), lift(vs), m=0.04, m_th=0.05, m_crit=0.025, d1=2.0)
    h2, h3 = fuse(i2, s2, alpha=4.0), fuse(i3, s3, alpha=4.0)
    assert h2.source == h3.source == "hybrid"  # both passive: the homogeneous fusion
    u, _ = sphere_grid(n_lat=5, n_lon=32)
    ring = h3.outline(directions=u)[1 + 2 * 32: 1 + 3 * 32]
    np.testing.assert_allclose(ring, lift(h2.outline(32)), atol=1e-12)


# --- 3-D closed forms ---------------------------------------------------------------------------

@pytest.mark.parametrize("mode", [P, A])
def test_an_upward_field_is_d1_pm_d2_cos_theta_about_the_vertical(mode):
    d1, d2 = 2.0, 1.5
    u, _ = sphere_grid(n_lat=11, n_lon=24)
    pts = field_outline([0.0, 0.0, 1.0], d1=d1, d2=d2, mode=mode, directions=u)
    r = np.linalg.norm(pts, axis=1)
    np.testing.assert_allclose(r, d1 + mode.sign * d2 * u[:, 2], atol=1e-12)  # cos θ = u_z
    assert r[0] == pytest.approx(d1 + mode.sign * d2) and r[-1] == pytest.approx(d1 - mode.sign * d2)
    # symmetric about the vertical: every ring has one radius
    rings = r[1:-1].reshape(11, 24)
    np.testing.assert_allclose(rings, rings[:, :1].repeat(24, axis=1), atol=1e-12)


@pytest.mark.parametrize("mode", [P, A])
def test_the_default_3d_surface_obeys_eq2_and_is_rotation_invariant(mode):
    v_r = random_unit3()
    pts = field_outline(v_r, d1=2.0, d2=0.8, mode=mode, n=300)
    assert pts.shape == (300, 3)
    r = np.linalg.norm(pts, axis=1)
    u = pts / r[:, None]
    np.testing.assert_allclose(r, 2.0 + mode.sign * 0.8 * (u @ v_r), atol=1e-12)
    R = random_rotation()
    for _ in range(50):
        a, b = random_unit3(), random_unit3()
        assert radial_length(R @ a, R @ b, d1=2.0, d2=0.8, mode=mode) == pytest.approx(
            radial_length(a, b, d1=2.0, d2=0.8, mode=mode), abs=1e-12)


def test_singularity_direction_and_forces_in_3d():
    # a vertical move that raised m points along the move; one that lowered it, against it
    np.testing.assert_allclose(singularity_direction(0.04, 0.05, [0.5, 0, 0.2], [0.5, 0, 0.25]), [0, 0, 1])
    np.testing.assert_allclose(singularity_direction(0.05, 0.04, [0.5, 0, 0.2], [0.5, 0, 0.25]), [0, 0, -1])
    up = np.array([0.0, 0.0, 1.0])
    v_h = np.array([0.0, 0.6, 0.8])
    s = singularity_field(v_h, up, m=0.02, m_th=0.05, m_crit=0.025, d1=2.0)  # active below m_crit
    d2 = 2.0 * (0.025 - 0.02) / 0.025
    assert s.mode is A and s.d_h == pytest.approx(2.0 + d2 * 0.8)
    x, x_d, x_dot, xd_dot = np.zeros(3), np.array([0, 0.01, 0.02]), np.array([0, 0.1, 0.1]), np.array([0, 0.1, 0.2])
    D_a = active_damping(80.0 * s.d_h, K=150.0, M=1.5, zeta=1.0)
    f = guidance_force(s, K_p=80, K_d=10, x_d=x_d, x=x, x_dot=x_dot, xd_dot=xd_dot, D_a=D_a)
    np.testing.assert_allclose(f, 80 * s.d_h * x_d + D_a * (xd_dot - x_dot), atol=1e-12)
    p = intent_field(v_h, up, C=0.1, C_th=0.4, d1=2.0)  # passive: damps the 3-D velocity
    np.testing.assert_allclose(guidance_force(p, K_p=80, K_d=10, x_d=x_d, x=x, x_dot=x_dot),
                               -10 * p.d_h * x_dot, atol=1e-12)


def test_sphere_grid_is_a_closed_outward_mesh_of_unit_directions():
    u, faces = sphere_grid(n_lat=6, n_lon=20)
    assert u.shape == (2 + 6 * 20, 3) and not u.flags.writeable
    np.testing.assert_allclose(np.linalg.norm(u, axis=1), 1.0, atol=1e-12)
    a, b, c = u[faces[:, 0]], u[faces[:, 1]], u[faces[:, 2]]
    normal = np.cross(b - a, c - a)
    assert np.all(np.einsum("ij,ij->i", normal, a + b + c) > 0)  # counter-clockwise from outside
    # closed: every edge is shared by exactly two faces, in opposite directions
    edges = {}
    for f in faces.tolist():
        for e in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0])):
            edges[e] = edges.get(e, 0) + 1
    assert all(edges.get((j, i)) == 1 for (i, j) in edges) and set(edges.values()) == {1}


@pytest.mark.parametrize("call, message", [
    (lambda: field_outline([0, 0, 1], d1=2, d2=1, mode=A, directions=[[1.0, 0.0]]), "shape"),
    (lambda: field_outline([0, 0, 1], d1=2, d2=1, mode=A, directions=[[1.0, 1.0, 0.0]]), "unit"),
    (lambda: field_outline([0, 0, 1], d1=2, d2=1, mode=A, directions=[[math.nan, 0, 0]]), "finite"),
    (lambda: radial_length([1, 0], [0, 0, 1], d1=2, d2=1, mode=A), "v_r"),
    (lambda: fuse(intent_field([1, 0], [1, 0], C=0.1, C_th=0.4, d1=2.0),
                  singularity_field([1, 0, 0], [1, 0, 0], m=0.04, m_th=0.05, m_crit=0.025, d1=2.0),
                  alpha=4.0), "dimension"),
    (lambda: sphere_grid(n_lat=0), "n_lat"),
])
def test_mixed_dimensions_and_bad_directions_are_refused_by_name(call, message):
    with pytest.raises(IAGFError, match=message):
        call()


def test_the_standing_field_of_a_released_stick_in_3d():
    from iagf.config import IAGFConfig
    from iagf.field_shape import standing_fields

    cfg = IAGFConfig()
    up = np.array([0.0, 0.0, 1.0])
    f = standing_fields(v_r_I=up, C=0.9, m=0.04, v_r_S=np.array([0.0, 1.0, 0.0]), config=cfg)
    assert f["IntGF"].mode is A and f["SinGF"].mode is P
    assert f["fused"].mode is A and f["fused"].source == "intent-standing"  # stiffness kept
    pts = f["fused"].outline(200)
    assert pts.shape == (200, 3)
    r = np.linalg.norm(pts, axis=1)
    np.testing.assert_allclose(r, cfg.d1 + f["IntGF"].d2 * (pts / r[:, None]) @ up, atol=1e-12)
    planar = standing_fields(v_r_I=[1.0, 0.0], C=0.9, m=0.04, v_r_S=[0.0, 1.0], config=cfg)
    lifted = standing_fields(v_r_I=[1.0, 0.0, 0.0], C=0.9, m=0.04, v_r_S=[0.0, 1.0, 0.0], config=cfg)
    for k in ("IntGF", "SinGF", "fused"):
        assert lifted[k].mode is planar[k].mode and lifted[k].d_h == pytest.approx(planar[k].d_h, abs=1e-12)
