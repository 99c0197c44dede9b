"""The operational-space torque law of one 1 kHz tick, compiled (numba) for the tick budget.

:class:`iagf.sim.controller.OperationalSpaceController` calls :func:`osc_torques` once per
physics step, after MuJoCo has filled the TCP Jacobian (``mj_jacSite``) and X = J M⁻¹
(``mj_solveM``). Everything after those two calls happens here, in one compiled call: the
command's checks (those of :func:`iagf.sim.controller.check_command_xy` and ``check_offset_xy``,
when asked), then the law, instead of numpy calls and Python float operations per tick
(figures in ``benchmarks.tick`` and the commit messages).

The law is the controller module's (see its docstring for the symbols)::

    a_xy = M⁻¹(K(x_d − x) + D(ẋ_d − ẋ) + f_c)                 Eq. 1, then the speed / accel caps
    a_z  = K_z(z_d − z) − D_z ż,   α = K_R e_R − D_R ω          height / orientation hold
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
"""

from __future__ import annotations

import math

import numba
import numpy as np

from iagf.jit import compiled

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
P_SIZE = 73
#: the joint-speed damping gain [N·m·s/rad] above P_V_SOFT (controller module docstring)
SPEED_DAMPING = 20.0
#: output vector: a_xy (2) [m/s²], x (2) [m], ẋ (2) [m/s] as measured this step, τ (7) [N·m]
OUT_SIZE = 13
#: rows of the work array: this step's Jacobian J (6), the previous step's (6), X = J M⁻¹ (6)
WORK_ROWS = 18
#: what :func:`osc_torques` returns: stepped, or refused (nothing written) for the command itself
#: (non-finite, x_d outside the reach, |ẋ_d| or |f_c| too large) or for |x_d − x|
STEPPED, REFUSED_COMMAND, REFUSED_OFFSET = 0, 1, 2

_F8_1D = numba.float64[::1]
_F8_2D = numba.float64[:, ::1]
_SIGNATURE = numba.int64(
    _F8_2D, _F8_1D, _F8_1D, _F8_1D, _F8_1D, _F8_1D, _F8_1D, _F8_1D, _F8_1D,
    numba.float64, numba.float64, numba.float64, numba.float64, numba.float64, numba.float64,
    numba.float64, numba.boolean, numba.boolean,
)


def pack_params(*, dt, max_speed, max_accel, MinvK, MinvD, Minv, gains, R_d, q_posture, q_lo, q_hi,
                v_soft, tau_max, limits) -> np.ndarray:
    """The constant parameter vector P of :func:`osc_torques` (SI units, see the ``P_*`` layout)."""
    P = np.zeros(P_SIZE)
    P[P_DT], P[P_MAX_SPEED], P[P_MAX_ACCEL] = dt, max_speed, max_accel
    P[P_MINV_K:P_MINV_K + 4] = np.asarray(MinvK, dtype=np.float64).ravel()
    P[P_MINV_D:P_MINV_D + 4] = np.asarray(MinvD, dtype=np.float64).ravel()
    P[P_MINV:P_MINV + 4] = np.asarray(Minv, dtype=np.float64).ravel()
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


@compiled(_SIGNATURE)
def osc_torques(work, q, qd, pos, xmat, bias, ctrl, P, out, xd0, xd1, vd0, vd1, f0, f1, z_d, has_prev, check):
    """Arm torques of one tick (module docstring), written to ``ctrl`` (7,) and ``out[6:13]``.

    work (18, nv): rows 0–5 this step's TCP Jacobian J (translation, rotation), rows 6–11 the
    previous step's (overwritten here with this step's), rows 12–17 X = J M⁻¹; q, qd (7,) arm
    joint positions [rad] and speeds [rad/s]; pos (3,) TCP position [m]; xmat (9,) TCP
    orientation, row-major; bias (7,) Coriolis + gravity [N·m]; P the parameters
    (:func:`pack_params`); out (13,) receives a_xy, x, ẋ and τ. Command: x_d = (xd0, xd1) [m],
    ẋ_d = (vd0, vd1) [m/s], f_c = (f0, f1) [N]; z_d the height to hold [m]; has_prev: rows 6–11
    hold a previous step. With ``check``, the command is first held to the limits in P (the
    checks of ``check_command_xy`` then ``check_offset_xy``, in that order) and a refused one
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
    jac12 = work[0:12]
    X = work[12:18]
    # v = J q̇ (0–5) and J_prev q̇ (6–11)
    v = np.empty(12)
    for i in range(12):
        s = 0.0
        for j in range(7):
            s += jac12[i, j] * qd[j]
        v[i] = s
    dt = P[P_DT]
    # Eq. 1 in the plane, then the speed and acceleration caps
    e0, e1 = xd0 - p0, xd1 - p1
    w0, w1 = vd0 - v[0], vd1 - v[1]
    a0 = (P[P_MINV_K] * e0 + P[P_MINV_K + 1] * e1 + P[P_MINV_D] * w0 + P[P_MINV_D + 1] * w1
          + P[P_MINV] * f0 + P[P_MINV + 1] * f1)
    a1 = (P[P_MINV_K + 2] * e0 + P[P_MINV_K + 3] * e1 + P[P_MINV_D + 2] * w0 + P[P_MINV_D + 3] * w1
          + P[P_MINV + 2] * f0 + P[P_MINV + 3] * f1)
    n0, n1 = v[0] + a0 * dt, v[1] + a1 * dt
    sp = math.hypot(n0, n1)
    if sp > P[P_MAX_SPEED]:
        s = P[P_MAX_SPEED] / sp
        a0, a1 = (n0 * s - v[0]) / dt, (n1 * s - v[1]) / dt
    an = math.hypot(a0, a1)
    if an > P[P_MAX_ACCEL]:
        a0, a1 = a0 * (P[P_MAX_ACCEL] / an), a1 * (P[P_MAX_ACCEL] / an)
    out[0], out[1], out[2], out[3], out[4], out[5] = a0, a1, p0, p1, v[0], v[1]
    # orientation error: the skew part of R_e = R_d Rᵀ, (R_e)_ij = Σ_k (R_d)_ik R_jk
    r = P_R_D
    e21 = (P[r + 6] * xmat[3] + P[r + 7] * xmat[4] + P[r + 8] * xmat[5]) - (P[r + 3] * xmat[6] + P[r + 4] * xmat[7] + P[r + 5] * xmat[8])
    e02 = (P[r] * xmat[6] + P[r + 1] * xmat[7] + P[r + 2] * xmat[8]) - (P[r + 6] * xmat[0] + P[r + 7] * xmat[1] + P[r + 8] * xmat[2])
    e10 = (P[r + 3] * xmat[0] + P[r + 4] * xmat[1] + P[r + 5] * xmat[2]) - (P[r] * xmat[3] + P[r + 1] * xmat[4] + P[r + 2] * xmat[5])
    K_R, D_R = 0.5 * P[P_K_R], P[P_D_R]
    a = np.empty(6)
    a[0], a[1] = a0, a1
    a[2] = P[P_K_Z] * (z_d - p2) - P[P_D_Z] * v[2]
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
    return STEPPED

