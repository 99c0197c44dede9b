"""Operational-space computed-torque control of the simulated Panda, at the 1 kHz physics rate.

Task (6-D, world frame, TCP site ``tcp``):

* in the desk plane (x, y): the paper's Eq. 1 gives the commanded acceleration
  ``ẍ_d = M⁻¹(K(x_d − x) + D(ẋ_d − ẋ) + f_c)`` (:func:`iagf.control.impedance_acceleration`,
  M, K, D from :class:`iagf.config.IAGFConfig`), then limited by the Cartesian speed cap
  (``IAGFConfig.max_speed``) and the Panda's 13 m/s² Cartesian acceleration limit;
* height z and orientation (tool down) are held stiffly:
  ``a_z = K_z(z_d − z) − D_z ż``, ``α = K_R e_R − D_R ω`` with e_R the rotation vector from the
  current to the desired orientation.

In the 3-D mode (``OperationalSpaceController(dims=3)``) Eq. 1 acts on x, y and z alike —
``a = M⁻¹(K(x_d − x) + D(ẋ_d − ẋ) + f_c)`` with M, K, D of IAGFConfig per axis, the speed and
acceleration caps on the 3-vector — and only the orientation stays held; while the grasp
primitive runs it holds the height it commands stiffly, as in the plane.

Torque (Khatib's operational-space formulation; M(q) joint inertia, h = Coriolis + gravity)::

    Λ = (J M⁻¹ Jᵀ + λI)⁻¹,   τ = Jᵀ Λ (a − J̇ q̇) + h + Nᵀ τ_0,   Nᵀ = I − Jᵀ Λ J M⁻¹
    τ_0 = K_n (q_posture − q) − D_n q̇      (null-space posture task)

with J the 6×7 TCP Jacobian. The loop uses MuJoCo's own quantities of the current step
(``mj_jacSite``, ``mj_solveM`` on the factorised inertia, ``qfrc_bias``); the law runs compiled
(:mod:`iagf.sim.osc_kernel`, numba), with Eq. 1 in the pre-validated form of
:class:`ImpedanceLaw` (identical to :func:`iagf.control.impedance_acceleration`, which validates
its inputs on every call). A whole tick — ``mj_step1``, J, M⁻¹, the law, ``mj_step2`` — is one
compiled call (``_step_xy``, :func:`iagf.sim.osc_kernel.osc_step`); :meth:`~OperationalSpaceController.compute`
is the law alone, between the caller's own ``mj_step1`` and ``mj_step2``.

Limits: joint torques are clipped to the URDF efforts (87 / 12 N·m); near a joint position
limit a spring pushes back; joint speeds above 95 % of the URDF limits (2.175 / 2.61 rad/s) are
damped.

Public API: arrays (:func:`validate_command`, :func:`check_offset`,
:meth:`OperationalSpaceController.compute`). The float forms of the same checks and of the
torque call (``_check_command_xy``, ``_compute_xy``, …) are private to :mod:`iagf.sim`: the
arm's 1 kHz step calls them with the command as Python floats.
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
    """What a command may be before it is refused (:class:`CommandRefused`).

    max_offset: |x_d − x| [m]; max_speed: |ẋ_d| [m/s] (the Panda's limit — commanded *motion*
    is capped at IAGFConfig.max_speed); max_force: |f_c| [N]; reach: x_d must lie at a planar
    distance in [r_min, r_max] from the base [m] (in 3-D: its horizontal distance from the
    base's z axis); z_range: (z_min, z_max), the absolute TCP heights above the desk top [m] a
    3-D x_d may have — from just above the desk (2 cm: the fingertip pads reach 9.5 mm below
    the TCP) to 0.6 m, above every shelf and the 3-D workspace volume, below the stretched arm.
    The norms are 2-D for a planar command and 3-D for a 3-D one.
    """

    max_offset: float = 0.3
    max_speed: float = PANDA_MAX_SPEED
    max_force: float = 100.0
    r_min: float = 0.15
    r_max: float = 0.85
    z_range: tuple[float, float] = (0.02, 0.60)

    def __post_init__(self) -> None:
        try:
            lo, hi = (float(v) for v in self.z_range)
        except (TypeError, ValueError) as exc:
            raise IAGFError(f"CommandLimits.z_range must be (z_min, z_max) [m], got {self.z_range!r}") from exc
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise IAGFError(f"CommandLimits.z_range must be finite with z_min < z_max [m], got {self.z_range!r}")


def validate_command(
    x_d: ArrayLike, xd_dot: ArrayLike, f_c: ArrayLike, limits: CommandLimits, *, dims: int = 2
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The command as three (dims,) float arrays, or :class:`CommandRefused` saying what is wrong.

    x_d [m], ẋ_d [m/s], f_c [N]; ``dims`` 2 (the desk plane, x and y) or 3 (x, y, z). Checks
    shape, finiteness, that x_d lies within the reach annulus (and, in 3-D, its z within
    ``limits.z_range``), |ẋ_d| and |f_c| (norms of ``dims`` components); :func:`check_offset`
    checks |x_d − x| once the TCP position of the step is known.
    """
    if dims not in (2, 3):
        raise IAGFError(f"validate_command: dims must be 2 or 3, got {dims!r}")
    where = "in the desk plane" if dims == 2 else "(x, y, z) in 3-D"
    out = []
    for name, v in (("x_d", x_d), ("xd_dot", xd_dot), ("f_c", f_c)):
        try:
            a = np.asarray(v, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise CommandRefused(f"{name} must be a numeric ({dims},) vector, got {v!r}; the arm holds") from exc
        if a.shape != (dims,):
            raise CommandRefused(f"{name} must have shape ({dims},) {where}, got {a.shape}; the arm holds")
        out.append(a)
    xd, vd, fc = out
    if dims == 2:
        _check_command_xy(*xd.tolist(), *vd.tolist(), *fc.tolist(), limits)
    else:
        _check_command_xyz(*xd.tolist(), *vd.tolist(), *fc.tolist(), limits)
    return xd, vd, fc


def check_offset(x_d: ArrayLike, x: ArrayLike, limits: CommandLimits) -> None:
    """:class:`CommandRefused` if x_d lies more than ``limits.max_offset`` [m] from the TCP x.

    x_d, x: (2,) in the desk plane or (3,) in space [m], both of one length (the norm's).
    """
    xd = np.asarray(x_d, dtype=np.float64)
    xp = np.asarray(x, dtype=np.float64)
    if xd.shape != xp.shape or xd.shape not in ((2,), (3,)):
        raise IAGFError(f"check_offset: x_d and x must both be (2,) or (3,), got {xd.shape} and {xp.shape}")
    if xd.shape == (2,):
        _check_offset_xy(*xd.tolist(), *xp.tolist(), limits)
    else:
        _check_offset_xyz(*xd.tolist(), *xp.tolist(), limits)


def _check_command_xy(
    x0: float, x1: float, v0: float, v1: float, f0: float, f1: float, limits: CommandLimits
) -> None:
    """The checks of :func:`validate_command` on a planar command given as six Python floats.

    x_d = (x0, x1) [m], ẋ_d = (v0, v1) [m/s], f_c = (f0, f1) [N]: each finite, x_d within the
    reach annulus, |ẋ_d| and |f_c| within ``limits``; else :class:`CommandRefused`.
    """
    if not math.isfinite(x0 + x1 + v0 + v1 + f0 + f1):  # one test per tick; which one, below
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


def _check_command_xyz(
    x0: float, x1: float, x2: float, v0: float, v1: float, v2: float, f0: float, f1: float, f2: float,
    limits: CommandLimits,
) -> None:
    """The checks of a 3-D command given as nine Python floats, in this order: each finite;
    x_d = (x0, x1, x2) [m] within the reach annulus (horizontal distance from the base's axis)
    and x2 within ``limits.z_range``; |ẋ_d| [m/s] and |f_c| [N] (3-D norms) within ``limits``;
    else :class:`CommandRefused`. The compiled kernel (:func:`iagf.sim.osc_kernel.osc_torques3`)
    does the same arithmetic (norms as √(Σ c²)), so both refuse the same commands.
    """
    if not math.isfinite(x0 + x1 + x2 + v0 + v1 + v2 + f0 + f1 + f2):
        for name, c in (("x_d", (x0, x1, x2)), ("xd_dot", (v0, v1, v2)), ("f_c", (f0, f1, f2))):
            if not all(math.isfinite(a) for a in c):
                raise CommandRefused(f"{name} must be finite, got {list(c)}; the arm holds")
    r = math.hypot(x0, x1)
    if not limits.r_min <= r <= limits.r_max:
        raise CommandRefused(
            f"x_d={[x0, x1, x2]} lies {r:.3f} m from the base's axis, outside the reach "
            f"[{limits.r_min}, {limits.r_max}] m; the arm holds"
        )
    z_lo, z_hi = limits.z_range
    if not z_lo <= x2 <= z_hi:
        raise CommandRefused(f"x_d's z={x2:.3f} m lies outside z_range [{z_lo}, {z_hi}] m; the arm holds")
    speed = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    if speed > limits.max_speed:
        raise CommandRefused(f"|xd_dot|={speed:.3f} m/s exceeds {limits.max_speed} m/s; the arm holds")
    force = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
    if force > limits.max_force:
        raise CommandRefused(f"|f_c|={force:.1f} N exceeds {limits.max_force} N; the arm holds")


def _check_offset_xy(xd0: float, xd1: float, x0: float, x1: float, limits: CommandLimits) -> None:
    """:func:`check_offset` on floats: x_d = (xd0, xd1), x = (x0, x1) [m]."""
    dist = math.hypot(xd0 - x0, xd1 - x1)
    if dist > limits.max_offset:
        raise CommandRefused(
            f"x_d={[xd0, xd1]} is {dist:.3f} m from the TCP, more than {limits.max_offset} m; the arm holds"
        )


def _check_offset_xyz(xd0: float, xd1: float, xd2: float, x0: float, x1: float, x2: float,
                      limits: CommandLimits) -> None:
    """:func:`check_offset` on floats: x_d = (xd0, xd1, xd2), x = (x0, x1, x2) [m] (3-D norm)."""
    e0, e1, e2 = xd0 - x0, xd1 - x1, xd2 - x2
    dist = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    if dist > limits.max_offset:
        raise CommandRefused(
            f"x_d={[xd0, xd1, xd2]} is {dist:.3f} m from the TCP, more than {limits.max_offset} m; the arm holds"
        )


class OperationalSpaceController:
    """Computes the seven arm torques of one 1 ms tick from MuJoCo data (module docstring).

    Call :meth:`compute` after ``mj_step1`` (positions/velocities, inertia and bias of the
    current step are then up to date) and before ``mj_step2``. ``dims`` 2 (the planar law, the
    height held at :attr:`z_d`) or 3 (Eq. 1 on x, y and z); commands, :attr:`acceleration` and
    :meth:`measured_state` have ``dims`` components. The gains, R_d, q_posture and the command
    ``limits`` are fixed at construction (they are compiled into the kernel's parameters; R_d
    and q_posture are read-only arrays); z_d may change at every tick (the grasp primitive
    lowers it).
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
        limits: CommandLimits = CommandLimits(),
        dims: int = 2,
    ) -> None:
        import mujoco

        from iagf.sim import mj_native, osc_kernel

        if dims not in (2, 3) or isinstance(dims, bool):
            raise IAGFError(f"OperationalSpaceController: dims must be 2 (planar) or 3, got {dims!r}")
        self.dims = dims
        self._mj = mujoco
        self._kernel = osc_kernel.osc_torques
        self._kernel3 = osc_kernel.osc_torques3
        self.model = model
        self.config = config
        self.gains = gains
        self.limits = limits
        self.law = ImpedanceLaw(config.M, config.K, config.D)
        self.law3 = ImpedanceLaw(config.M, config.K, config.D, dim=3)
        self.max_speed = config.max_speed
        self.z_d = float(z_d)
        self.R_d = np.array(R_d, dtype=np.float64)
        self.q_posture = np.array(q_posture, dtype=np.float64)
        self.R_d.flags.writeable = False
        self.q_posture.flags.writeable = False
        self.site = model.site("tcp").id
        nv = model.nv
        self.nv = nv
        self.dt = model.opt.timestep
        self.arm_dof = np.array([model.joint(f"panda_joint{i}").dofadr[0] for i in range(1, 8)])
        self.arm_qpos = np.array([model.joint(f"panda_joint{i}").qposadr[0] for i in range(1, 8)])
        assert np.array_equal(self.arm_dof, np.arange(7)) and np.array_equal(self.arm_qpos, np.arange(7))
        self.q_lo = model.jnt_range[:7, 0].copy()
        self.q_hi = model.jnt_range[:7, 1].copy()
        # rows 0–5: the TCP Jacobian of this step (0–2 translation, 3–5 rotation); 6–11: the last
        # step's; 12–17: X = J M⁻¹ (osc_kernel.WORK_ROWS)
        self._work = np.zeros((osc_kernel.WORK_ROWS, nv))
        self._jp, self._jr = self._work[0:3], self._work[3:6]
        self._jac6 = self._work[:6]
        self._X = self._work[12:18]
        self._has_prev = False
        self._v_soft = 0.95 * JOINT_VEL_LIMIT
        self._P = osc_kernel.pack_params(
            dt=self.dt, max_speed=self.max_speed, max_accel=PANDA_MAX_ACCEL, MinvK=self.law.MinvK,
            MinvD=self.law.MinvD, Minv=self.law.Minv, gains=gains, R_d=self.R_d, q_posture=self.q_posture,
            q_lo=self.q_lo, q_hi=self.q_hi, v_soft=self._v_soft, tau_max=JOINT_TORQUE_LIMIT, limits=limits,
            MinvK3=self.law3.MinvK, MinvD3=self.law3.MinvD, Minv3=self.law3.Minv,
        )
        self._out = np.zeros(osc_kernel.OUT_STEP_SIZE)  # the planar kernel writes the first OUT_SIZE
        self._data = None
        self._fns = mj_native.functions()
        self._fc_at = slice(osc_kernel.OUT_FC, osc_kernel.OUT_FC + dims)  # f_c of a guided tick
        self._fc_first_at = slice(osc_kernel.OUT_FC_FIRST, osc_kernel.OUT_FC_FIRST + dims)  # a stretch's first

    @property
    def acceleration(self) -> NDArray[np.float64]:
        """The last commanded TCP acceleration after the caps, (dims,) [m/s²] (zeros before a
        step; in the 3-D mode of a step that held the height, its z is the hold's)."""
        o = self._out
        if self.dims == 2:
            return o[:2].copy()
        return np.array([o[0], o[1], o[13]])

    @property
    def tau(self) -> NDArray[np.float64]:
        """The arm torques (7,) [N·m] of the last step, clipped (a copy; zeros before one)."""
        return self._out[6:13].copy()

    def reset(self) -> None:
        """Forget the previous Jacobian and measurement (after a state reset)."""
        self._has_prev = False

    def measured_state(self) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """(x, ẋ), (dims,) each [m], [m/s]: the TCP state measured at the start of the last
        step (None before one)."""
        if not self._has_prev:
            return None
        o = self._out
        if self.dims == 2:
            return o[2:4].copy(), o[4:6].copy()
        return np.array([o[2], o[3], o[14]]), np.array([o[4], o[5], o[15]])

    def _measured_xy(self) -> tuple[float, float, float, float] | None:
        """:meth:`measured_state` of the plane as four floats (x0, x1, ẋ0, ẋ1) [m], [m/s]."""
        if not self._has_prev:
            return None
        p0, p1, v0, v1 = self._out[2:6].tolist()
        return p0, p1, v0, v1

    def _measured_xyz(self) -> tuple[float, float, float, float, float, float] | None:
        """:meth:`measured_state` in 3-D as six floats (x0, x1, x2, ẋ0, ẋ1, ẋ2) [m], [m/s]."""
        if not self._has_prev:
            return None
        o = self._out
        return float(o[2]), float(o[3]), float(o[14]), float(o[4]), float(o[5]), float(o[15])

    def _bind(self, data) -> None:
        """Cache views into ``data``'s arrays (their memory lives as long as ``data``) and the
        three calls of a tick with their fixed arguments bound."""
        from functools import partial

        from iagf.sim import mj_native, osc_kernel

        mj, site = self._mj, self.site
        self._data = data
        self._args = (self._work, data.qpos[:7], data.qvel[:7], data.site_xpos[site],
                      data.site_xmat[site], data.qfrc_bias[:7], data.ctrl[:7], self._P, self._out)
        self._jacobian = partial(mj.mj_jacSite, self.model, data, self._jp, self._jr, site)  # J
        self._solve_inertia = partial(mj.mj_solveM, self.model, data, self._X, self._jac6)  # X = J M⁻¹
        self._law = partial(self._kernel, *self._args)
        self._law3 = partial(self._kernel3, *self._args)
        native = (self._fns, *mj_native.addresses(self.model, data), site, *self._args)
        self._tick = partial(osc_kernel.osc_step, *native)  # mj_step1 … mj_step2, one call
        self._tick3 = partial(osc_kernel.osc_step3, *native)
        self._ticks = partial(osc_kernel.osc_steps, *native)  # a stretch of ticks, one call
        self._ticks3 = partial(osc_kernel.osc_steps3, *native)
        self._finish = partial(osc_kernel.osc_finish, *native)  # after the caller's mj_step1
        self._finish3 = partial(osc_kernel.osc_finish3, *native)

    def compute(self, data, x_d: ArrayLike, xd_dot: ArrayLike, f_c: ArrayLike, *, check: bool = False,
                hold_z: bool = False) -> NDArray[np.float64]:
        """Arm torques τ (7,) [N·m] for the command x_d [m], ẋ_d [m/s], f_c [N], (dims,) each;
        also written to ``data.ctrl``.

        Torques beyond the URDF efforts are clipped to :data:`JOINT_TORQUE_LIMIT` (the motors'
        ``ctrlrange``); the returned τ is the clipped value. With ``check``, the command first
        passes the checks of :func:`validate_command` and :func:`check_offset` against
        ``limits`` (on the TCP position of this step); a refused one raises their
        :class:`CommandRefused` and changes no torque, no Jacobian history and no measurement.
        ``hold_z`` (3-D only): the planar law with the height held stiffly at :attr:`z_d`
        (what the grasp primitive needs); the command's z components are then not used.
        """
        if self.dims == 2:
            if hold_z:
                raise IAGFError("compute: hold_z needs a 3-D controller (dims=3); the planar law holds z always")
            self._compute_xy(data, float(x_d[0]), float(x_d[1]), float(xd_dot[0]), float(xd_dot[1]),
                             float(f_c[0]), float(f_c[1]), check)
        else:
            self._compute_xyz(data, float(x_d[0]), float(x_d[1]), float(x_d[2]), float(xd_dot[0]),
                              float(xd_dot[1]), float(xd_dot[2]), float(f_c[0]), float(f_c[1]), float(f_c[2]),
                              check, hold_z)
        return self.tau

    def _compute_xy(self, data, xd0: float, xd1: float, vd0: float, vd1: float, f0: float, f1: float,
                    check: bool = False) -> None:
        """:meth:`compute` of the planar law with the command as six floats: x_d [m], ẋ_d [m/s],
        f_c [N] (the torques go to ``data.ctrl``; :attr:`tau` reads them back).

        With ``check``, the checks of :func:`_check_command_xy` and :func:`_check_offset_xy` run
        in the kernel. MuJoCo fills the TCP Jacobian J and X = J M⁻¹ (on the factorised inertia
        of this step); the rest runs in one compiled call, :func:`iagf.sim.osc_kernel.osc_torques`.
        """
        if data is not self._data:
            self._bind(data)
        self._jacobian()
        self._solve_inertia()
        if self._law(xd0, xd1, vd0, vd1, f0, f1, self.z_d, self._has_prev, check):
            self._raise_refusal(data, xd0, xd1, vd0, vd1, f0, f1)
        self._has_prev = True

    def _step_xy(self, data, xd0: float, xd1: float, vd0: float, vd1: float, f0: float, f1: float,
                 fc_mode: int = 0, fc_k: float = 0.0, fc_c: float = 0.0, check: bool = False) -> None:
        """A whole planar physics tick of ``data``: ``mj_step1``, :meth:`_compute_xy`'s torques,
        ``mj_step2``, in one compiled call (:func:`iagf.sim.osc_kernel.osc_step`).

        f_c [N] is (f0, f1) for ``fc_mode`` 0 (``osc_kernel.FC_GIVEN``), else the guidance law
        of ``FC_PASSIVE`` / ``FC_ACTIVE`` with gains fc_k, fc_c on the state measured at the
        previous step (:meth:`_measured_xy`; there must be one), read back by :meth:`_fc`. A
        refused command (``check``) raises :class:`CommandRefused` after ``mj_step1`` with
        nothing else changed, as :meth:`_compute_xy` does.
        """
        if data is not self._data:
            self._bind(data)
        if self._tick(xd0, xd1, vd0, vd1, f0, f1, fc_mode, fc_k, fc_c, self.z_d, self._has_prev, check):
            if fc_mode:
                f0, f1 = self._out[self._fc_at].tolist()
            self._raise_refusal(data, xd0, xd1, vd0, vd1, f0, f1)
        self._has_prev = True

    def _step_xyz(self, data, xd0: float, xd1: float, xd2: float, vd0: float, vd1: float, vd2: float,
                  f0: float, f1: float, f2: float, fc_mode: int = 0, fc_k: float = 0.0, fc_c: float = 0.0,
                  check: bool = False) -> None:
        """:meth:`_step_xy` of the 3-D law (:func:`iagf.sim.osc_kernel.osc_step3`, Eq. 1 on x, y
        and z; f_c (3,) given or from the guidance law on x, y, z)."""
        if data is not self._data:
            self._bind(data)
        if self._tick3(xd0, xd1, xd2, vd0, vd1, vd2, f0, f1, f2, fc_mode, fc_k, fc_c, self.z_d, False,
                       self._has_prev, check):
            if fc_mode:
                f0, f1, f2 = self._out[self._fc_at].tolist()
            self._raise_refusal3(data, xd0, xd1, xd2, vd0, vd1, vd2, f0, f1, f2)
        self._has_prev = True

    def _run_xy(self, data, n: int, xd0: float, xd1: float, vd0: float, vd1: float, f0: float, f1: float,
                fc_mode: int, fc_k: float, fc_c: float) -> int:
        """Up to ``n`` checked ticks of :meth:`_step_xy` with one command, in one compiled call
        (:func:`iagf.sim.osc_kernel.osc_steps`); needs a previous step. Stops before the first
        tick the checks refuse (its ``mj_step1`` ran, nothing else changed); returns the ticks
        stepped."""
        if data is not self._data:
            self._bind(data)
        return self._ticks(xd0, xd1, vd0, vd1, f0, f1, fc_mode, fc_k, fc_c, self.z_d, n)

    def _run_xyz(self, data, n: int, xd0: float, xd1: float, xd2: float, vd0: float, vd1: float, vd2: float,
                 f0: float, f1: float, f2: float, fc_mode: int, fc_k: float, fc_c: float) -> int:
        """:meth:`_run_xy` of the 3-D law (:func:`iagf.sim.osc_kernel.osc_steps3`)."""
        if data is not self._data:
            self._bind(data)
        return self._ticks3(xd0, xd1, xd2, vd0, vd1, vd2, f0, f1, f2, fc_mode, fc_k, fc_c, self.z_d, n)

    def _finish_xy(self, data, xd0: float, xd1: float, vd0: float, vd1: float, f0: float, f1: float) -> None:
        """The rest of a planar tick after the caller's own ``mj_step1``: :meth:`_compute_xy`'s
        torques (unchecked: the caller has checked the command) and ``mj_step2``, in one
        compiled call (:func:`iagf.sim.osc_kernel.osc_finish`)."""
        if data is not self._data:
            self._bind(data)
        self._finish(xd0, xd1, vd0, vd1, f0, f1, self.z_d, self._has_prev)
        self._has_prev = True

    def _finish_xyz(self, data, xd0: float, xd1: float, xd2: float, vd0: float, vd1: float, vd2: float,
                    f0: float, f1: float, f2: float, hold_z: bool = False) -> None:
        """:meth:`_finish_xy` of the 3-D law (:func:`iagf.sim.osc_kernel.osc_finish3`; ``hold_z``
        as in :meth:`_compute_xyz`)."""
        if data is not self._data:
            self._bind(data)
        self._finish3(xd0, xd1, xd2, vd0, vd1, vd2, f0, f1, f2, self.z_d, hold_z, self._has_prev)
        self._has_prev = True

    def _fc(self) -> tuple[float, ...]:
        """The f_c [N] (dims floats) of the last tick whose f_c came from the guidance law."""
        return tuple(self._out[self._fc_at].tolist())

    def _fc_first(self) -> tuple[float, ...]:
        """The f_c [N] (dims floats) of the first tick of the last stretch (:meth:`_run_xy` /
        :meth:`_run_xyz`) that stepped one, where the guidance law gave it."""
        return tuple(self._out[self._fc_first_at].tolist())

    def _raise_refusal(self, data, xd0, xd1, vd0, vd1, f0, f1) -> None:
        """The :class:`CommandRefused` of the kernel's refusal, with the Python checks' message."""
        p = data.site_xpos[self.site]
        _check_command_xy(xd0, xd1, vd0, vd1, f0, f1, self.limits)
        _check_offset_xy(xd0, xd1, float(p[0]), float(p[1]), self.limits)
        # only a bound met to the last bit can get here (C's hypot and Python's may round apart)
        raise CommandRefused(f"x_d={[xd0, xd1]}, xd_dot={[vd0, vd1]}, f_c={[f0, f1]} is at a limit "
                             f"of {self.limits}; the arm holds")

    def _compute_xyz(self, data, xd0: float, xd1: float, xd2: float, vd0: float, vd1: float, vd2: float,
                     f0: float, f1: float, f2: float, check: bool = False, hold_z: bool = False) -> None:
        """:meth:`compute` of the 3-D law with the command as nine floats: x_d (xd0, xd1, xd2)
        [m], ẋ_d [m/s], f_c [N] in world x, y, z; Eq. 1 on all three axes
        (:func:`iagf.sim.osc_kernel.osc_torques3`).

        ``hold_z``: the planar law with the height held stiffly at :attr:`z_d`; xd2, vd2, f2 are
        then not used. ``check``: the checks of :func:`_check_command_xyz` and
        :func:`_check_offset_xyz` first, in the kernel; a refused command raises their
        :class:`CommandRefused` and changes nothing.
        """
        if data is not self._data:
            self._bind(data)
        self._jacobian()
        self._solve_inertia()
        if self._law3(xd0, xd1, xd2, vd0, vd1, vd2, f0, f1, f2, self.z_d, hold_z, self._has_prev, check):
            self._raise_refusal3(data, xd0, xd1, xd2, vd0, vd1, vd2, f0, f1, f2)
        self._has_prev = True

    def _raise_refusal3(self, data, xd0, xd1, xd2, vd0, vd1, vd2, f0, f1, f2) -> None:
        """:meth:`_raise_refusal` of a 3-D command."""
        p = data.site_xpos[self.site]
        _check_command_xyz(xd0, xd1, xd2, vd0, vd1, vd2, f0, f1, f2, self.limits)
        _check_offset_xyz(xd0, xd1, xd2, float(p[0]), float(p[1]), float(p[2]), self.limits)
        raise CommandRefused(f"x_d={[xd0, xd1, xd2]}, xd_dot={[vd0, vd1, vd2]}, f_c={[f0, f1, f2]} is at a "
                             f"limit of {self.limits}; the arm holds")
