"""The Impedance-Driven Anisotropic Guidance Field (paper, Sec. "Methodology").

Unified representation, Eq. 2::

    d(φ) = d1 ∓ d2 · u(φ)ᵀ v_r          (− : passive / damping field, + : active / stiffness field)

with d1 ≥ d2 ≥ 0 dimensionless radial lengths, v_r the robot's intended direction (unit) and
u(φ) a unit direction; the paper defines it in 2-D and notes it extends to higher dimensions,
so every function here takes unit vectors of dimension 2 or 3. Substituting the human's input
direction v_h for u gives the radial length d_h that scales the guidance force:

    passive:  f_c = K_d · d_h · (ẋ_d − ẋ)  with ẋ_d := 0          [N]
    active:   f_c = K_p · d_h · (x_d − x)  [+ D_a · (ẋ_d − ẋ)]       [N]

where D_a (:func:`active_damping`, beyond the paper and optional) is the damping that keeps the
impedance critically damped once the field adds the stiffness K_p·d_h.

IntGF (Sec. "Intent-aware Guidance Field"): d_h,I = d1 + sign(C − C_th)·d2·v_hᵀv_r,I with d2(C)
piecewise linear. SinGF (Sec. "Singularity-aware Guidance Field"): off above m_th, passive
between m_crit and m_th, active at or below m_crit, with d2(m). Hybrid (Sec. "Hybrid Guidance
Field"): homogeneous pairs fuse as d_h = (d_h,I^α + d_h,S^α)^(1/α); heterogeneous pairs keep
the stiffness (active) field.
"""

from __future__ import annotations

import enum
import functools
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from iagf.control import as_vector
from iagf.errors import IAGFError

UNIT_TOL = 1e-6
"""Largest accepted deviation |‖u‖ − 1| of a vector documented as a unit vector."""


class FieldMode(enum.Enum):
    """Operating mode of a guidance field; ``sign`` is the sign in Eq. 2."""

    PASSIVE = "passive"  # damping field, d = d1 − d2·uᵀv_r
    ACTIVE = "active"  # stiffness field, d = d1 + d2·uᵀv_r

    @property
    def sign(self) -> int:
        return -1 if self is FieldMode.PASSIVE else 1


class FieldSource(enum.StrEnum):
    """Which guidance field a :class:`FieldSample` is: IntGF, SinGF, or their fusion (paper, Sec. "Hybrid Guidance Field")."""

    INTENT = "intent"  # IntGF, along the robot's intended direction v_r,I
    SINGULARITY = "singularity"  # SinGF, along v_r,S = sign(Δm)·Δx
    HYBRID = "hybrid"  # the fused field, d_h = (d_h,I^α + d_h,S^α)^(1/α) or stiffness-prioritised


# ---------------------------------------------------------------------------------------------
# validation helpers


def _finite_scalar(name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise IAGFError(f"{name} must be a real number, got {value!r}") from exc
    if not math.isfinite(v):
        raise IAGFError(f"{name} must be finite, got {value!r}")
    return v


def _unit(name: str, value: ArrayLike, dim: int | None = None) -> NDArray[np.float64]:
    v, n = _near_unit(name, value, dim)
    return v / n


def _near_unit(name: str, value: ArrayLike, dim: int | None = None) -> tuple[NDArray[np.float64], float]:
    """(``value`` as a vector of dimension 2 or 3 (``dim`` if given) of norm 1 ± UNIT_TOL, its
    norm): not yet divided by it (:func:`_unit` divides it)."""
    v = as_vector(name, value, dim)
    if v.shape[0] not in (2, 3):
        raise IAGFError(f"{name} must have dimension 2 or 3, got {v.shape[0]}")
    n = math.sqrt(float(v @ v))  # = np.linalg.norm(v) for a real vector, without its call overhead
    if n == 0.0:
        raise IAGFError(f"{name} must be a unit vector, got the zero vector")
    if abs(n - 1.0) > UNIT_TOL:
        raise IAGFError(f"{name} must be a unit vector (‖{name}‖ = 1), got norm {n:.6g}")
    return v, n


def _lengths(d1: float, d2: float) -> tuple[float, float]:
    d1 = _finite_scalar("d1", d1)
    d2 = _finite_scalar("d2", d2)
    if d1 < 0:
        raise IAGFError(f"d1 must be >= 0, got {d1}")
    if d2 < 0:
        raise IAGFError(f"d2 must be >= 0, got {d2}")
    if d2 > d1:
        raise IAGFError(f"d2 must not exceed d1 (0 <= d2 <= d1 = {d1}), got d2 = {d2}")
    return d1, d2


def _mode(mode: FieldMode) -> FieldMode:
    if not isinstance(mode, FieldMode):
        raise IAGFError(f"mode must be FieldMode.PASSIVE or FieldMode.ACTIVE, got {mode!r}")
    return mode


# ---------------------------------------------------------------------------------------------
# Eq. 2


def _dot(u, v) -> float:
    """uᵀv of two non-empty float sequences of the same length, summed in index order: the same
    floats as numpy's ``u @ v`` of 2- and 3-vectors (tests/test_field.py holds them equal)."""
    s = u[0] * v[0]
    for i in range(1, len(u)):
        s += u[i] * v[i]
    return s


def _cos(u: NDArray[np.float64], v: NDArray[np.float64]) -> float:
    """uᵀv of two unit vectors, clipped to [−1, 1]: rounding can put it a few ulps outside, and
    Eq. 2 then gives d1 − d2·uᵀv < 0 for d1 = d2, where the power mean of :func:`fuse` is not real.
    Invariant: 0 <= d1 − d2 <= d <= d1 + d2."""
    return min(1.0, max(-1.0, float(u @ v)))


def radial_length(u: ArrayLike, v_r: ArrayLike, *, d1: float, d2: float, mode: FieldMode) -> float:
    """Eq. 2: d = d1 ∓ d2·uᵀv_r for unit vectors ``u`` and ``v_r`` of dimension 2 or 3.

    Passive mode takes the minus sign (shortest radius d1 − d2 along v_r), active mode the plus
    sign (longest radius d1 + d2 along v_r). Dimensionless.
    """
    mode = _mode(mode)
    d1, d2 = _lengths(d1, d2)
    u_ = _unit("u", u)
    v = _unit("v_r", v_r, u_.shape[0])
    return d1 + mode.sign * d2 * _cos(u_, v)


@functools.lru_cache(maxsize=32)
def _directions(dim: int, n: int) -> NDArray[np.float64]:
    """n unit directions: φ_k ∈ (−π, π] in 2-D, a Fibonacci lattice on the sphere in 3-D.

    Cached per (dim, n) — the overlay asks for the same set at every publish — and returned
    read-only, so no caller can alter the shared array.
    """
    if dim == 2:
        phi = -math.pi + 2.0 * math.pi * (np.arange(n) + 1) / n
        u = np.stack([np.cos(phi), np.sin(phi)], axis=1)
    else:
        k = np.arange(n) + 0.5
        z = 1.0 - 2.0 * k / n
        r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
        theta = math.pi * (3.0 - math.sqrt(5.0)) * k
        u = np.stack([r * np.cos(theta), r * np.sin(theta), z], axis=1)
    u.flags.writeable = False
    return u


def sphere_grid(n_lat: int = 9, n_lon: int = 48) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """A latitude–longitude grid of unit directions on the sphere and its triangles.

    Returns (u, faces): u (2 + n_lat·n_lon, 3) — the north pole (0, 0, 1) first, then ``n_lat``
    rings at polar angles θ_i = π(i + 1)/(n_lat + 1) from north to south, each with ``n_lon``
    directions at the 2-D outline's azimuths φ_j = −π + 2π(j + 1)/n_lon, then the south pole;
    faces (F, 3) int indices into u, counter-clockwise seen from outside. For odd ``n_lat`` the
    middle ring is the equator, so a 3-D outline over this grid (``field_outline(...,
    directions=u)``) holds the 2-D outline of an in-plane v_r on it exactly. Cached; read-only.
    """
    for name, v, lo in (("n_lat", n_lat, 1), ("n_lon", n_lon, 3)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            raise IAGFError(f"{name} must be an integer >= {lo}, got {v!r}")
    return _sphere_grid(int(n_lat), int(n_lon))


@functools.lru_cache(maxsize=8)
def _sphere_grid(n_lat: int, n_lon: int) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    theta = math.pi * (np.arange(n_lat) + 1) / (n_lat + 1)
    phi = -math.pi + 2.0 * math.pi * (np.arange(n_lon) + 1) / n_lon
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    ring = np.stack([st * np.cos(phi), st * np.sin(phi), np.broadcast_to(ct, (n_lat, n_lon))], axis=2)
    u = np.concatenate([[[0.0, 0.0, 1.0]], ring.reshape(-1, 3), [[0.0, 0.0, -1.0]]])
    south = 1 + n_lat * n_lon
    faces = []
    for j in range(n_lon):
        k = (j + 1) % n_lon
        faces.append((0, 1 + j, 1 + k))
        for i in range(n_lat - 1):
            a, b = 1 + i * n_lon + j, 1 + i * n_lon + k
            c, d = a + n_lon, b + n_lon
            faces.append((a, c, d))
            faces.append((a, d, b))
        base = 1 + (n_lat - 1) * n_lon
        faces.append((base + j, south, base + k))
    f = np.array(faces, dtype=np.int64)
    u.flags.writeable = False
    f.flags.writeable = False
    return u, f


def unit_directions(directions: ArrayLike, dim: int) -> NDArray[np.float64]:
    """``directions`` validated as a (k, dim) array of unit vectors (k ≥ 1), else
    :class:`IAGFError` naming what is wrong. Returned as given (not renormalised)."""
    try:
        u = np.asarray(directions, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise IAGFError(f"directions must be a (k, {dim}) array of unit vectors, got {directions!r}") from exc
    if u.ndim != 2 or u.shape[0] < 1 or u.shape[1] != dim:
        raise IAGFError(f"directions must have shape (k, {dim}) (the field's dimension), got {u.shape}")
    if not np.all(np.isfinite(u)):
        raise IAGFError("directions must be finite")
    norms = np.sqrt(np.einsum("ij,ij->i", u, u))
    if np.any(np.abs(norms - 1.0) > UNIT_TOL):
        k = int(np.argmax(np.abs(norms - 1.0)))
        raise IAGFError(f"directions must be unit vectors, row {k} has norm {norms[k]:.6g}")
    return u


def _outline_directions(dim: int, n: int, directions: ArrayLike | None) -> NDArray[np.float64]:
    if directions is not None:
        return unit_directions(directions, dim)
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 3:
        raise IAGFError(f"n must be an integer >= 3, got {n!r}")
    return _directions(dim, int(n))


def field_outline(
    v_r: ArrayLike, *, d1: float, d2: float, mode: FieldMode, n: int = 64,
    directions: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Points d(φ)·u(φ) of the field, shape (n, dim), for drawing the overlay.

    2-D: the closed curve sampled at φ_k = −π + 2π(k+1)/n, k = 0…n−1 (the last point is φ = π;
    join it to the first to close the curve). 3-D: n samples of the surface on a Fibonacci
    lattice of directions. ``directions`` (k, dim) unit vectors, if given, replace the default
    set (e.g. a latitude–longitude grid a renderer triangulates; ``n`` is then ignored): the
    result is (k, dim). Lengths are in the field's dimensionless units; scale for display.
    """
    mode = _mode(mode)
    d1, d2 = _lengths(d1, d2)
    v = _unit("v_r", v_r)
    u = _outline_directions(v.shape[0], n, directions)
    d = d1 + mode.sign * d2 * np.clip(u @ v, -1.0, 1.0)
    return d[:, None] * u


# ---------------------------------------------------------------------------------------------
# What a field says along the human's direction


@dataclass(frozen=True, eq=False)
class FieldSample:
    """A guidance field evaluated along the human's input direction v_h.

    Attributes:
        mode: PASSIVE (damping) or ACTIVE (stiffness).
        d1, d2: the field's radial-length parameters (dimensionless, 0 <= d2 <= d1).
        d_h: radial length along v_h — what scales the guidance force.
        v_r: the robot's intended direction (unit).
        v_h: the human's input direction (unit).
        source: which field this is (:class:`FieldSource`).
        components: for a homogeneous hybrid, the two fused fields; else empty.
        alpha: the fusion exponent of a hybrid (None otherwise).
    """

    mode: FieldMode
    d1: float
    d2: float
    d_h: float
    v_r: NDArray[np.float64]
    v_h: NDArray[np.float64]
    source: FieldSource = FieldSource.INTENT
    components: tuple["FieldSample", ...] = field(default=())
    alpha: float | None = None

    def radius(self, u: ArrayLike) -> float:
        """Radial length of this field along unit direction ``u`` (hybrids fuse their parts)."""
        if self.components:
            a = float(self.alpha)  # type: ignore[arg-type]
            return sum(c.radius(u) ** a for c in self.components) ** (1.0 / a)
        return radial_length(u, self.v_r, d1=self.d1, d2=self.d2, mode=self.mode)

    def outline(self, n: int = 64, *, directions: ArrayLike | None = None) -> NDArray[np.float64]:
        """The field's outline (see :func:`field_outline`, ``directions`` as there); hybrids are
        fused pointwise."""
        if not self.components:
            return field_outline(self.v_r, d1=self.d1, d2=self.d2, mode=self.mode, n=n,
                                 directions=directions)
        u = _outline_directions(self.v_r.shape[0], n, directions)
        a = float(self.alpha)  # type: ignore[arg-type]
        d = np.zeros(u.shape[0])
        for c in self.components:
            d += (c.d1 + c.mode.sign * c.d2 * np.clip(u @ c.v_r, -1.0, 1.0)) ** a
        return (d ** (1.0 / a))[:, None] * u

    def as_dict(self) -> dict:
        """JSON-friendly view (mode name, lengths, directions as lists)."""
        return {
            "mode": self.mode.value,
            "source": self.source,
            "d1": self.d1,
            "d2": self.d2,
            "d_h": self.d_h,
            "v_r": self.v_r.tolist(),
            "v_h": self.v_h.tolist(),
        }


#: One field of :func:`field_lengths`: (mode, d2, d_h, v_h, v_r), the unit directions as the
#: field's :class:`FieldSample` holds them (float tuples).
FieldLengths = tuple[FieldMode, float, float, tuple[float, ...], tuple[float, ...]]


def _lengths_along(v_h: tuple[float, ...], v_r: tuple[float, ...], d1: float, d2: float,
                   mode: FieldMode) -> FieldLengths:
    """One field's floats along v_h (Eq. 2), for :func:`_sample` (after its checks) and
    :func:`field_lengths`: v_h and v_r (unit float tuples) each divided by its norm again, as
    :func:`_unit` does, and d_h = d1 ∓ d2·v_hᵀv_r with the cosine clipped (:func:`_cos`)."""
    nh = math.sqrt(_dot(v_h, v_h))
    nr = math.sqrt(_dot(v_r, v_r))
    uh = tuple([c / nh for c in v_h])
    ur = tuple([c / nr for c in v_r])
    return mode, d2, d1 + mode.sign * d2 * min(1.0, max(-1.0, _dot(uh, ur))), uh, ur


def _sample_of(f: FieldLengths, d1: float, source: FieldSource) -> FieldSample:
    """The :class:`FieldSample` of one field's floats (its directions read-only)."""
    mode, d2, d_h, uh, ur = f
    vh, vr = np.array(uh), np.array(ur)
    vh.setflags(write=False)
    vr.setflags(write=False)
    return FieldSample(mode=mode, d1=d1, d2=d2, d_h=d_h, v_r=vr, v_h=vh, source=source)


def _sample(
    v_h: ArrayLike, v_r: ArrayLike, *, d1: float, d2: float, mode: FieldMode, source: FieldSource
) -> FieldSample:
    vh, _ = _near_unit("v_h", v_h)
    vr, _ = _near_unit("v_r", v_r, vh.shape[0])
    d1, d2 = _lengths(d1, d2)
    return _sample_of(_lengths_along(tuple(vh.tolist()), tuple(vr.tolist()), d1, d2, mode), d1, source)


# ---------------------------------------------------------------------------------------------
# IntGF


def _confidence_args(C: float, C_th: float, d1: float) -> tuple[float, float, float]:
    C = _finite_scalar("C", C)
    C_th = _finite_scalar("C_th", C_th)
    d1 = _finite_scalar("d1", d1)
    if not 0.0 <= C <= 1.0:
        raise IAGFError(f"C must lie in [0, 1], got {C}")
    if not 0.0 < C_th < 1.0:
        raise IAGFError(f"C_th must lie in (0, 1), got {C_th}")
    if d1 < 0:
        raise IAGFError(f"d1 must be >= 0, got {d1}")
    return C, C_th, d1


def intent_d2(C: float, *, C_th: float, d1: float) -> float:
    """IntGF's d2(C) (paper, Sec. "Intent-aware Guidance Field")::

        d2 = d1·C / C_th                          for C < C_th
        d2 = d1·C/(1 − C_th) − d1·C_th/(1 − C_th)  for C_th <= C <= 1

    Rises from 0 to d1 in each mode: the anisotropy grows with confidence in both modes.
    """
    C, C_th, d1 = _confidence_args(C, C_th, d1)
    return _intent_d2(C, C_th, d1)


def _intent_d2(C: float, C_th: float, d1: float) -> float:
    """:func:`intent_d2` on checked floats."""
    if C < C_th:
        d2 = d1 * C / C_th
    else:
        d2 = d1 * (C - C_th) / (1.0 - C_th)
    return min(max(d2, 0.0), d1)  # guard rounding at the ends


def intent_mode(C: float, *, C_th: float) -> FieldMode:
    """sign(C − C_th): PASSIVE (IntGF-D) below C_th, ACTIVE (IntGF-S) from C_th on.

    At C = C_th the paper's sign is 0 and its d2 is 0 as well, so d_h = d1 whichever mode is
    reported; we report ACTIVE there, the mode of the d2 branch that contains C_th.
    """
    C, C_th, _ = _confidence_args(C, C_th, 0.0)
    return _intent_mode(C, C_th)


def _intent_mode(C: float, C_th: float) -> FieldMode:
    """:func:`intent_mode` on checked floats."""
    return FieldMode.PASSIVE if C < C_th else FieldMode.ACTIVE


def intent_field(v_h: ArrayLike, v_r_I: ArrayLike, *, C: float, C_th: float, d1: float) -> FieldSample:
    """IntGF: d_h,I = d1 + sign(C − C_th)·d2(C)·v_hᵀv_r,I for unit v_h, v_r,I (dim 2 or 3)."""
    d2 = intent_d2(C, C_th=C_th, d1=d1)
    mode = intent_mode(C, C_th=C_th)
    return _sample(v_h, v_r_I, d1=d1, d2=d2, mode=mode, source=FieldSource.INTENT)


# ---------------------------------------------------------------------------------------------
# SinGF


def _manip_args(m: float, m_th: float, m_crit: float, d1: float) -> tuple[float, float, float, float]:
    m = _finite_scalar("m", m)
    m_th = _finite_scalar("m_th", m_th)
    m_crit = _finite_scalar("m_crit", m_crit)
    d1 = _finite_scalar("d1", d1)
    if m < 0:
        raise IAGFError(f"m (manipulability) must be >= 0, got {m}")
    if not 0.0 < m_crit < m_th:
        raise IAGFError(f"thresholds need 0 < m_crit < m_th, got m_crit={m_crit}, m_th={m_th}")
    if d1 < 0:
        raise IAGFError(f"d1 must be >= 0, got {d1}")
    return m, m_th, m_crit, d1


def singularity_d2(m: float, *, m_th: float, m_crit: float, d1: float) -> float:
    """SinGF's d2(m) (paper, Sec. "Singularity-aware Guidance Field")::

        d2 = 0                                  for m > m_th
        d2 = d1·(m_th − m)/(m_th − m_crit)      for m_crit <= m <= m_th
        d2 = d1·(m_crit − m)/m_crit             for m < m_crit

    Followed literally at the boundary: at m = m_crit this gives d2 = d1 while the mode is
    already ACTIVE (the paper's mode rule puts m <= m_crit in SinGF-S), and just below m_crit
    d2 restarts near 0 and grows to d1 as m → 0.
    """
    m, m_th, m_crit, d1 = _manip_args(m, m_th, m_crit, d1)
    return _singularity_d2(m, m_th, m_crit, d1)


def _singularity_d2(m: float, m_th: float, m_crit: float, d1: float) -> float:
    """:func:`singularity_d2` on checked floats."""
    if m > m_th:
        return 0.0
    if m >= m_crit:
        return d1 * (m_th - m) / (m_th - m_crit)
    return d1 * (m_crit - m) / m_crit


def singularity_mode(m: float, *, m_th: float, m_crit: float) -> FieldMode | None:
    """None above m_th, PASSIVE (SinGF-D) for m_crit < m <= m_th, ACTIVE (SinGF-S) at or below."""
    m, m_th, m_crit, _ = _manip_args(m, m_th, m_crit, 0.0)
    return _singularity_mode(m, m_th, m_crit)


def _singularity_mode(m: float, m_th: float, m_crit: float) -> FieldMode | None:
    """:func:`singularity_mode` on checked floats."""
    if m > m_th:
        return None
    return FieldMode.PASSIVE if m > m_crit else FieldMode.ACTIVE


def singularity_field(
    v_h: ArrayLike,
    v_r_S: ArrayLike | None,
    *,
    m: float,
    m_th: float,
    m_crit: float,
    d1: float,
) -> FieldSample | None:
    """SinGF along v_h: None for m > m_th; d1 − d2·v_hᵀv_r,S (passive) for m_crit < m <= m_th;
    d1 + d2·v_hᵀv_r,S (active) for m <= m_crit, with d2 = :func:`singularity_d2`.

    ``v_r_S`` may be None when no singularity direction is defined (the end-effector did not
    move, see :func:`singularity_direction`); the field is then None as well.
    """
    mode = singularity_mode(m, m_th=m_th, m_crit=m_crit)
    d2 = singularity_d2(m, m_th=m_th, m_crit=m_crit, d1=d1)
    if mode is None:
        _unit("v_h", v_h)
        return None
    if v_r_S is None:
        _unit("v_h", v_h)
        return None
    return _sample(v_h, v_r_S, d1=d1, d2=d2, mode=mode, source=FieldSource.SINGULARITY)


def singularity_direction(
    m_prev: float, m_now: float, x_prev: ArrayLike, x_now: ArrayLike, *, eps: float = 1e-9
) -> NDArray[np.float64] | None:
    """v_r,S = sign(Δm)·Δx/‖Δx‖ with Δm = m_now − m_prev and Δx = x_now − x_prev [m].

    Points along the motion when it raised manipulability and against it when it lowered it.
    Returns None where the end-effector moved less than ``eps`` [m] or Δm = 0 (no direction is
    defined; use the manipulability gradient of :mod:`iagf.robot.kinematics` there).
    """
    m_prev = _finite_scalar("m_prev", m_prev)
    m_now = _finite_scalar("m_now", m_now)
    if m_prev < 0 or m_now < 0:
        raise IAGFError(f"manipulability must be >= 0, got m_prev={m_prev}, m_now={m_now}")
    xp = as_vector("x_prev", x_prev)
    xn = as_vector("x_now", x_now, xp.shape[0])
    v = _singularity_direction(m_prev, m_now, tuple(xp.tolist()), tuple(xn.tolist()), eps)
    return None if v is None else np.array(v)


def _singularity_direction(m_prev: float, m_now: float, x_prev: tuple[float, ...],
                           x_now: tuple[float, ...], eps: float) -> tuple[float, ...] | None:
    """:func:`singularity_direction` on checked floats (points as float tuples)."""
    dx = [b - a for a, b in zip(x_prev, x_now)]
    n = math.sqrt(_dot(dx, dx))
    dm = m_now - m_prev
    if n < eps or dm == 0.0:
        return None
    s = math.copysign(1.0, dm)
    return tuple([s * c / n for c in dx])


# ---------------------------------------------------------------------------------------------
# Hybrid


def fuse(intent: FieldSample, singular: FieldSample | None, *, alpha: float) -> FieldSample:
    """Hybrid guidance field (paper, Sec. "Hybrid Guidance Field").

    * ``singular`` None (SinGF inactive): the intent field itself.
    * Homogeneous pair (same mode): d_h = (d_h,I^α + d_h,S^α)^(1/α); the hybrid's d1, d2 and v_r
      are those of the component with the larger d2 (the stronger anisotropy), its outline is
      fused pointwise (see :meth:`FieldSample.outline`).
    * Heterogeneous pair: stiffness-prioritized — the ACTIVE field is returned unchanged and the
      damping field is suppressed.
    """
    if not isinstance(intent, FieldSample):
        raise IAGFError(f"intent must be a FieldSample, got {type(intent).__name__}")
    if singular is not None and not isinstance(singular, FieldSample):
        raise IAGFError(f"singular must be a FieldSample or None, got {type(singular).__name__}")
    a = _finite_scalar("alpha", alpha)
    if a <= 0:
        raise IAGFError(f"alpha must be > 0, got {a}")
    if singular is None:
        return intent
    if intent.v_h.shape != singular.v_h.shape:
        raise IAGFError(
            f"intent and singular fields must share a dimension, got {intent.v_h.shape[0]} "
            f"and {singular.v_h.shape[0]}"
        )
    if intent.mode is singular.mode and not (intent.d_h >= 0.0 and singular.d_h >= 0.0):
        # Eq. 2 with 0 <= d2 <= d1 never gives d < 0
        raise IAGFError(f"fuse needs radial lengths d_h >= 0 (Eq. 2 with 0 <= d2 <= d1), got "
                        f"intent d_h={intent.d_h!r}, singular d_h={singular.d_h!r}")
    return _fuse(intent, singular, a)


def _fuse(intent: FieldSample, singular: FieldSample | None, a: float) -> FieldSample:
    """:func:`fuse` on checked fields and exponent."""
    if singular is None:
        return intent
    if intent.mode is not singular.mode:
        return intent if intent.mode is FieldMode.ACTIVE else singular
    d_h = (intent.d_h**a + singular.d_h**a) ** (1.0 / a)
    lead = intent if intent.d2 >= singular.d2 else singular
    return FieldSample(
        mode=intent.mode,
        d1=lead.d1,
        d2=lead.d2,
        d_h=d_h,
        v_r=lead.v_r,
        v_h=intent.v_h,
        source=FieldSource.HYBRID,
        components=(intent, singular),
        alpha=a,
    )


# ---------------------------------------------------------------------------------------------
# The three fields of one decision step, on inputs valid by construction


def field_lengths(
    v_h: tuple[float, ...],
    v_r_I: tuple[float, ...] | None,
    v_r_S: tuple[float, ...] | None,
    *,
    C: float,
    m: float,
    C_th: float,
    m_th: float,
    m_crit: float,
    d1: float,
    alpha: float,
) -> tuple[FieldLengths | None, FieldLengths | None, FieldMode | None, float | None]:
    """IntGF, SinGF and their fusion along the unit input direction ``v_h``, as floats:
    (intent, singular, the fused field's mode, its d_h), each None where that field is not
    defined. The same floats as :func:`intent_field` (about ``v_r_I``; None: IntGF off),
    :func:`singularity_field` (about ``v_r_S``; None: no direction) and :func:`fuse` give, bit
    for bit, without their checks and without building their samples (:func:`samples_of` builds
    them from this, the same :class:`FieldSample` objects).

    For callers whose inputs are valid by construction (the trial's decision step, once per
    decision period): ``v_h``, ``v_r_I``, ``v_r_S`` unit float tuples of one dimension (2 or 3),
    C in [0, 1], m ≥ 0 and the configuration's thresholds (already checked by
    :class:`iagf.config.IAGFConfig`). Anything else: call the checked functions.
    """
    intent = singular = None
    if v_r_I is not None:
        intent = _lengths_along(v_h, v_r_I, d1, _intent_d2(C, C_th, d1), _intent_mode(C, C_th))
    mode = _singularity_mode(m, m_th, m_crit)
    if mode is not None and v_r_S is not None:
        singular = _lengths_along(v_h, v_r_S, d1, _singularity_d2(m, m_th, m_crit, d1), mode)
    # fuse's choice: one field alone; a heterogeneous pair keeps the active one; a homogeneous
    # pair fuses d_h (the power mean)
    if intent is None or singular is None:
        one = intent if intent is not None else singular
        return intent, singular, (None if one is None else one[0]), (None if one is None else one[2])
    if intent[0] is not singular[0]:
        one = intent if intent[0] is FieldMode.ACTIVE else singular
        return intent, singular, one[0], one[2]
    a = float(alpha)
    return intent, singular, intent[0], (intent[2]**a + singular[2]**a) ** (1.0 / a)


def samples_of(lengths: tuple, *, d1: float, alpha: float
               ) -> tuple[FieldSample | None, FieldSample | None, FieldSample | None]:
    """The (IntGF, SinGF, fused) :class:`FieldSample` objects of :func:`field_lengths`' output
    (``d1`` and ``alpha`` as given to it): what :func:`intent_field`, :func:`singularity_field`
    and :func:`fuse` return for the same inputs."""
    fi, fs = lengths[0], lengths[1]
    intent = None if fi is None else _sample_of(fi, float(d1), FieldSource.INTENT)
    singular = None if fs is None else _sample_of(fs, float(d1), FieldSource.SINGULARITY)
    fused = _fuse(intent, singular, float(alpha)) if intent is not None else singular
    return intent, singular, fused


# ---------------------------------------------------------------------------------------------
# Guidance force


def active_damping(K_a: float, *, K: float, M: float, zeta: float) -> float:
    """Damping D_a [N·s/m] that the active field's added stiffness K_a = K_p·d_h [N/m] brings.

    D_a = 2·ζ·(√((K + K_a)·M) − √(K·M)): with the plain impedance critically damped
    (D = 2·√(K·M)) and ζ = 1, the impedance with the field added, K + K_a and D + D_a, is critically
    damped too — the practice of libfranka's Cartesian impedance example (damping 2·√K for the
    stiffness K, at unit mass). ζ = 0 gives the paper's f_c exactly (no added damping). K [N/m],
    M [kg]; D_a ≥ 0 and D_a = 0 for K_a = 0.
    """
    K_a = _finite_scalar("K_a", K_a)
    K = _finite_scalar("K", K)
    M = _finite_scalar("M", M)
    zeta = _finite_scalar("zeta", zeta)
    if K_a < 0 or K <= 0 or M <= 0 or zeta < 0:
        raise IAGFError(f"need K_a >= 0, K > 0, M > 0, zeta >= 0; got K_a={K_a}, K={K}, M={M}, zeta={zeta}")
    return _active_damping(K_a, K, M, zeta)


def _active_damping(K_a: float, K: float, M: float, zeta: float) -> float:
    """:func:`active_damping`'s D_a [N·s/m] on floats it has checked (or valid by construction:
    a validated :class:`~iagf.config.IAGFConfig`'s K, M, ζ and K_a = K_p·d_h ≥ 0)."""
    return 2.0 * zeta * (math.sqrt((K + K_a) * M) - math.sqrt(K * M))


def guidance_force(
    sample: FieldSample,
    *,
    K_p: float,
    K_d: float,
    x_d: ArrayLike,
    x: ArrayLike,
    x_dot: ArrayLike,
    xd_dot: ArrayLike | None = None,
    D_a: float = 0.0,
) -> NDArray[np.float64]:
    """f_c [N] of a field sample (paper, Sec. "Passive Mode" / "Active Mode").

    PASSIVE: f_c = K_d·d_h·(0 − ẋ) — the paper sets ẋ_d = 0 so the term only damps
    (f_cᵀẋ <= 0). ACTIVE: f_c = K_p·d_h·(x_d − x) + D_a·(ẋ_d − ẋ), the paper's stiffness term
    plus the damping D_a [N·s/m] of :func:`active_damping` on the velocity error (D_a = 0: the
    paper's term alone; ``xd_dot`` is then not needed). K_p [N/m], K_d [N·s/m], x, x_d [m],
    ẋ, ẋ_d [m/s].
    """
    if not isinstance(sample, FieldSample):
        raise IAGFError(f"sample must be a FieldSample, got {type(sample).__name__}")
    K_p = _finite_scalar("K_p", K_p)
    K_d = _finite_scalar("K_d", K_d)
    D_a = _finite_scalar("D_a", D_a)
    if K_p < 0 or K_d < 0 or D_a < 0:
        raise IAGFError(f"gains must be >= 0, got K_p={K_p}, K_d={K_d}, D_a={D_a}")
    x_ = as_vector("x", x)
    xd_ = as_vector("x_d", x_d, x_.shape[0])
    xdot_ = as_vector("x_dot", x_dot, x_.shape[0])
    if sample.mode is FieldMode.PASSIVE:
        return K_d * sample.d_h * (0.0 - xdot_)
    f = K_p * sample.d_h * (xd_ - x_)
    if D_a > 0.0:
        if xd_dot is None:
            raise IAGFError("xd_dot is needed for the active field's damping D_a > 0")
        f = f + D_a * (as_vector("xd_dot", xd_dot, x_.shape[0]) - xdot_)
    return f
