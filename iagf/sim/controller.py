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
        if not (math.isfinite(a[0]) and math.isfinite(a[1])):
            raise CommandRefused(f"{name} must be finite, got {a.tolist()}; the arm holds")
        out.append(a)
    xd, vd, fc = out
    r = math.hypot(xd[0], xd[1])
    if not limits.r_min <= r <= limits.r_max:
        raise CommandRefused(
            f"x_d={xd.tolist()} lies {r:.3f} m from the base, outside the reach [{limits.r_min}, {limits.r_max}] m; the arm holds"
        )
    if math.hypot(vd[0], vd[1]) > limits.max_speed:
        raise CommandRefused(f"|xd_dot|={math.hypot(vd[0], vd[1]):.3f} m/s exceeds {limits.max_speed} m/s; the arm holds")
    if math.hypot(fc[0], fc[1]) > limits.max_force:
        raise CommandRefused(f"|f_c|={math.hypot(fc[0], fc[1]):.1f} N exceeds {limits.max_force} N; the arm holds")
    return xd, vd, fc


def check_offset(x_d: NDArray[np.float64], x: NDArray[np.float64], limits: CommandLimits) -> None:
    """:class:`CommandRefused` if x_d lies more than ``limits.max_offset`` [m] from the TCP x."""
    dist = math.hypot(x_d[0] - x[0], x_d[1] - x[1])
    if dist > limits.max_offset:
        raise CommandRefused(
            f"x_d={x_d.tolist()} is {dist:.3f} m from the TCP, more than {limits.max_offset} m; the arm holds"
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
        self._jac = np.zeros((6, nv))
        self._X = np.zeros((6, nv))
        self._J_prev = np.zeros((6, 7))
        self._has_prev = False
        self._a = np.zeros(6)
        self._L = np.zeros((6, 6))
        self._F = np.zeros(6)
        self._F2 = np.zeros(6)
        self._tau0 = np.zeros(7)
        self._eye6 = gains.reg * np.eye(6)
        self._D6 = np.array([0.0, 0.0, gains.D_z, gains.D_R, gains.D_R, gains.D_R])
        self._law_coeffs = tuple(tuple(float(v) for v in A.ravel()) for A in (self.law.MinvK, self.law.MinvD, self.law.Minv))
        self._q_mid = 0.5 * (self.q_lo + self.q_hi)
        self._q_soft = 0.5 * (self.q_hi - self.q_lo) - gains.limit_margin
        self._v_soft = 0.95 * JOINT_VEL_LIMIT
        self.a_xy = (0.0, 0.0)  # last commanded planar acceleration (after the caps) [m/s²]
        self.tau = np.zeros(7)
        # the planar TCP state measured at the start of the last step [m], [m/s] (None before one)
        self.x_meas: NDArray[np.float64] | None = None
        self.xdot_meas: NDArray[np.float64] | None = None

    def reset(self) -> None:
        """Forget the previous Jacobian and measurement (after a state reset)."""
        self._has_prev = False
        self.x_meas = self.xdot_meas = None

    def compute(self, data, x_d, xd_dot, f_c) -> NDArray[np.float64]:
        """Arm torques τ (7,) [N·m] for the validated planar command; also written to ctrl.

        Torques beyond the URDF efforts are clamped by the motors' ``ctrlrange``
        (:data:`JOINT_TORQUE_LIMIT`); the returned τ is the clamped value.
        """
        mj = self._mj
        g = self.gains
        jac = self._jac
        site = self.site
        mj.mj_jacSite(self.model, data, jac[:3], jac[3:], site)
        J = jac[:, :7]
        qd = data.qvel[:7]
        q = data.qpos[:7]
        v6 = J @ qd
        pos = data.site_xpos[site]
        self.x_meas = pos[:2].copy()
        self.xdot_meas = v6[:2].copy()
        # Eq. 1 in the plane (coefficients of ImpedanceLaw as floats), then speed / accel caps.
        (k00, k01, k10, k11), (d00, d01, d10, d11), (m00, m01, m10, m11) = self._law_coeffs
        e0, e1 = float(x_d[0]) - float(pos[0]), float(x_d[1]) - float(pos[1])
        xd0, xd1 = float(v6[0]), float(v6[1])
        w0, w1 = float(xd_dot[0]) - xd0, float(xd_dot[1]) - xd1
        f0, f1 = float(f_c[0]), float(f_c[1])
        a0 = k00 * e0 + k01 * e1 + d00 * w0 + d01 * w1 + m00 * f0 + m01 * f1
        a1 = k10 * e0 + k11 * e1 + d10 * w0 + d11 * w1 + m10 * f0 + m11 * f1
        dt = self.dt
        n0, n1 = xd0 + a0 * dt, xd1 + a1 * dt
        sp = math.hypot(n0, n1)
        if sp > self.max_speed:
            s = self.max_speed / sp
            a0, a1 = (n0 * s - xd0) / dt, (n1 * s - xd1) / dt
        an = math.hypot(a0, a1)
        if an > PANDA_MAX_ACCEL:
            a0, a1 = a0 * (PANDA_MAX_ACCEL / an), a1 * (PANDA_MAX_ACCEL / an)
        self.a_xy = (a0, a1)
        # Height and orientation hold.
        R = data.site_xmat[site]  # row-major 3×3 of the TCP
        Re = self.R_d @ R.reshape(3, 3).T
        K_R = 0.5 * g.K_R
        a = self._a
        a[0] = a0
        a[1] = a1
        a[2] = g.K_z * (self.z_d - float(pos[2]))
        a[3] = K_R * float(Re[2, 1] - Re[1, 2])
        a[4] = K_R * float(Re[0, 2] - Re[2, 0])
        a[5] = K_R * float(Re[1, 0] - Re[0, 1])
        a -= self._D6 * v6
        # − J̇ q̇ by differencing the Jacobian of the previous step.
        if self._has_prev:
            a -= (v6 - self._J_prev @ qd) * (1.0 / dt)
        self._has_prev = True
        np.copyto(self._J_prev, J)
        # X = J M⁻¹ (rows) from the factorised inertia of this step; Λ⁻¹ = J M⁻¹ Jᵀ + λI.
        mj.mj_solveM(self.model, data, self._X, jac)
        X = self._X[:, :7]
        L = self._L
        np.matmul(J, X.T, out=L)
        L += self._eye6
        mj.mju_cholFactor(L, 0.0)
        tau0 = self._tau0
        np.subtract(self.q_posture, q, out=tau0)
        tau0 *= g.K_n
        tau0 -= g.D_n * qd
        F = self._F
        F2 = self._F2
        mj.mju_cholSolve(F, L, a)
        mj.mju_cholSolve(F2, L, X @ tau0)
        F -= F2
        tau = J.T @ F
        tau += tau0
        tau += data.qfrc_bias[:7]
        # Joint position limits (spring inside the margin) and joint speed limits (damping).
        if (np.abs(q - self._q_mid) > self._q_soft).any():
            m_ = g.limit_margin
            tau += g.limit_k * (np.maximum(m_ - (q - self.q_lo), 0.0) - np.maximum(m_ - (self.q_hi - q), 0.0))
        if (np.abs(qd) > self._v_soft).any():
            tau -= 20.0 * np.sign(qd) * np.maximum(np.abs(qd) - self._v_soft, 0.0)
        np.minimum(tau, JOINT_TORQUE_LIMIT, out=tau)
        np.maximum(tau, -JOINT_TORQUE_LIMIT, out=tau)
        data.ctrl[:7] = tau
        self.tau = tau
        return tau
