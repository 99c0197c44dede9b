"""The operational-space torque law of one 1 kHz tick, compiled (numba) for the tick budget.

One physics tick of :class:`iagf.sim.arm.SimArm` is one call, :func:`osc_step` (3-D:
:func:`osc_step3`): ``mj_step1``, the TCP Jacobian (``mj_jacSite``) and X = J M⁻¹
(``mj_solveM``), called by address (:mod:`iagf.sim.mj_native`), the guidance force where asked,
then :func:`osc_torques` — the command's checks (those of
:func:`iagf.sim.controller._check_command_xy` and ``_check_offset_xy``, when asked) and the law —
and ``mj_step2``, with no numpy call or Python float operation per tick; :func:`osc_steps` is a
stretch of such ticks under one command (its cost: ``benchmarks.tick``, figures in
``benchmarks/README.md``). :func:`osc_torques` alone is the law between a caller's own
``mj_step1`` and ``mj_step2`` (the grasp primitive's ticks, which step it in between).

The law is the controller module's (see its docstring for the symbols)::

    a_xy = M⁻¹(K(x_d − x) + D(ẋ_d − ẋ) + f_c)                 Eq. 1, then the speed / accel caps
    a_z  = K_z(z_d − z) − D_z ż,   α = K_R e_R − D_R ω          height / orientation hold
    (3-D, :func:`osc_torques3`: a_xyz from Eq. 1 on x, y, z and the caps on the 3-vector,
     unless ``hold_z``: then the planar law above, for the grasp primitive)
    a   −= J̇ q̇   (J̇ by differencing the previous step's Jacobian)
    Λ⁻¹ = J M⁻¹ Jᵀ + λI,   τ_0 = K_n(q_posture − q) − D_n q̇
    F = Λ (a − J M⁻¹ τ_0),   τ = Jᵀ F + τ_0 + h  (= Jᵀ Λ (a − J̇q̇) + h + Nᵀ τ_0)
    + joint-limit spring, − joint-speed damping, clipped to the URDF efforts.

Constant parameters travel in one float64 vector laid out by the ``P_*`` indices below
(:func:`pack_params`); the per-tick command and flags as scalars. The signature is declared, so
the function is compiled (or loaded from numba's on-disk cache) at import, and an array of the
wrong dtype or layout is refused with a TypeError rather than triggering a recompile mid-trial.
Sums run in a fixed order, so results agree with the numpy formulation to ~1e-9 N·m (BLAS sums
in another order), and every run of the same trial is bit-identical.

The two kernels share the part after the task acceleration (:func:`_torques`: orientation
hold, J̇q̇, Λ, posture task, limits) and the planar Eq. 1 with its caps (:func:`_eq1_plane`),
inlined by numba into each, so both run the planar law with one arithmetic (tests/test_sim_3d.py
holds the 3-D kernel's ``hold_z`` torques to the planar kernel's bit for bit).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from iagf.jit import compiled
from iagf.sim import mj_native as mn

# layout of the constant parameter vector P
P_DT = 0  # physics step [s]
P_MAX_SPEED = 1  # Cartesian speed cap of the command [m/s]
P_MAX_ACCEL = 2  # Cartesian acceleration cap [m/s²]
P_MINV_K = 3  # M⁻¹K, 2×2 row-major [1/s²]
P_MINV_D = 7  # M⁻¹D, 2×2 row-major [1/s]
P_MINV = 11  # M⁻¹, 2×2 row-major [1/kg]
P_K_Z, P_D_Z, P_K_R, P_D_R, P_K_N, P_D_N, P_REG = 15, 16, 17, 18, 19, 20, 21
P_R_D = 22  # desired TCP orientation R_d, 3×3 row-major
P_Q_POSTURE = 31  # null-space posture (7,) [rad]
P_Q_LO = 38  # joint lower limits (7,) [rad]
P_Q_HI = 45  # joint upper limits (7,) [rad]
P_MARGIN, P_LIMIT_K = 52, 53  # joint-limit spring: margin [rad], stiffness [N·m/rad]
P_V_SOFT = 54  # joint speeds above which damping acts (7,) [rad/s]
P_TAU_MAX = 61  # joint torque limits (7,) [N·m]
# the command's limits (:class:`iagf.sim.controller.CommandLimits`)
P_R_MIN, P_R_MAX = 68, 69  # reach annulus of x_d [m]
P_CMD_SPEED, P_CMD_FORCE, P_CMD_OFFSET = 70, 71, 72  # |ẋ_d| [m/s], |f_c| [N], |x_d − x| [m]
# 3-D mode (:func:`osc_torques3`)
P_MINV_K3 = 73  # M⁻¹K, 3×3 row-major [1/s²]
P_MINV_D3 = 82  # M⁻¹D, 3×3 row-major [1/s]
P_MINV3 = 91  # M⁻¹, 3×3 row-major [1/kg]
P_Z_MIN, P_Z_MAX = 100, 101  # height bounds of a 3-D x_d [m] (CommandLimits.z_range)
P_SIZE = 102
#: the joint-speed damping gain [N·m·s/rad] above P_V_SOFT (controller module docstring)
SPEED_DAMPING = 20.0
#: output vector: a_xy (2) [m/s²], x (2) [m], ẋ (2) [m/s] as measured this step, τ (7) [N·m];
#: :func:`osc_torques` writes these 13
OUT_SIZE = 13
#: :func:`osc_torques3` writes those 13 (a, x, ẋ in x and y) and the z components after them:
#: out[13] a_z [m/s²], out[14] z [m], out[15] ż [m/s]
OUT3_SIZE = 16
#: :func:`osc_step` / :func:`osc_step3` write the f_c [N] of a guided tick (not ``FC_GIVEN``) at
#: out[OUT_FC:OUT_FC + dims]
OUT_FC = 16
#: :func:`osc_steps` / :func:`osc_steps3` copy the f_c [N] of their first tick (a guided one) to
#: out[OUT_FC_FIRST:OUT_FC_FIRST + dims]: the decision step's own tick, where a stretch starts there
OUT_FC_FIRST = 19
#: the output vector's length with f_c (what the controller allocates)
OUT_STEP_SIZE = 22
#: where :func:`osc_step`'s f_c comes from: given (f0, f1); or the guidance law on the TCP state
#: measured at the previous step (x̂, ẋ̂ at out[2:6]): passive f_c = k·ẋ̂ (Eq. 4, k = −K_d·d_h),
#: active f_c = k·(x_d − x̂) + c·(ẋ_d − ẋ̂) (Eq. 5, k = K_p·d_h, c = D_a) — the arithmetic of
#: :meth:`iagf.trial.guidance.Guidance.force`
FC_GIVEN, FC_PASSIVE, FC_ACTIVE = 0, 1, 2
#: rows of the work array: this step's Jacobian J (6), the previous step's (6), X = J M⁻¹ (6)
WORK_ROWS = 18
#: what :func:`osc_torques` returns: stepped, or refused (nothing written) for the command itself
#: (non-finite, x_d outside the reach, |ẋ_d| or |f_c| too large) or for |x_d − x|
STEPPED, REFUSED_COMMAND, REFUSED_OFFSET = 0, 1, 2

_F8_1D = numba.float64[::1]
_F8_2D = numba.float64[:, ::1]
_F8 = numba.float64
#: the arrays every kernel takes: work, q, qd, pos, xmat, bias, ctrl, P, out
_ARRAYS = (_F8_2D,) + (_F8_1D,) * 8
_SIGNATURE = numba.int64(
    *_ARRAYS,
    _F8, _F8, _F8, _F8, _F8, _F8,
    _F8, numba.boolean, numba.boolean,
)
_SIGNATURE3 = numba.int64(
    *_ARRAYS,
    _F8, _F8, _F8, _F8, _F8, _F8, _F8, _F8, _F8,
    _F8, numba.boolean, numba.boolean, numba.boolean,
)


def pack_params(*, dt, max_speed, max_accel, MinvK, MinvD, Minv, gains, R_d, q_posture, q_lo, q_hi,
                v_soft, tau_max, limits, MinvK3, MinvD3, Minv3) -> np.ndarray:
    """The constant parameter vector P of :func:`osc_torques` and :func:`osc_torques3` (SI
    units, see the ``P_*`` layout): MinvK, MinvD, Minv the planar (2, 2) Eq. 1 matrices,
    MinvK3, MinvD3, Minv3 the (3, 3) ones of the 3-D mode."""
    P = np.zeros(P_SIZE)
    P[P_DT], P[P_MAX_SPEED], P[P_MAX_ACCEL] = dt, max_speed, max_accel
    P[P_MINV_K:P_MINV_K + 4] = np.asarray(MinvK, dtype=np.float64).ravel()
    P[P_MINV_D:P_MINV_D + 4] = np.asarray(MinvD, dtype=np.float64).ravel()
    P[P_MINV:P_MINV + 4] = np.asarray(Minv, dtype=np.float64).ravel()
    P[P_MINV_K3:P_MINV_K3 + 9] = np.asarray(MinvK3, dtype=np.float64).reshape(3, 3).ravel()
    P[P_MINV_D3:P_MINV_D3 + 9] = np.asarray(MinvD3, dtype=np.float64).reshape(3, 3).ravel()
    P[P_MINV3:P_MINV3 + 9] = np.asarray(Minv3, dtype=np.float64).reshape(3, 3).ravel()
    P[P_Z_MIN], P[P_Z_MAX] = limits.z_range
    P[P_K_Z], P[P_D_Z], P[P_K_R], P[P_D_R] = gains.K_z, gains.D_z, gains.K_R, gains.D_R
    P[P_K_N], P[P_D_N], P[P_REG] = gains.K_n, gains.D_n, gains.reg
    P[P_R_D:P_R_D + 9] = np.asarray(R_d, dtype=np.float64).ravel()
    P[P_Q_POSTURE:P_Q_POSTURE + 7] = q_posture
    P[P_Q_LO:P_Q_LO + 7] = q_lo
    P[P_Q_HI:P_Q_HI + 7] = q_hi
    P[P_MARGIN], P[P_LIMIT_K] = gains.limit_margin, gains.limit_k
    P[P_V_SOFT:P_V_SOFT + 7] = v_soft
    P[P_TAU_MAX:P_TAU_MAX + 7] = tau_max
    P[P_R_MIN], P[P_R_MAX] = limits.r_min, limits.r_max
    P[P_CMD_SPEED], P[P_CMD_FORCE], P[P_CMD_OFFSET] = limits.max_speed, limits.max_force, limits.max_offset
    return P


@numba.njit(inline="always", nogil=True)
def _jv(work, qd):
    """v = J q̇ (0–5, this step's Jacobian) and J_prev q̇ (6–11), summed in a fixed order."""
    v = np.empty(12)
    for i in range(12):
        s = 0.0
        for j in range(7):
            s += work[i, j] * qd[j]
        v[i] = s
    return v


@numba.njit(inline="always", nogil=True)
def _eq1_plane(P, xd0, xd1, vd0, vd1, f0, f1, p0, p1, v0, v1):
    """Planar Eq. 1 then the speed and acceleration caps: (a0, a1) [m/s²]."""
    dt = P[P_DT]
    e0, e1 = xd0 - p0, xd1 - p1
    w0, w1 = vd0 - v0, vd1 - v1
    a0 = (P[P_MINV_K] * e0 + P[P_MINV_K + 1] * e1 + P[P_MINV_D] * w0 + P[P_MINV_D + 1] * w1
          + P[P_MINV] * f0 + P[P_MINV + 1] * f1)
    a1 = (P[P_MINV_K + 2] * e0 + P[P_MINV_K + 3] * e1 + P[P_MINV_D + 2] * w0 + P[P_MINV_D + 3] * w1
          + P[P_MINV + 2] * f0 + P[P_MINV + 3] * f1)
    n0, n1 = v0 + a0 * dt, v1 + a1 * dt
    sp = math.hypot(n0, n1)
    if sp > P[P_MAX_SPEED]:
        s = P[P_MAX_SPEED] / sp
        a0, a1 = (n0 * s - v0) / dt, (n1 * s - v1) / dt
    an = math.hypot(a0, a1)
    if an > P[P_MAX_ACCEL]:
        a0, a1 = a0 * (P[P_MAX_ACCEL] / an), a1 * (P[P_MAX_ACCEL] / an)
    return a0, a1


@numba.njit(inline="always", nogil=True)
def _torques(work, q, qd, xmat, bias, ctrl, P, out, v, a, has_prev):
    """From the task acceleration a[0:3] (translation) to the clipped arm torques: the
    orientation hold fills a[3:6], then − J̇q̇, Λ, the posture task, the joint limits."""
    jac12 = work[0:12]
    X = work[12:18]
    dt = P[P_DT]
    # orientation error: the skew part of R_e = R_d Rᵀ, (R_e)_ij = Σ_k (R_d)_ik R_jk
    r = P_R_D
    e21 = (P[r + 6] * xmat[3] + P[r + 7] * xmat[4] + P[r + 8] * xmat[5]) - (P[r + 3] * xmat[6] + P[r + 4] * xmat[7] + P[r + 5] * xmat[8])
    e02 = (P[r] * xmat[6] + P[r + 1] * xmat[7] + P[r + 2] * xmat[8]) - (P[r + 6] * xmat[0] + P[r + 7] * xmat[1] + P[r + 8] * xmat[2])
    e10 = (P[r + 3] * xmat[0] + P[r + 4] * xmat[1] + P[r + 5] * xmat[2]) - (P[r] * xmat[3] + P[r + 1] * xmat[4] + P[r + 2] * xmat[5])
    K_R, D_R = 0.5 * P[P_K_R], P[P_D_R]
    a[3] = K_R * e21 - D_R * v[3]
    a[4] = K_R * e02 - D_R * v[4]
    a[5] = K_R * e10 - D_R * v[5]
    if has_prev:  # − J̇ q̇ by differencing the previous step's Jacobian
        inv = 1.0 / dt
        for i in range(6):
            a[i] -= (v[i] - v[6 + i]) * inv
    for i in range(6):  # (the arm's 7 columns are all that rows 6–11 are read for)
        for j in range(7):
            jac12[6 + i, j] = jac12[i, j]
    # Λ⁻¹ = J M⁻¹ Jᵀ + λI (lower triangle), then its Cholesky factor in place
    L = np.empty((6, 6))
    for i in range(6):
        for k in range(i + 1):
            s = 0.0
            for j in range(7):
                s += jac12[i, j] * X[k, j]
            L[i, k] = s + P[P_REG] if i == k else s
    for j in range(6):
        s = L[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        d = math.sqrt(max(s, 1e-15))  # λ > 0 keeps Λ⁻¹ positive definite; the floor guards rounding
        L[j, j] = d
        for i in range(j + 1, 6):
            s = L[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / d
    # τ_0, then F = Λ (a − X τ_0) by forward and back substitution
    tau0 = np.empty(7)
    for j in range(7):
        tau0[j] = P[P_K_N] * (P[P_Q_POSTURE + j] - q[j]) - P[P_D_N] * qd[j]
    F = np.empty(6)
    for i in range(6):
        s = a[i]
        for j in range(7):
            s -= X[i, j] * tau0[j]
        for k in range(i):
            s -= L[i, k] * F[k]
        F[i] = s / L[i, i]
    for i in range(5, -1, -1):
        s = F[i]
        for k in range(i + 1, 6):
            s -= L[k, i] * F[k]
        F[i] = s / L[i, i]
    # τ = Jᵀ F + τ_0 + h, the joint-limit spring and speed damping, the effort limits
    for j in range(7):
        t = tau0[j] + bias[j]
        for i in range(6):
            t += jac12[i, j] * F[i]
        lo = P[P_MARGIN] - (q[j] - P[P_Q_LO + j])
        if lo > 0.0:
            t += P[P_LIMIT_K] * lo
        hi = P[P_MARGIN] - (P[P_Q_HI + j] - q[j])
        if hi > 0.0:
            t -= P[P_LIMIT_K] * hi
        over = abs(qd[j]) - P[P_V_SOFT + j]
        if over > 0.0:
            t -= SPEED_DAMPING * math.copysign(over, qd[j])
        lim = P[P_TAU_MAX + j]
        if t > lim:
            t = lim
        elif t < -lim:
            t = -lim
        ctrl[j] = t
        out[6 + j] = t


@compiled(_SIGNATURE)
def osc_torques(work, q, qd, pos, xmat, bias, ctrl, P, out, xd0, xd1, vd0, vd1, f0, f1, z_d, has_prev, check):
    """Arm torques of one tick (module docstring), written to ``ctrl`` (7,) and ``out[6:13]``.

    work (18, nv): rows 0–5 this step's TCP Jacobian J (translation, rotation), rows 6–11 the
    previous step's (overwritten here with this step's), rows 12–17 X = J M⁻¹; q, qd (7,) arm
    joint positions [rad] and speeds [rad/s]; pos (3,) TCP position [m]; xmat (9,) TCP
    orientation, row-major; bias (7,) Coriolis + gravity [N·m]; P the parameters
    (:func:`pack_params`); out (≥ 13,) receives a_xy, x, ẋ and τ. Command: x_d = (xd0, xd1) [m],
    ẋ_d = (vd0, vd1) [m/s], f_c = (f0, f1) [N]; z_d the height to hold [m]; has_prev: rows 6–11
    hold a previous step. With ``check``, the command is first held to the limits in P (the
    checks of ``_check_command_xy`` then ``_check_offset_xy``, in that order) and a refused one
    returns :data:`REFUSED_COMMAND` or :data:`REFUSED_OFFSET` having written nothing; else
    returns :data:`STEPPED`.
    """
    p0, p1, p2 = pos[0], pos[1], pos[2]
    if check:
        if not math.isfinite(xd0 + xd1 + vd0 + vd1 + f0 + f1):
            return REFUSED_COMMAND
        r = math.hypot(xd0, xd1)
        if not (P[P_R_MIN] <= r <= P[P_R_MAX]) or math.hypot(vd0, vd1) > P[P_CMD_SPEED] \
                or math.hypot(f0, f1) > P[P_CMD_FORCE]:
            return REFUSED_COMMAND
        if math.hypot(xd0 - p0, xd1 - p1) > P[P_CMD_OFFSET]:
            return REFUSED_OFFSET
    v = _jv(work, qd)
    # Eq. 1 in the plane, then the speed and acceleration caps
    a0, a1 = _eq1_plane(P, xd0, xd1, vd0, vd1, f0, f1, p0, p1, v[0], v[1])
    out[0], out[1], out[2], out[3], out[4], out[5] = a0, a1, p0, p1, v[0], v[1]
    a = np.empty(6)
    a[0], a[1] = a0, a1
    a[2] = P[P_K_Z] * (z_d - p2) - P[P_D_Z] * v[2]
    _torques(work, q, qd, xmat, bias, ctrl, P, out, v, a, has_prev)
    return STEPPED


@compiled(_SIGNATURE3)
def osc_torques3(work, q, qd, pos, xmat, bias, ctrl, P, out, xd0, xd1, xd2, vd0, vd1, vd2, f0, f1, f2,
                 z_d, hold_z, has_prev, check):
    """:func:`osc_torques` in the 3-D mode: Eq. 1 on x, y and z (``a = M⁻¹(K(x_d − x) + D(ẋ_d −
    ẋ) + f_c)`` with the (3, 3) matrices of P, then the speed cap on the next TCP velocity and the
    acceleration cap on the 3-vector), written to ``ctrl`` and out (16,) (:data:`OUT3_SIZE`).

    Command: x_d = (xd0, xd1, xd2) [m], ẋ_d = (vd0, vd1, vd2) [m/s], f_c = (f0, f1, f2) [N].
    With ``hold_z`` (the grasp primitive runs) the planar law of :func:`osc_torques` acts
    instead, holding the height z_d [m] stiffly; xd2, vd2, f2 are then not used. With
    ``check``: finite, x_d within the reach annulus (horizontal distance from the base's axis)
    and its z within [P_Z_MIN, P_Z_MAX], |ẋ_d| and |f_c| (3-D norms, √(Σ c²)) within their
    limits, else :data:`REFUSED_COMMAND`; then |x_d − x| (3-D) else :data:`REFUSED_OFFSET` —
    the order and arithmetic of ``controller._check_command_xyz`` / ``_check_offset_xyz``.
    """
    p0, p1, p2 = pos[0], pos[1], pos[2]
    if check:
        if not math.isfinite(xd0 + xd1 + xd2 + vd0 + vd1 + vd2 + f0 + f1 + f2):
            return REFUSED_COMMAND
        r = math.hypot(xd0, xd1)
        if not (P[P_R_MIN] <= r <= P[P_R_MAX]) or not (P[P_Z_MIN] <= xd2 <= P[P_Z_MAX]) \
                or math.sqrt(vd0 * vd0 + vd1 * vd1 + vd2 * vd2) > P[P_CMD_SPEED] \
                or math.sqrt(f0 * f0 + f1 * f1 + f2 * f2) > P[P_CMD_FORCE]:
            return REFUSED_COMMAND
        e0, e1, e2 = xd0 - p0, xd1 - p1, xd2 - p2
        if math.sqrt(e0 * e0 + e1 * e1 + e2 * e2) > P[P_CMD_OFFSET]:
            return REFUSED_OFFSET
    v = _jv(work, qd)
    a = np.empty(6)
    if hold_z:
        a0, a1 = _eq1_plane(P, xd0, xd1, vd0, vd1, f0, f1, p0, p1, v[0], v[1])
        a2 = P[P_K_Z] * (z_d - p2) - P[P_D_Z] * v[2]
    else:
        dt = P[P_DT]
        e0, e1, e2 = xd0 - p0, xd1 - p1, xd2 - p2
        w0, w1, w2 = vd0 - v[0], vd1 - v[1], vd2 - v[2]
        k, d, m = P_MINV_K3, P_MINV_D3, P_MINV3
        a0 = (P[k] * e0 + P[k + 1] * e1 + P[k + 2] * e2 + P[d] * w0 + P[d + 1] * w1 + P[d + 2] * w2
              + P[m] * f0 + P[m + 1] * f1 + P[m + 2] * f2)
        a1 = (P[k + 3] * e0 + P[k + 4] * e1 + P[k + 5] * e2 + P[d + 3] * w0 + P[d + 4] * w1 + P[d + 5] * w2
              + P[m + 3] * f0 + P[m + 4] * f1 + P[m + 5] * f2)
        a2 = (P[k + 6] * e0 + P[k + 7] * e1 + P[k + 8] * e2 + P[d + 6] * w0 + P[d + 7] * w1 + P[d + 8] * w2
              + P[m + 6] * f0 + P[m + 7] * f1 + P[m + 8] * f2)
        n0, n1, n2 = v[0] + a0 * dt, v[1] + a1 * dt, v[2] + a2 * dt
        sp = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
        if sp > P[P_MAX_SPEED]:
            s = P[P_MAX_SPEED] / sp
            a0, a1, a2 = (n0 * s - v[0]) / dt, (n1 * s - v[1]) / dt, (n2 * s - v[2]) / dt
        an = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        if an > P[P_MAX_ACCEL]:
            c = P[P_MAX_ACCEL] / an
            a0, a1, a2 = a0 * c, a1 * c, a2 * c
    out[0], out[1], out[2], out[3], out[4], out[5] = a0, a1, p0, p1, v[0], v[1]
    out[13], out[14], out[15] = a2, p2, v[2]
    a[0], a[1], a[2] = a0, a1, a2
    _torques(work, q, qd, xmat, bias, ctrl, P, out, v, a, has_prev)
    return STEPPED


_I8 = numba.int64
#: what the kernels that call MuJoCo take first: fns, m, d, site, then the arrays
_NATIVE = (numba.int64[::1], _I8, _I8, _I8) + _ARRAYS
_STEP_SIGNATURE = numba.int64(
    *_NATIVE,
    _F8, _F8, _F8, _F8, _F8, _F8, _I8, _F8, _F8,
    _F8, numba.boolean, numba.boolean,
)
_STEP3_SIGNATURE = numba.int64(
    *_NATIVE,
    _F8, _F8, _F8, _F8, _F8, _F8, _F8, _F8, _F8, _I8, _F8, _F8,
    _F8, numba.boolean, numba.boolean, numba.boolean,
)


@numba.njit(inline="always", nogil=True)
def _jacobian_and_solve(fns, m, d, site, work):
    """MuJoCo fills rows 0–5 of ``work`` with the TCP Jacobian J (``mj_jacSite``: translation
    rows 0–2, rotation 3–5) and rows 12–17 with X = J M⁻¹ (``mj_solveM`` on this step's
    factorised inertia; M symmetric, so M⁻¹ Jᵀ's rows)."""
    w = mn.address_of(work)
    row = 8 * work.shape[1]  # bytes per row of nv float64
    mn.call_two_arrays(fns[mn.F_JAC_SITE], m, d, w, w + 3 * row, site)  # jacp rows 0–2, jacr 3–5
    mn.call_two_arrays(fns[mn.F_SOLVE_M], m, d, w + 12 * row, w, 6)  # X (rows 12–17) = M⁻¹ J's 6 rows


@compiled(_STEP_SIGNATURE)
def osc_step(fns, m, d, site, work, q, qd, pos, xmat, bias, ctrl, P, out,
             xd0, xd1, vd0, vd1, f0, f1, fc_mode, fc_k, fc_c, z_d, has_prev, check):
    """One whole planar physics tick: ``mj_step1``, J and X = J M⁻¹, :func:`osc_torques` on the
    command, then ``mj_step2`` — the sequence ``SimArm`` runs while no grasp runs, in one call.

    fns: :func:`iagf.sim.mj_native.functions`; m, d: the ``mjModel*`` / ``mjData*`` whose
    arrays q … ctrl view (:func:`~iagf.sim.mj_native.addresses`); site: the TCP site's id; the
    other arrays and the command as :func:`osc_torques`. f_c [N] is (f0, f1) for ``fc_mode``
    :data:`FC_GIVEN`, else the guidance law of :data:`FC_PASSIVE` / :data:`FC_ACTIVE` with gains
    fc_k, fc_c on the state measured at the previous step (``has_prev`` must hold), then written
    to out[OUT_FC:OUT_FC + 2] before the checks (a given f_c is not written there: those slots
    keep the last guided tick's). A refused command (``check``) returns
    :data:`REFUSED_COMMAND` / :data:`REFUSED_OFFSET` after ``mj_step1`` and before anything
    changes state (``mj_step1`` derives quantities only): no torque written, no ``mj_step2``.
    """
    if fc_mode != FC_GIVEN:
        if fc_mode == FC_PASSIVE:
            f0, f1 = fc_k * out[4], fc_k * out[5]
        else:
            f0 = fc_k * (xd0 - out[2]) + fc_c * (vd0 - out[4])
            f1 = fc_k * (xd1 - out[3]) + fc_c * (vd1 - out[5])
        out[OUT_FC], out[OUT_FC + 1] = f0, f1
    mn.call_model_data(fns[mn.F_STEP1], m, d)
    _jacobian_and_solve(fns, m, d, site, work)
    status = osc_torques(work, q, qd, pos, xmat, bias, ctrl, P, out, xd0, xd1, vd0, vd1, f0, f1, z_d,
                         has_prev, check)
    if status == STEPPED:
        mn.call_model_data(fns[mn.F_STEP2], m, d)
    return status


@compiled(_STEP3_SIGNATURE)
def osc_step3(fns, m, d, site, work, q, qd, pos, xmat, bias, ctrl, P, out,
              xd0, xd1, xd2, vd0, vd1, vd2, f0, f1, f2, fc_mode, fc_k, fc_c, z_d, hold_z, has_prev, check):
    """:func:`osc_step` of the 3-D mode: :func:`osc_torques3` between ``mj_step1`` and
    ``mj_step2``; f_c (3,) [N] given or from the guidance law on x, y, z as there, written to
    out[OUT_FC:OUT_FC + 3]."""
    if fc_mode != FC_GIVEN:
        if fc_mode == FC_PASSIVE:
            f0, f1, f2 = fc_k * out[4], fc_k * out[5], fc_k * out[15]
        else:
            f0 = fc_k * (xd0 - out[2]) + fc_c * (vd0 - out[4])
            f1 = fc_k * (xd1 - out[3]) + fc_c * (vd1 - out[5])
            f2 = fc_k * (xd2 - out[14]) + fc_c * (vd2 - out[15])
        out[OUT_FC], out[OUT_FC + 1], out[OUT_FC + 2] = f0, f1, f2
    mn.call_model_data(fns[mn.F_STEP1], m, d)
    _jacobian_and_solve(fns, m, d, site, work)
    status = osc_torques3(work, q, qd, pos, xmat, bias, ctrl, P, out, xd0, xd1, xd2, vd0, vd1, vd2,
                          f0, f1, f2, z_d, hold_z, has_prev, check)
    if status == STEPPED:
        mn.call_model_data(fns[mn.F_STEP2], m, d)
    return status


_STEPS_SIGNATURE = numba.int64(
    *_NATIVE,
    _F8, _F8, _F8, _F8, _F8, _F8, _I8, _F8, _F8, _F8, _I8,
)
_STEPS3_SIGNATURE = numba.int64(
    *_NATIVE,
    _F8, _F8, _F8, _F8, _F8, _F8, _F8, _F8, _F8, _I8, _F8, _F8, _F8, _I8,
)


@compiled(_STEPS_SIGNATURE)
def osc_steps(fns, m, d, site, work, q, qd, pos, xmat, bias, ctrl, P, out,
              xd0, xd1, vd0, vd1, f0, f1, fc_mode, fc_k, fc_c, z_d, n):
    """Up to ``n`` ticks of :func:`osc_step` with one command (checked each tick, a previous
    step measured): the stretch between two decision steps where only the arm moves. Stops
    before the first refused tick (that tick's ``mj_step1`` ran, nothing else); returns the
    ticks stepped. Each tick is :func:`osc_step`'s, so n ticks here equal n calls of it. The
    first tick's f_c (of a guided ``fc_mode``) is kept at out[OUT_FC_FIRST:OUT_FC_FIRST + 2]."""
    for i in range(n):
        if osc_step(fns, m, d, site, work, q, qd, pos, xmat, bias, ctrl, P, out, xd0, xd1, vd0, vd1, f0, f1,
                    fc_mode, fc_k, fc_c, z_d, True, True) != STEPPED:
            return i
        if i == 0:
            out[OUT_FC_FIRST], out[OUT_FC_FIRST + 1] = out[OUT_FC], out[OUT_FC + 1]
    return n


@compiled(_STEPS3_SIGNATURE)
def osc_steps3(fns, m, d, site, work, q, qd, pos, xmat, bias, ctrl, P, out,
               xd0, xd1, xd2, vd0, vd1, vd2, f0, f1, f2, fc_mode, fc_k, fc_c, z_d, n):
    """:func:`osc_steps` of the 3-D mode (ticks of :func:`osc_step3`, Eq. 1 on x, y, z; the first
    tick's f_c at out[OUT_FC_FIRST:OUT_FC_FIRST + 3])."""
    for i in range(n):
        if osc_step3(fns, m, d, site, work, q, qd, pos, xmat, bias, ctrl, P, out, xd0, xd1, xd2, vd0, vd1, vd2,
                     f0, f1, f2, fc_mode, fc_k, fc_c, z_d, False, True, True) != STEPPED:
            return i
        if i == 0:
            out[OUT_FC_FIRST], out[OUT_FC_FIRST + 1], out[OUT_FC_FIRST + 2] = out[OUT_FC], out[OUT_FC + 1], out[OUT_FC + 2]
    return n


_FINISH_SIGNATURE = numba.void(
    *_NATIVE,
    _F8, _F8, _F8, _F8, _F8, _F8, _F8, numba.boolean,
)
_FINISH3_SIGNATURE = numba.void(
    *_NATIVE,
    _F8, _F8, _F8, _F8, _F8, _F8, _F8, _F8, _F8, _F8, numba.boolean, numba.boolean,
)


@compiled(_FINISH_SIGNATURE)
def osc_finish(fns, m, d, site, work, q, qd, pos, xmat, bias, ctrl, P, out,
               xd0, xd1, vd0, vd1, f0, f1, z_d, has_prev):
    """The rest of a planar tick whose ``mj_step1`` the caller ran (and, between, stepped the
    grasp primitive): J and X = J M⁻¹, :func:`osc_torques` unchecked (the caller checked the
    command before the primitive stepped), ``mj_step2``. Arguments as :func:`osc_step`."""
    _jacobian_and_solve(fns, m, d, site, work)
    osc_torques(work, q, qd, pos, xmat, bias, ctrl, P, out, xd0, xd1, vd0, vd1, f0, f1, z_d, has_prev, False)
    mn.call_model_data(fns[mn.F_STEP2], m, d)


@compiled(_FINISH3_SIGNATURE)
def osc_finish3(fns, m, d, site, work, q, qd, pos, xmat, bias, ctrl, P, out,
                xd0, xd1, xd2, vd0, vd1, vd2, f0, f1, f2, z_d, hold_z, has_prev):
    """:func:`osc_finish` of the 3-D mode (:func:`osc_torques3`, ``hold_z`` as there)."""
    _jacobian_and_solve(fns, m, d, site, work)
    osc_torques3(work, q, qd, pos, xmat, bias, ctrl, P, out, xd0, xd1, xd2, vd0, vd1, vd2, f0, f1, f2, z_d,
                 hold_z, has_prev, False)
    mn.call_model_data(fns[mn.F_STEP2], m, d)
