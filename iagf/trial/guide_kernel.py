"""What a planar decision step makes of the decision loop's output, compiled (numba): one call.

After the decision loop (a_SA, C, v_r,I), :meth:`iagf.trial.Trial._decide` fixes what the ticks
of the step apply. :func:`guide` computes it in one compiled call, the same floats, bit for bit,
as these Python functions give on the same inputs (tests/test_perf_guide.py):

* the idle test ‖v_h‖ < min_speed (or a grasp running), ‖v_h‖ = ``Trial._length``;
* ẋ_d, :func:`iagf.trial.reference.commanded_velocity` (capped at max_speed);
* the step's reference, :func:`iagf.trial.reference.plan_reference` in the planar workspace
  (:func:`iagf.trial.workspace.clamp_to_workspace`);
* the singularity direction v_r,S = sign(Δm)·Δx/‖Δx‖ over consecutive decision steps
  (:func:`iagf.field._singularity_direction`), only where SinGF reads it;
* IntGF, SinGF and their fusion along v̂_h, :func:`iagf.trial.guidance.fields_along`
  (:func:`iagf.field.field_lengths`: Eq. 2, the paper's d2(C) and d2(m), the power mean);
* the gains of the fused field, :meth:`iagf.trial.guidance.Guidance.of_length`
  (k = −K_d·d_h passive, K_p·d_h active with D_a of :func:`iagf.field.active_damping`).

Plane norms are √(x² + y²) here and in those functions (``Trial._length``,
``clamp_to_workspace``): C's ``hypot`` and CPython's ``math.hypot`` round apart in the last bit
on ~0.5 % of pairs, the square root of the sum of squares is the same IEEE arithmetic in both.

Where v_r,S is not defined by the last two steps (no Δx or no Δm) while SinGF needs it, the
direction comes from the manipulability gradient (pinocchio), outside this call: the kernel
then reports :data:`R_GRADIENT` and leaves the fields and gains to the Python functions.

Units: positions [m], velocities [m/s], lengths d [m]… as in :mod:`iagf.field`; gains k [N/m]
(active) or [N·s/m] (passive), D_a [N·s/m]. Layouts: ``G_*`` of the parameter vector
(:func:`pack_guide_params`), ``R_*`` of the result vector (:data:`R_SIZE` floats).
"""

from __future__ import annotations

import math

import numpy as np

from iagf.config import IAGFConfig, Reference
from iagf.decision_kernel import O_A_SA, O_C, O_V_R_I
from iagf.jit import compiled

# the parameter vector: config, method and spec switches (0/1), the workspace box and reach
(G_MIN_SPEED, G_HORIZON, G_MAX_SPEED, G_BLENDS, G_HELD, G_BOX, G_REACH, G_M_TH, G_M_CRIT, G_C_TH,
 G_D1, G_ALPHA, G_USE_INTENT, G_USE_SINGULARITY, G_APPLIES, G_K_P, G_K_D, G_K, G_M, G_ZETA) = (
    0, 1, 2, 3, 4, 5, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22)
G_SIZE = 23
#: the singularity direction's "no Δx" threshold [m] (the same in ``Trial._guide``)
SINGULAR_EPS = 1e-9

# the result vector. A field (R_INTENT, R_SINGULAR) is 8 floats: defined (0/1), sign of Eq. 2
# (−1 passive, +1 active), d2, d_h, v̂_h (2), v̂_r (2). Modes as codes: 0 none, −1 passive, +1 active.
(R_IDLE, R_XD_DOT, R_HELD, R_MOVED, R_HELD_TICK, R_GRADIENT, R_INTENT, R_SINGULAR,
 R_FUSED, R_FUSED_D_H, R_LAW, R_K, R_D_A) = (0, 1, 3, 5, 6, 8, 9, 17, 25, 26, 27, 28, 29)
R_SIZE = 30
FIELD_SIZE = 8


def pack_guide_params(config: IAGFConfig, *, blends: bool, applies_field: bool, use_intent: bool,
                      use_singularity: bool, box: tuple[float, float, float, float],
                      reach: float) -> np.ndarray:
    """The parameter vector of :func:`guide` (``G_*`` layout) for a validated ``config``, the
    method's ``blends`` / ``applies_field``, the spec's field switches and the planar
    workspace (``box`` (x_min, x_max, y_min, y_max) [m], ``reach`` [m])."""
    c = config
    P = np.zeros(G_SIZE)
    P[G_MIN_SPEED], P[G_HORIZON], P[G_MAX_SPEED] = c.min_speed, c.horizon, c.max_speed
    P[G_BLENDS], P[G_HELD] = float(bool(blends)), float(c.reference is Reference.HELD)
    P[G_BOX:G_BOX + 4], P[G_REACH] = [float(v) for v in box], float(reach)
    P[G_M_TH], P[G_M_CRIT], P[G_C_TH], P[G_D1], P[G_ALPHA] = c.m_th, c.m_crit, c.C_th, c.d1, float(c.alpha)
    P[G_USE_INTENT], P[G_USE_SINGULARITY] = float(bool(use_intent)), float(bool(use_singularity))
    P[G_APPLIES] = float(bool(applies_field))
    P[G_K_P], P[G_K_D], P[G_K], P[G_M], P[G_ZETA] = c.K_p, c.K_d, c.K, c.M, c.field_damping_ratio
    return P


@compiled()
def _clamp(P, r0, r1):
    """:func:`iagf.trial.workspace.clamp_to_workspace`: into the box (Python's max(r, lo) and
    min(r, hi), the same choice on ties), then radially within the reach."""
    b = G_BOX
    r0 = P[b] if P[b] > r0 else r0
    r0 = P[b + 1] if P[b + 1] < r0 else r0
    r1 = P[b + 2] if P[b + 2] > r1 else r1
    r1 = P[b + 3] if P[b + 3] < r1 else r1
    d = math.sqrt(r0 * r0 + r1 * r1)
    reach = P[G_REACH]
    if d > reach:
        r0, r1 = r0 * (reach / d), r1 * (reach / d)
    return r0, r1


@compiled()
def _field(R, at, sign, d1, d2, h0, h1, r0, r1):
    """One field along v_h = (h0, h1) about v_r = (r0, r1) (unit, each divided by its norm
    again): :func:`iagf.field._lengths_along` into R[at:at + FIELD_SIZE]; returns its d_h."""
    nh = math.sqrt(h0 * h0 + h1 * h1)
    nr = math.sqrt(r0 * r0 + r1 * r1)
    uh0, uh1 = h0 / nh, h1 / nh
    ur0, ur1 = r0 / nr, r1 / nr
    c = uh0 * ur0 + uh1 * ur1
    c = c if c > -1.0 else -1.0  # Python's min(1.0, max(-1.0, c))
    c = c if c < 1.0 else 1.0
    d_h = d1 + sign * d2 * c
    R[at], R[at + 1], R[at + 2], R[at + 3] = 1.0, sign, d2, d_h
    R[at + 4], R[at + 5], R[at + 6], R[at + 7] = uh0, uh1, ur0, ur1
    return d_h


@compiled()
def guide(P, x0, x1, m, v0, v1, grasping, dec, m_prev, xp0, xp1, R):
    """The rest of a planar decision step (module docstring) into ``R`` (``R_*`` layout): at the
    arm's x = (x0, x1) [m] and m = m(q), with the human command v_h = (v0, v1) [m/s], a grasp
    running or not, the decision loop's output vector ``dec`` (``iagf.decision_kernel.O_*``:
    a_SA, C, v_r,I) and the previous decision step's m(q) and x (xp0, xp1) [m]. P: the
    parameter vector of :func:`pack_guide_params`. Inputs finite (the arm's and the loop's
    floats, a checked command)."""
    R[:] = 0.0
    speed = math.sqrt(v0 * v0 + v1 * v1)
    idle = speed < P[G_MIN_SPEED] or grasping
    R[R_IDLE] = 1.0 if idle else 0.0
    # ẋ_d: 0 idle, v_h without blending, else (a_SA − x)/τ; capped at max_speed
    h = P[G_HORIZON]
    if idle:
        s0, s1 = 0.0, 0.0
    elif P[G_BLENDS] == 0.0:
        s0, s1 = v0, v1
    else:
        s0, s1 = (dec[O_A_SA] - x0) / h, (dec[O_A_SA + 1] - x1) / h
    n = math.sqrt(s0 * s0 + s1 * s1)
    if n > P[G_MAX_SPEED]:
        f = P[G_MAX_SPEED] / n
        s0, s1 = s0 * f, s1 * f
    # the reference plan: x_d = clamp(x_k + τ·ẋ_d), HELD: ẋ_d = (x_d − x_k)/τ; the clamp of x_d
    t0, t1 = x0 + h * s0, x1 + h * s1
    r0, r1 = _clamp(P, t0, t1)
    if P[G_HELD] != 0.0:
        s0, s1 = (r0 - x0) / h, (r1 - x1) / h
    if r0 == t0 and r1 == t1:
        a0, a1 = r0, r1
    else:
        a0, a1 = _clamp(P, r0, r1)
    R[R_XD_DOT], R[R_XD_DOT + 1], R[R_HELD], R[R_HELD + 1] = s0, s1, r0, r1
    if not (a0 == r0 and a1 == r1):
        R[R_MOVED], R[R_HELD_TICK], R[R_HELD_TICK + 1] = 1.0, a0, a1
    if idle:
        return
    # v_r,S where SinGF reads it (moving, m <= m_th, SinGF on)
    d1 = P[G_D1]
    m_th, m_crit = P[G_M_TH], P[G_M_CRIT]
    sing = m <= m_th and P[G_USE_SINGULARITY] != 0.0
    u0, u1 = 0.0, 0.0
    if sing:
        dx0, dx1 = x0 - xp0, x1 - xp1
        nx = math.sqrt(dx0 * dx0 + dx1 * dx1)
        dm = m - m_prev
        if nx < SINGULAR_EPS or dm == 0.0:
            R[R_GRADIENT] = 1.0
            return
        sg = math.copysign(1.0, dm)
        u0, u1 = sg * dx0 / nx, sg * dx1 / nx
    h0, h1 = v0 / speed, v1 / speed
    # IntGF about v_r,I (where the loop gives one), SinGF about v_r,S
    i0, i1 = dec[O_V_R_I], dec[O_V_R_I + 1]
    intent = P[G_USE_INTENT] != 0.0 and (i0 != 0.0 or i1 != 0.0)
    dI = 0.0
    sI = 0.0
    if intent:
        C, C_th = dec[O_C], P[G_C_TH]
        if C < C_th:
            d2 = d1 * C / C_th
            sI = -1.0
        else:
            d2 = d1 * (C - C_th) / (1.0 - C_th)
            sI = 1.0
        d2 = d2 if not (0.0 > d2) else 0.0  # Python's min(max(d2, 0.0), d1)
        d2 = d1 if d1 < d2 else d2
        dI = _field(R, R_INTENT, sI, d1, d2, h0, h1, i0, i1)
    dS = 0.0
    sS = 0.0
    if sing:
        if m >= m_crit:
            d2 = d1 * (m_th - m) / (m_th - m_crit)
        else:
            d2 = d1 * (m_crit - m) / m_crit
        sS = -1.0 if m > m_crit else 1.0
        dS = _field(R, R_SINGULAR, sS, d1, d2, h0, h1, u0, u1)
    # fuse's choice: one field alone; a heterogeneous pair keeps the active one; a homogeneous
    # pair fuses d_h (the power mean)
    if not intent and not sing:
        return
    if not sing:
        mode, d_h = sI, dI
    elif not intent:
        mode, d_h = sS, dS
    elif sI != sS:
        mode, d_h = (sI, dI) if sI > 0.0 else (sS, dS)
    else:
        a = P[G_ALPHA]
        mode, d_h = sI, (dI ** a + dS ** a) ** (1.0 / a)
    R[R_FUSED], R[R_FUSED_D_H] = mode, d_h
    if P[G_APPLIES] == 0.0:
        return
    R[R_LAW] = mode
    if mode < 0.0:
        R[R_K] = -P[G_K_D] * d_h
    else:
        K_a = P[G_K_P] * d_h
        R[R_K] = K_a
        K, M = P[G_K], P[G_M]
        R[R_D_A] = 2.0 * P[G_ZETA] * (math.sqrt((K + K_a) * M) - math.sqrt(K * M))
