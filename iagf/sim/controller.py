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
    x_d: ArrayLike, xd_dot: ArrayLike, f_c: ArrayLike, x: NDArray[np.float64], limits: CommandLimits
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The command as three (2,) float arrays, or :class:`CommandRefused` saying what is wrong."""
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
    dx, dy = xd[0] - x[0], xd[1] - x[1]
    if math.hypot(dx, dy) > limits.max_offset:
        raise CommandRefused(
            f"x_d={xd.tolist()} is {math.hypot(dx, dy):.3f} m from the TCP, more than {limits.max_offset} m; the arm holds"
        )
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
        self._J_prev = None
        self._a = np.zeros(6)
        self._rhs = np.zeros((6, 2))
        self._eye6 = gains.reg * np.eye(6)
        self.a_xy = np.zeros(2)  # last commanded planar acceleration (after the caps) [m/s²]
        self.tau = np.zeros(7)

    def reset(self) -> None:
        self._J_prev = None

    def compute(self, data, x_d, xd_dot, f_c) -> NDArray[np.float64]:
        """Arm torques τ (7,) [N·m] for the validated planar command; also written to ctrl."""
        mj = self._mj
        g = self.gains
        jac = self._jac
        mj.mj_jacSite(self.model, data, jac[:3], jac[3:], self.site)
        J = jac[:, :7]
        qd = data.qvel[:7]
        q = data.qpos[:7]
        v6 = J @ qd
        pos = data.site_xpos[self.site]
        x = pos[:2]
        x_dot = v6[:2]
        # Eq. 1 in the plane, then speed and acceleration caps.
        a_xy = self.law(x_d, x, xd_dot, x_dot, f_c)
        v_next = x_dot + a_xy * self.dt
        sp = math.hypot(v_next[0], v_next[1])
        if sp > self.max_speed:
            a_xy = (v_next * (self.max_speed / sp) - x_dot) / self.dt
        an = math.hypot(a_xy[0], a_xy[1])
        if an > PANDA_MAX_ACCEL:
            a_xy = a_xy * (PANDA_MAX_ACCEL / an)
        self.a_xy = a_xy
        a = self._a
        a[:2] = a_xy
        a[2] = g.K_z * (self.z_d - pos[2]) - g.D_z * v6[2]
        Re = self.R_d @ data.site_xmat[self.site].reshape(3, 3).T
        a[3] = g.K_R * 0.5 * (Re[2, 1] - Re[1, 2]) - g.D_R * v6[3]
        a[4] = g.K_R * 0.5 * (Re[0, 2] - Re[2, 0]) - g.D_R * v6[4]
        a[5] = g.K_R * 0.5 * (Re[1, 0] - Re[0, 1]) - g.D_R * v6[5]
        if self._J_prev is not None:
            a -= (J - self._J_prev) @ qd / self.dt  # J̇ q̇ by differencing
            self._J_prev[:] = J
        else:
            self._J_prev = J.copy()
        # X = J M⁻¹ (rows), using the factorised inertia of this step.
        mj.mj_solveM(self.model, data, self._X, jac)
        X = self._X[:, :7]
        Linv = J @ X.T + self._eye6
        tau0 = g.K_n * (self.q_posture - q) - g.D_n * qd
        rhs = self._rhs
        rhs[:, 0] = a
        rhs[:, 1] = X @ tau0
        S = np.linalg.solve(Linv, rhs)
        tau = J.T @ (S[:, 0] - S[:, 1]) + tau0 + data.qfrc_bias[:7]
        # Joint position limits: a spring inside the margin.
        lo = q - self.q_lo
        hi = self.q_hi - q
        if lo.min() < g.limit_margin or hi.min() < g.limit_margin:
            tau += g.limit_k * (np.clip(g.limit_margin - lo, 0, None) - np.clip(g.limit_margin - hi, 0, None))
        # Joint velocity limits: damp speeds above 95 %.
        over = np.abs(qd) - 0.95 * JOINT_VEL_LIMIT
        if over.max() > 0:
            tau -= 20.0 * np.sign(qd) * np.clip(over, 0, None)
        np.clip(tau, -JOINT_TORQUE_LIMIT, JOINT_TORQUE_LIMIT, out=tau)
        data.ctrl[:7] = tau
        self.tau = tau
        return tau
