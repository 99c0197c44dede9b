"""Operational-space computed-torque control of the simulated Panda, at the 1 kHz physics rate.

Task (6-D, world frame, TCP site ``tcp``):

* in the desk plane (x, y): the paper's Eq. 1 gives the commanded acceleration
  ``ẍ_d = M⁻¹(K(x_d − x) + D(ẋ_d − ẋ) + f_c)`` (:func:`iagf.control.impedance_acceleration`,
  M, K, D from :class:`iagf.config.IAGFConfig`), then limited by the Cartesian speed cap
  (``IAGFConfig.max_speed``) and the Panda's 13 m/s² Cartesian acceleration limit;
* height z and orientation (tool down) are held stiffly:
  ``a_z = K_z(z_d − z) − D_z ż``, ``α = K_R e_R − D_R ω`` with e_R the rotation vector from the
  current to the desired orientation.

Torque (Khatib's operational-space formulation; M(q) joint inertia, h = Coriolis + gravity)::

    Λ = (J M⁻¹ Jᵀ + λI)⁻¹,   τ = Jᵀ Λ (a − J̇ q̇) + h + Nᵀ τ_0,   Nᵀ = I − Jᵀ Λ J M⁻¹
    τ_0 = K_n (q_posture − q) − D_n q̇      (null-space posture task)

with J the 6×7 TCP Jacobian. The loop uses MuJoCo's own quantities of the current step
(``mj_jacSite``, ``mj_solveM`` on the factorised inertia, ``qfrc_bias``) and pre-allocated
buffers; Eq. 1 is evaluated in the pre-validated form :class:`ImpedanceLaw` (identical to
:func:`iagf.control.impedance_acceleration`, which validates its inputs on every call and
costs ~60 µs — longer than the whole 1 ms tick budget of ~50 µs).

Limits (GUIDE §3 safety facts): joint torques are clipped to the URDF efforts (87 / 12 N·m);
near a joint position limit a spring pushes back; joint speeds above 95 % of the URDF limits
(2.175 / 2.61 rad/s) are damped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from operator import sub as _sub

import numpy as np
from numpy.typing import ArrayLike, NDArray

from iagf.config import IAGFConfig
from iagf.control import as_matrix
from iagf.errors import CommandRefused, IAGFError

#: The Panda's Cartesian translational acceleration limit [m/s²] (libfranka).
PANDA_MAX_ACCEL = 13.0
#: The Panda's Cartesian translational speed limit [m/s] (libfranka); ẋ_d above it is refused.
PANDA_MAX_SPEED = 1.7
#: Joint velocity limits [rad/s] and torque limits [N·m] (URDF / libfranka).
JOINT_VEL_LIMIT = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])
JOINT_TORQUE_LIMIT = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])


class ImpedanceLaw:
    """Eq. 1 with M, K, D validated once: ``ẍ_d = M⁻¹(K(x_d − x) + D(ẋ_d − ẋ) + f_c)`` [m/s²]."""

    def __init__(self, M: ArrayLike, K: ArrayLike, D: ArrayLike, *, dim: int = 2) -> None:
        M_ = as_matrix("M", M, dim)
        if not np.allclose(M_, M_.T):
            raise IAGFError("M must be symmetric")
        try:
            np.linalg.cholesky(M_)
        except np.linalg.LinAlgError as exc:
            raise IAGFError("M must be positive definite") from exc
        Minv = np.linalg.inv(M_)
        self.MinvK = Minv @ as_matrix("K", K, dim)
        self.MinvD = Minv @ as_matrix("D", D, dim)
        self.Minv = Minv

    def __call__(self, x_d, x, xd_dot, x_dot, f_c) -> NDArray[np.float64]:
        return self.MinvK @ (x_d - x) + self.MinvD @ (xd_dot - x_dot) + self.Minv @ f_c


@dataclass(frozen=True)
class HoldGains:
    """Gains of the stiff height / orientation hold and of the null-space posture task.

    K_z [1/s²], D_z [1/s] act on the TCP height; K_R [1/s²], D_R [1/s] on orientation; K_n
    [N·m/rad], D_n [N·m·s/rad] on the posture; reg λ regularises Λ near singularities.
    """

    K_z: float = 2500.0
    D_z: float = 100.0
    K_R: float = 2500.0
    D_R: float = 100.0
    K_n: float = 10.0
    D_n: float = 2.0
    reg: float = 1e-4
    limit_margin: float = 0.1  # [rad] where the joint-limit spring starts
    limit_k: float = 200.0  # [N·m/rad]


@dataclass(frozen=True)
class CommandLimits:
    """What a planar command may be before it is refused (:class:`CommandRefused`).

    max_offset: |x_d − x| [m]; max_speed: |ẋ_d| [m/s] (the Panda's limit — commanded *motion*
    is capped at IAGFConfig.max_speed); max_force: |f_c| [N]; reach: x_d must lie at a planar
    distance in [r_min, r_max] from the base [m].
    """

    max_offset: float = 0.3
    max_speed: float = PANDA_MAX_SPEED
    max_force: float = 100.0
    r_min: float = 0.15
    r_max: float = 0.85


def validate_command(
    x_d: ArrayLike, xd_dot: ArrayLike, f_c: ArrayLike, limits: CommandLimits
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The command as three (2,) float arrays, or :class:`CommandRefused` saying what is wrong.

    Checks shape, finiteness, |ẋ_d| and |f_c| and that x_d lies within the reach annulus;
    :func:`check_offset` checks |x_d − x| once the TCP position of the step is known.
    """
    out = []
    for name, v in (("x_d", x_d), ("xd_dot", xd_dot), ("f_c", f_c)):
        try:
            a = np.asarray(v, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise CommandRefused(f"{name} must be a numeric (2,) vector, got {v!r}; the arm holds") from exc
        if a.shape != (2,):
            raise CommandRefused(f"{name} must have shape (2,) in the desk plane, got {a.shape}; the arm holds")
        out.append(a)
    xd, vd, fc = out
    check_command_xy(*xd.tolist(), *vd.tolist(), *fc.tolist(), limits)
    return xd, vd, fc


def check_command_xy(
    x0: float, x1: float, v0: float, v1: float, f0: float, f1: float, limits: CommandLimits
) -> None:
    """The checks of :func:`validate_command` on a command given as six Python floats.

    x_d = (x0, x1) [m], ẋ_d = (v0, v1) [m/s], f_c = (f0, f1) [N]: each finite, x_d within the
    reach annulus, |ẋ_d| and |f_c| within ``limits``; else :class:`CommandRefused`. The 1 kHz
    loop of :class:`iagf.trial.Trial` calls this directly (no arrays to build per tick).
    """
    for name, a, b in (("x_d", x0, x1), ("xd_dot", v0, v1), ("f_c", f0, f1)):
        if not (math.isfinite(a) and math.isfinite(b)):
            raise CommandRefused(f"{name} must be finite, got {[a, b]}; the arm holds")
    r = math.hypot(x0, x1)
    if not limits.r_min <= r <= limits.r_max:
        raise CommandRefused(
            f"x_d={[x0, x1]} lies {r:.3f} m from the base, outside the reach [{limits.r_min}, {limits.r_max}] m; the arm holds"
        )
    if math.hypot(v0, v1) > limits.max_speed:
        raise CommandRefused(f"|xd_dot|={math.hypot(v0, v1):.3f} m/s exceeds {limits.max_speed} m/s; the arm holds")
    if math.hypot(f0, f1) > limits.max_force:
        raise CommandRefused(f"|f_c|={math.hypot(f0, f1):.1f} N exceeds {limits.max_force} N; the arm holds")


def check_offset(x_d: NDArray[np.float64], x: NDArray[np.float64], limits: CommandLimits) -> None:
    """:class:`CommandRefused` if x_d lies more than ``limits.max_offset`` [m] from the TCP x."""
    check_offset_xy(float(x_d[0]), float(x_d[1]), float(x[0]), float(x[1]), limits)


def check_offset_xy(xd0: float, xd1: float, x0: float, x1: float, limits: CommandLimits) -> None:
    """:func:`check_offset` on floats: x_d = (xd0, xd1), x = (x0, x1) [m]."""
    dist = math.hypot(xd0 - x0, xd1 - x1)
    if dist > limits.max_offset:
        raise CommandRefused(
            f"x_d={[xd0, xd1]} is {dist:.3f} m from the TCP, more than {limits.max_offset} m; the arm holds"
        )


class OperationalSpaceController:
    """Computes the seven arm torques of one 1 ms tick from MuJoCo data (module docstring).

    Call :meth:`compute` after ``mj_step1`` (positions/velocities, inertia and bias of the
    current step are then up to date) and before ``mj_step2``.
    """

    def __init__(
        self,
        model,
        *,
        config: IAGFConfig = IAGFConfig(),
        z_d: float,
        R_d: ArrayLike,
        q_posture: ArrayLike,
        gains: HoldGains = HoldGains(),
    ) -> None:
        import mujoco

        self._mj = mujoco
        self.model = model
        self.config = config
        self.gains = gains
        self.law = ImpedanceLaw(config.M, config.K, config.D)
        self.max_speed = config.max_speed
        self.z_d = float(z_d)
        self.R_d = np.array(R_d, dtype=np.float64)
        self.q_posture = np.array(q_posture, dtype=np.float64)
        self.site = model.site("tcp").id
        nv = model.nv
        self.nv = nv
        self.dt = model.opt.timestep
        self.arm_dof = np.array([model.joint(f"panda_joint{i}").dofadr[0] for i in range(1, 8)])
        self.arm_qpos = np.array([model.joint(f"panda_joint{i}").qposadr[0] for i in range(1, 8)])
        assert np.array_equal(self.arm_dof, np.arange(7)) and np.array_equal(self.arm_qpos, np.arange(7))
        self.q_lo = model.jnt_range[:7, 0].copy()
        self.q_hi = model.jnt_range[:7, 1].copy()
        # rows 0–5: the TCP Jacobian of this step (0–2 translation, 3–5 rotation); 6–11: the last step's
        self._jac12 = np.zeros((12, nv))
        self._jp, self._jr = self._jac12[0:3], self._jac12[3:6]
        self._jac6, self._jac_prev = self._jac12[:6], self._jac12[6:]
        self._J12, self._J = self._jac12[:, :7], self._jac12[:6, :7]
        self._JT = self._J.T
        self._X = np.zeros((6, nv))
        self._X7 = self._X[:, :7]
        self._X7T = self._X7.T
        self._has_prev = False
        self._L = np.zeros((6, 6))
        self._F = np.zeros(6)
        self._rhs = np.zeros(6)
        self._eye6 = gains.reg * np.eye(6)
        self._data = None
        self._R_d_key: object = None
        self._R_d_cache: tuple = ()
        self._meas: tuple[float, float, float, float] | None = None
        self._law_coeffs = tuple(tuple(float(v) for v in A.ravel()) for A in (self.law.MinvK, self.law.MinvD, self.law.Minv))
        # the joint-limit spring acts outside [q_lo + margin, q_hi − margin]; the speed damping above 95 %
        self._lo_soft = (self.q_lo + gains.limit_margin).tolist()
        self._hi_soft = (self.q_hi - gains.limit_margin).tolist()
        self._v_soft = 0.95 * JOINT_VEL_LIMIT
        self._v_soft_l = self._v_soft.tolist()
        self._q_posture_l = self.q_posture.tolist()
        self.a_xy = (0.0, 0.0)  # last commanded planar acceleration (after the caps) [m/s²]
        self.tau = np.zeros(7)

    def reset(self) -> None:
        """Forget the previous Jacobian and measurement (after a state reset)."""
        self._has_prev = False
        self._meas = None

    # the planar TCP state measured at the start of the last step [m], [m/s] (None before one)
    @property
    def x_meas(self) -> NDArray[np.float64] | None:
        return None if self._meas is None else np.array(self._meas[:2])

    @property
    def xdot_meas(self) -> NDArray[np.float64] | None:
        return None if self._meas is None else np.array(self._meas[2:])

    def _R_d_rows(self) -> tuple:
        """R_d's rows as Python floats (recomputed only when R_d is replaced)."""
        R_d = self.R_d
        if self._R_d_key is not R_d:
            self._R_d_key = R_d
            self._R_d_cache = tuple(tuple(row) for row in R_d.tolist())
        return self._R_d_cache

    def _bind(self, data) -> None:
        """Cache views into ``data``'s arrays (their memory lives as long as ``data``)."""
        self._data = data
        site = self.site
        self._q = data.qpos[:7]
        self._qd = data.qvel[:7]
        self._pos = data.site_xpos[site]
        self._Rt = data.site_xmat[site].reshape(3, 3).T
        self._xmat = data.site_xmat[site]
        self._bias = data.qfrc_bias[:7]
        self._ctrl = data.ctrl[:7]

    def compute(self, data, x_d, xd_dot, f_c) -> NDArray[np.float64]:
        """Arm torques τ (7,) [N·m] for the validated planar command; also written to ctrl.

        Torques beyond the URDF efforts are clamped by the motors' ``ctrlrange``
        (:data:`JOINT_TORQUE_LIMIT`); the returned τ is the clamped value.
        """
        return self.compute_xy(data, float(x_d[0]), float(x_d[1]), float(xd_dot[0]), float(xd_dot[1]),
                               float(f_c[0]), float(f_c[1]))

    def compute_xy(self, data, xd0: float, xd1: float, vd0: float, vd1: float, f0: float, f1: float):
        """:meth:`compute` with the validated command as six floats: x_d [m], ẋ_d [m/s], f_c [N].

        Written for the 1 kHz budget (few numpy calls; 6- and 2-vectors as Python floats):
        Λ(a − J̇q̇) + (the null-space term) is solved in one Cholesky solve,
        F = Λ(a − J̇q̇ − J M⁻¹ τ_0), τ = Jᵀ F + τ_0 + h, which equals the module docstring's
        τ = Jᵀ Λ (a − J̇q̇) + h + (I − Jᵀ Λ J M⁻¹) τ_0.
        """
        mj = self._mj
        if data is not self._data:
            self._bind(data)
        g = self.gains
        mj.mj_jacSite(self.model, data, self._jp, self._jr, self.site)
        qd = self._qd
        # v6 = J q̇ (rows 0–5) and J_prev q̇ (rows 6–11) in one product
        vl = (self._J12 @ qd).tolist()
        p0, p1, p2 = self._pos.tolist()
        xv0, xv1 = vl[0], vl[1]
        self._meas = (p0, p1, xv0, xv1)
        # Eq. 1 in the plane (coefficients of ImpedanceLaw as floats), then speed / accel caps.
        (k00, k01, k10, k11), (d00, d01, d10, d11), (m00, m01, m10, m11) = self._law_coeffs
        e0, e1 = xd0 - p0, xd1 - p1
        w0, w1 = vd0 - xv0, vd1 - xv1
        a0 = k00 * e0 + k01 * e1 + d00 * w0 + d01 * w1 + m00 * f0 + m01 * f1
        a1 = k10 * e0 + k11 * e1 + d10 * w0 + d11 * w1 + m10 * f0 + m11 * f1
        dt = self.dt
        n0, n1 = xv0 + a0 * dt, xv1 + a1 * dt
        sp = math.hypot(n0, n1)
        if sp > self.max_speed:
            s = self.max_speed / sp
            a0, a1 = (n0 * s - xv0) / dt, (n1 * s - xv1) / dt
        an = math.hypot(a0, a1)
        if an > PANDA_MAX_ACCEL:
            a0, a1 = a0 * (PANDA_MAX_ACCEL / an), a1 * (PANDA_MAX_ACCEL / an)
        self.a_xy = (a0, a1)
        # Height and orientation hold: e_R from R_e = R_d Rᵀ (its skew part), minus damping.
        # the skew part of R_e: (R_e)_ij = Σ_k (R_d)_ik R_jk, R row-major in site_xmat
        (d0, d1, d2), (d3, d4, d5), (d6, d7, d8) = self._R_d_rows()
        R0, R1, R2, R3, R4, R5, R6, R7, R8 = self._xmat.tolist()
        e21_12 = (d6 * R3 + d7 * R4 + d8 * R5) - (d3 * R6 + d4 * R7 + d5 * R8)
        e02_20 = (d0 * R6 + d1 * R7 + d2 * R8) - (d6 * R0 + d7 * R1 + d8 * R2)
        e10_01 = (d3 * R0 + d4 * R1 + d5 * R2) - (d0 * R3 + d1 * R4 + d2 * R5)
        K_R = 0.5 * g.K_R
        D_z, D_R = g.D_z, g.D_R
        a2 = g.K_z * (self.z_d - p2) - D_z * vl[2]
        a3 = K_R * e21_12 - D_R * vl[3]
        a4 = K_R * e02_20 - D_R * vl[4]
        a5 = K_R * e10_01 - D_R * vl[5]
        # − J̇ q̇ by differencing the Jacobian of the previous step.
        if self._has_prev:
            inv = 1.0 / dt
            a0 -= (xv0 - vl[6]) * inv
            a1 -= (xv1 - vl[7]) * inv
            a2 -= (vl[2] - vl[8]) * inv
            a3 -= (vl[3] - vl[9]) * inv
            a4 -= (vl[4] - vl[10]) * inv
            a5 -= (vl[5] - vl[11]) * inv
        self._has_prev = True
        np.copyto(self._jac_prev, self._jac6)
        # X = J M⁻¹ (rows) from the factorised inertia of this step; Λ⁻¹ = J M⁻¹ Jᵀ + λI.
        mj.mj_solveM(self.model, data, self._X, self._jac6)
        L = self._L
        np.matmul(self._J, self._X7T, out=L)
        L += self._eye6
        mj.mju_cholFactor(L, 0.0)
        # τ_0 = K_n (q_posture − q) − D_n q̇ (null-space posture task)
        ql = self._q.tolist()
        qdl = qd.tolist()
        K_n, D_n = g.K_n, g.D_n
        tau0 = np.array([K_n * (qp - qi) - D_n * vi for qp, qi, vi in zip(self._q_posture_l, ql, qdl)])
        rhs = self._rhs
        rhs[:] = (a0, a1, a2, a3, a4, a5)
        rhs -= self._X7 @ tau0
        F = self._F
        mj.mju_cholSolve(F, L, rhs)
        tau = self._JT @ F
        tau += tau0 + self._bias
        # Joint position limits (spring inside the margin) and joint speed limits (damping).
        if min(map(_sub, ql, self._lo_soft)) < 0.0 or max(map(_sub, ql, self._hi_soft)) > 0.0:
            q = self._q
            m_ = g.limit_margin
            tau += g.limit_k * (np.maximum(m_ - (q - self.q_lo), 0.0) - np.maximum(m_ - (self.q_hi - q), 0.0))
        if max(map(_sub, map(abs, qdl), self._v_soft_l)) > 0.0:
            tau -= 20.0 * np.sign(qd) * np.maximum(np.abs(qd) - self._v_soft, 0.0)
        np.minimum(tau, JOINT_TORQUE_LIMIT, out=tau)
        np.maximum(tau, -JOINT_TORQUE_LIMIT, out=tau)
        np.copyto(self._ctrl, tau)
        self.tau = tau
        return tau
