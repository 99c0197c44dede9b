"""``SimArm``: the simulated Panda on its desk, stepped one 1 ms tick at a time.

One object owns the MuJoCo model and data, the operational-space controller
(:mod:`iagf.sim.controller`), the grasp primitive (:mod:`iagf.sim.grasp`) and pinocchio
kinematics for m(q). Each :meth:`SimArm.tick` validates the command, computes torques
between ``mj_step1`` and ``mj_step2`` and advances the physics by one step — while no grasp runs,
all in one compiled call (:func:`iagf.sim.osc_kernel.osc_step`). Nothing here reads a
clock or starts a thread; for one layout, config and seed every run is identical.

``SimArm(dims=3)`` is the 3-D mode: :meth:`SimArm.tick` takes 3-D commands and Eq. 1 acts on
the TCP height too; ``dims=2`` (the default, the paper's protocol) takes planar ones.

Public API: arrays (:meth:`SimArm.tick`, :meth:`SimArm.hold`, :meth:`SimArm.measured_state`,
the state properties). The float forms ``_tick_xy`` / ``_tick_xyz`` (the command as six /
nine Python floats), ``_tick_guided_xy`` / ``_tick_guided_xyz`` (f_c from the guidance law in
the compiled tick), ``_run_xy`` / ``_run_xyz`` (a stretch of ticks in one call) and
``_measured_xy`` / ``_measured_xyz`` are private: their one caller outside :mod:`iagf.sim` is
the trial's 1 kHz loop, which keeps its command in floats.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from iagf.config import IAGFConfig
from iagf.errors import CommandRefused, IAGFError
from iagf.jit import compiled
from iagf.robot.kinematics import Q_READY, R_TOOL_DOWN, PandaKinematics
from iagf.sim import mj_native as mn
from iagf.sim.controller import (
    CommandLimits,
    HoldGains,
    OperationalSpaceController,
    _check_command_xy,
    _check_command_xyz,
    _check_offset_xy,
    _check_offset_xyz,
    validate_command,
)
from iagf.sim.grasp import GraspParams, GraspPhase, GraspPrimitive, GraspStatus
from iagf.sim.scene import DEFAULT_LAYOUT, ITEM_NAMES, Layout, build_model, goal_point


@compiled(numba.float64(numba.float64[:, ::1]))
def yoshikawa(jac):
    """m = sqrt(det(J Jᵀ)) [−] of J = the arm's 7 columns of the (6, nv) TCP Jacobian ``jac``.

    det(J Jᵀ) = Π L_jj² with L the Cholesky factor of the 6×6 J Jᵀ (symmetric positive
    semi-definite), in one compiled call — numpy's det wrapper alone costs more than the product
    on the decision step's cold cache. 0 where J Jᵀ is singular to rounding (a pivot ≤ 0).
    """
    A = np.empty((6, 6))
    for i in range(6):
        for k in range(i + 1):
            s = 0.0
            for j in range(7):
                s += jac[i, j] * jac[k, j]
            A[i, k] = s
    d = 1.0
    for j in range(6):
        s = A[j, j]
        for k in range(j):
            s -= A[j, k] * A[j, k]
        if s <= 0.0:
            return 0.0
        d *= s
        r = math.sqrt(s)
        A[j, j] = r
        for i in range(j + 1, 6):
            t = A[i, j]
            for k in range(j):
                t -= A[i, k] * A[j, k]
            A[i, j] = t / r
    return math.sqrt(d)


_F8_1D = numba.float64[::1]
_F8_2D = numba.float64[:, ::1]


@compiled(numba.void(numba.int64[::1], numba.int64, numba.int64, numba.int64, _F8_2D, _F8_1D, _F8_1D, _F8_2D,
                     numba.int64[::1], _F8_1D, numba.boolean))
def read_for_decision(fns, m, d, site, jac, qvel, site_pos, xpos, rows, out, sync):
    """What the planar decision step reads of the arm, in one call, on the kinematics of the
    current state — with ``sync``, first computed (``mj_kinematics`` then ``mj_comPos`` by
    address, what ``SimArm._sync`` calls through the bindings; else already current): MuJoCo's
    TCP Jacobian into ``jac`` (6, nv)
    (``mj_jacSite`` by address, :mod:`iagf.sim.mj_native`: translation rows 0–2, rotation
    3–5), then ``out`` = [m(q) (:func:`yoshikawa` of it), ẋ (2,) [m/s] = J[:2, :7] q̇ (the
    product numpy's ``@`` computes, as a BLAS product too: scipy's, the same bits where its
    kernel is numpy's), x (2,) [m] and z [m] the TCP's plane position and height
    (``site_pos``), then the plane positions (x, y) [m] of the bodies ``rows`` of ``xpos`` (the
    items), two per row]. fns, m, d, site as :func:`iagf.sim.osc_kernel.osc_step`'s; qvel the
    joint speeds (nv,) [rad/s]."""
    if sync:
        mn.call_model_data(fns[mn.F_KINEMATICS], m, d)
        mn.call_model_data(fns[mn.F_COM_POS], m, d)
    w = mn.address_of(jac)
    mn.call_two_arrays(fns[mn.F_JAC_SITE], m, d, w, w + 3 * 8 * jac.shape[1], site)
    out[0] = yoshikawa(jac)
    v = np.dot(np.ascontiguousarray(jac[:2, :7]), np.ascontiguousarray(qvel[:7]))
    out[1], out[2] = v[0], v[1]
    out[3], out[4], out[5] = site_pos[0], site_pos[1], site_pos[2]
    for i in range(rows.shape[0]):
        out[6 + 2 * i] = xpos[rows[i], 0]
        out[7 + 2 * i] = xpos[rows[i], 1]


class SimArm:
    """The Panda on the desk of ``layout`` (jittered by ``seed``; ``seed=None``: as given).

    Plane quantities are (2,) arrays in the world x–y plane [m], [m/s], [N]. ``dims`` 2 (the
    paper's planar mode: the TCP height held at ``layout.plane_z``) or 3 (the 3-D mode: Eq. 1
    on x, y and z; commands are then 3-vectors in world axes); the layout must support it
    (``Layout.dims``). Both start at ``layout.start``.
    """

    def __init__(
        self,
        layout: Layout = DEFAULT_LAYOUT,
        *,
        config: IAGFConfig = IAGFConfig(),
        seed: int | None = 0,
        limits: CommandLimits = CommandLimits(),
        gains: HoldGains = HoldGains(),
        grasp: GraspParams = GraspParams(),
        dims: int = 2,
    ) -> None:
        import mujoco

        if dims not in (2, 3) or isinstance(dims, bool):
            raise IAGFError(f"SimArm: dims must be 2 (planar) or 3, got {dims!r}")
        if dims not in layout.dims:
            raise IAGFError(f"SimArm: layout {layout.name!r} supports dims {tuple(layout.dims)}, not {dims}")
        self.dims = dims
        if dims == 3:  # the planar float entry refuses on a 3-D arm (no check on the planar path)
            self._tick_xy = self._planar_refused
        self._mj = mujoco
        self.nominal_layout = layout
        self.config = config
        self.limits = limits
        self._gains = gains
        self._grasp_params = grasp
        self.kinematics = PandaKinematics()
        self.reset(seed)

    # ------------------------------------------------------------------ lifecycle
    def reset(self, seed: int | None = 0) -> None:
        """Rebuild the scene for ``seed`` and put the TCP at the layout's start pose, at rest."""
        mj = self._mj
        self.seed = seed
        self.layout = self.nominal_layout if seed is None else self.nominal_layout.jittered(seed)
        self.model = build_model(self.layout)
        self.data = mj.MjData(self.model)
        q0 = self.kinematics.inverse_kinematics(self.layout.start, R=R_TOOL_DOWN, q0=Q_READY)
        self.q_start = q0
        self.data.qpos[:7] = q0
        self.data.qpos[7:9] = self._grasp_params.finger_open
        self.data.ctrl[7:9] = self._grasp_params.finger_open
        mj.mj_forward(self.model, self.data)
        self.controller = OperationalSpaceController(
            self.model, config=self.config, z_d=self.layout.plane_z, R_d=R_TOOL_DOWN, q_posture=q0, gains=self._gains,
            limits=self.limits, dims=self.dims,
        )
        self.grasp_primitive = GraspPrimitive(self.layout.items, params=self._grasp_params, dims=self.dims,
                                              shelves=self.layout.shelves)
        self._item_body = {n: self.model.body(f"item_{n}").id for n in ITEM_NAMES}
        self._item_geom = {n: self.model.geom(f"item_{n}_geom").id for n in ITEM_NAMES}
        self._item_views = {n: self.data.xpos[b] for n, b in self._item_body.items()}  # live views
        self._item_rows: dict[tuple[str, ...], NDArray[np.int64]] = {}  # item_plane's rows by names
        left = self.model.body("panda_leftfinger").id
        right = self.model.body("panda_rightfinger").id
        self._left_geoms = {g for g in range(self.model.ngeom) if self.model.geom_bodyid[g] == left}
        self._right_geoms = {g for g in range(self.model.ngeom) if self.model.geom_bodyid[g] == right}
        self._hold_xy: NDArray[np.float64] | None = None
        self._hold_xyz: NDArray[np.float64] | None = None
        self._x = self.data.site_xpos[self.controller.site][:2].copy()
        self._site_pos = self.data.site_xpos[self.controller.site]
        self._jac_m = np.zeros((6, self.model.nv))  # the TCP Jacobian of manipulability()
        self._synced = True
        self._read_rows: tuple[str, ...] | None = None  # decision_read's items, bound at its first call

    # ------------------------------------------------------------------ stepping
    def tick(self, x_d: ArrayLike, xd_dot: ArrayLike, f_c: ArrayLike | None = None) -> None:
        """One 1 ms step toward the target x_d [m] with ẋ_d [m/s] and guidance f_c [N] (zero when
        None), each (dims,): the desk plane's x, y on a planar arm, world x, y, z on a 3-D one.

        Raises :class:`CommandRefused` for a malformed, non-finite or out-of-range command
        (:func:`iagf.sim.controller.validate_command`, then |x_d − x| on this step's TCP); the
        arm then holds its current position (the refused command is not stepped; keep calling
        :meth:`hold` or send a valid command).
        """
        if f_c is None:
            f_c = np.zeros(self.dims)
        try:
            xd, vd, fc = validate_command(x_d, xd_dot, f_c, self.limits, dims=self.dims)
        except CommandRefused:
            self._begin_hold()
            raise
        if self.dims == 2:
            self._tick_xy(*xd.tolist(), *vd.tolist(), *fc.tolist())
        else:
            self._tick_xyz(*xd.tolist(), *vd.tolist(), *fc.tolist())

    def _begin_hold(self) -> None:
        """Remember where holding begins (the TCP now), unless the arm already holds."""
        if self.dims == 2:
            if self._hold_xy is None:
                self._hold_xy = self.x.copy()
        elif self._hold_xyz is None:
            self._hold_xyz = self.position

    def _tick_xy(self, xd0: float, xd1: float, vd0: float, vd1: float, f0: float, f1: float) -> None:
        """:meth:`tick` of a planar arm with the command as six floats: x_d [m], ẋ_d [m/s], f_c
        [N] (x, y each); the same checks (finite, reach, |ẋ_d|, |f_c|, |x_d − x|, in the
        controller's kernel) and the same refusal."""
        try:
            self._step(xd0, xd1, vd0, vd1, f0, f1, check=True)
        except CommandRefused:
            self._begin_hold()
            raise
        self._hold_xy = None

    def _tick_xyz(self, xd0: float, xd1: float, xd2: float, vd0: float, vd1: float, vd2: float,
                 f0: float, f1: float, f2: float) -> None:
        """:meth:`tick` of a 3-D arm with the command as nine floats: x_d [m], ẋ_d [m/s], f_c [N]
        (x, y, z each), Eq. 1 on all three axes; the same checks (finite, reach, x_d's z within
        ``limits.z_range``, |ẋ_d|, |f_c|, |x_d − x|, 3-D norms) and the same refusal."""
        if self.dims != 3:
            raise IAGFError("_tick_xyz needs a 3-D arm (SimArm(dims=3)); this one is planar: use tick")
        try:
            self._step3(xd0, xd1, xd2, vd0, vd1, vd2, f0, f1, f2, check=True)
        except CommandRefused:
            self._begin_hold()
            raise
        self._hold_xyz = None

    def _tick_guided_xy(self, xd0: float, xd1: float, vd0: float, vd1: float, fc_mode: int, fc_k: float,
                        fc_c: float) -> bool:
        """:meth:`_tick_xy` with f_c [N] from the guidance law on the state the controller
        measured at the previous step (``fc_mode`` ``osc_kernel.FC_PASSIVE``: f_c = fc_k·ẋ̂;
        ``FC_ACTIVE``: fc_k·(x_d − x̂) + fc_c·(ẋ_d − ẋ̂)), the whole tick in one compiled call;
        the f_c it applied: :meth:`_guided_fc`. The same checks and refusal as :meth:`_tick_xy`.

        Returns False, having stepped nothing, where that path is closed — a grasp runs, or no
        step has been measured yet — and the caller steps :meth:`_tick_xy` with its own f_c.
        """
        if self.grasp_primitive.status.phase is not GraspPhase.IDLE or not self.controller._has_prev:
            return False
        self._synced = True  # a refusal leaves mj_step1's derived quantities current
        try:
            self.controller._step_xy(self.data, xd0, xd1, vd0, vd1, 0.0, 0.0, fc_mode, fc_k, fc_c, True)
        except CommandRefused:
            self._begin_hold()
            raise
        self._synced = False
        self._hold_xy = None
        return True

    def _tick_guided_xyz(self, xd0: float, xd1: float, xd2: float, vd0: float, vd1: float, vd2: float,
                         fc_mode: int, fc_k: float, fc_c: float) -> bool:
        """:meth:`_tick_guided_xy` of a 3-D arm (:meth:`_tick_xyz`'s checks, the guidance law on
        x, y and z)."""
        if self.dims != 3:
            raise IAGFError("_tick_guided_xyz needs a 3-D arm (SimArm(dims=3)); this one is planar")
        if self.grasp_primitive.status.phase is not GraspPhase.IDLE or not self.controller._has_prev:
            return False
        self._synced = True
        try:
            self.controller._step_xyz(self.data, xd0, xd1, xd2, vd0, vd1, vd2, 0.0, 0.0, 0.0, fc_mode, fc_k,
                                      fc_c, True)
        except CommandRefused:
            self._begin_hold()
            raise
        self._synced = False
        self._hold_xyz = None
        return True

    def _run_xy(self, n: int, xd0: float, xd1: float, vd0: float, vd1: float, f0: float, f1: float,
                fc_mode: int, fc_k: float, fc_c: float) -> int:
        """Up to ``n`` ticks of :meth:`_tick_guided_xy` (``fc_mode`` ``FC_GIVEN``: of
        :meth:`_tick_xy` with f_c = (f0, f1)) with one command, in one compiled call: what n such
        calls do, while the grasp primitive stays idle. Stops before a tick the checks refuse,
        stepping nothing of it and raising nothing (the caller steps that tick alone to get the
        refusal); returns the ticks stepped, 0 where the path is closed (a grasp runs, no
        step measured yet)."""
        if n < 1 or self.grasp_primitive.status.phase is not GraspPhase.IDLE or not self.controller._has_prev:
            return 0
        k = self.controller._run_xy(self.data, n, xd0, xd1, vd0, vd1, f0, f1, fc_mode, fc_k, fc_c)
        self._synced = k < n  # stopped at a refusal: its mj_step1 left the kinematics current
        if k:
            self._hold_xy = None
        return k

    def _run_xyz(self, n: int, xd0: float, xd1: float, xd2: float, vd0: float, vd1: float, vd2: float,
                 f0: float, f1: float, f2: float, fc_mode: int, fc_k: float, fc_c: float) -> int:
        """:meth:`_run_xy` of a 3-D arm (ticks of :meth:`_tick_guided_xyz` / :meth:`_tick_xyz`)."""
        if self.dims != 3:
            raise IAGFError("_run_xyz needs a 3-D arm (SimArm(dims=3)); this one is planar")
        if n < 1 or self.grasp_primitive.status.phase is not GraspPhase.IDLE or not self.controller._has_prev:
            return 0
        k = self.controller._run_xyz(self.data, n, xd0, xd1, xd2, vd0, vd1, vd2, f0, f1, f2, fc_mode, fc_k, fc_c)
        self._synced = k < n
        if k:
            self._hold_xyz = None
        return k

    def _guided_fc(self) -> tuple[float, ...]:
        """The f_c [N] (dims floats) of the last tick stepped by :meth:`_tick_guided_xy` /
        :meth:`_tick_guided_xyz`."""
        return self.controller._fc()

    def _guided_fc_first(self) -> tuple[float, ...]:
        """The f_c [N] (dims floats) of the first tick of the last stretch :meth:`_run_xy` /
        :meth:`_run_xyz` stepped with a guided ``fc_mode``."""
        return self.controller._fc_first()

    def _planar_refused(self, *args, **kwargs) -> None:
        raise IAGFError("this SimArm is 3-D (dims=3): command it with tick or _tick_xyz, not _tick_xy")

    def hold(self, steps: int = 1) -> None:
        """Hold the TCP where it was when holding began, for ``steps`` ticks (ẋ_d = 0, f_c = 0);
        in 3-D x, y and z (Eq. 1 toward the held point)."""
        self._begin_hold()
        if self.dims == 3:
            h0, h1, h2 = self._hold_xyz.tolist()
            for _ in range(steps):
                self._step3(h0, h1, h2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            return
        h0, h1 = self._hold_xy.tolist()
        for _ in range(steps):
            self._step(h0, h1, 0.0, 0.0, 0.0, 0.0)

    def _step(self, xd0, xd1, vd0, vd1, f0, f1, check: bool = False) -> None:
        """One physics step; with ``check`` a refused command raises before anything advances.

        ``mj_step1`` only derives quantities (state and time do not change), so a command
        refused after it leaves the arm as it was. While the grasp primitive is idle, the whole
        tick — ``mj_step1``, the checks on this step's TCP position, the torques, ``mj_step2`` —
        is one compiled call (the controller's ``_step_xy``); while it runs the checks come
        first, in Python, as the primitive then steps its own state and owns the target.
        """
        gp = self.grasp_primitive
        if gp.status.phase is GraspPhase.IDLE:  # the whole tick in one compiled call
            self._synced = True  # a refusal leaves mj_step1's derived quantities current
            self.controller._step_xy(self.data, xd0, xd1, vd0, vd1, f0, f1, 0, 0.0, 0.0, check)
            self._synced = False
            return
        mj = self._mj
        m, d = self.model, self.data
        mj.mj_step1(m, d)
        self._synced = True
        if check:
            p = self._site_pos
            _check_command_xy(xd0, xd1, vd0, vd1, f0, f1, self.limits)
            _check_offset_xy(xd0, xd1, float(p[0]), float(p[1]), self.limits)
        active = gp.active
        g0, g1, z_d, finger = gp.step(d.time, m.opt.timestep, self.layout.plane_z, self._site_pos,
                                      self._items_now(), self._touching)
        if active:  # the primitive owns the planar target while it runs (centring, then holding)
            xd0, xd1, vd0, vd1, f0, f1 = g0, g1, 0.0, 0.0, 0.0, 0.0
        self.controller.z_d = z_d
        d.ctrl[7] = finger
        d.ctrl[8] = finger
        self.controller._finish_xy(d, xd0, xd1, vd0, vd1, f0, f1)  # torques and mj_step2, one call
        self._synced = False

    def _step3(self, xd0, xd1, xd2, vd0, vd1, vd2, f0, f1, f2, check: bool = False) -> None:
        """:meth:`_step` of the 3-D mode. While the grasp primitive runs, it owns the target (its
        planar centring and its height, held stiffly); once it has finished, the command's
        Eq. 1 acts on all three axes again (the fingers stay as the grasp left them)."""
        gp = self.grasp_primitive
        ctl = self.controller
        if gp.status.phase is GraspPhase.IDLE:  # the whole tick in one compiled call
            self._synced = True
            ctl._step_xyz(self.data, xd0, xd1, xd2, vd0, vd1, vd2, f0, f1, f2, 0, 0.0, 0.0, check)
            self._synced = False
            return
        mj = self._mj
        m, d = self.model, self.data
        mj.mj_step1(m, d)
        self._synced = True
        if check:
            p = self._site_pos
            _check_command_xyz(xd0, xd1, xd2, vd0, vd1, vd2, f0, f1, f2, self.limits)
            _check_offset_xyz(xd0, xd1, xd2, float(p[0]), float(p[1]), float(p[2]), self.limits)
        active = gp.active
        g0, g1, z_d, finger = gp.step(d.time, m.opt.timestep, gp.lift_z, self._site_pos,
                                      self._items_now(), self._touching)
        d.ctrl[7] = finger
        d.ctrl[8] = finger
        if active:  # torques and mj_step2, one call
            ctl.z_d = z_d
            ctl._finish_xyz(d, g0, g1, z_d, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, True)
        else:
            ctl._finish_xyz(d, xd0, xd1, xd2, vd0, vd1, vd2, f0, f1, f2)
        self._synced = False

    def _measured_xyz(self) -> tuple[float, float, float, float, float, float]:
        """:meth:`measured_state` of a 3-D arm as six floats (x0, x1, x2, ẋ0, ẋ1, ẋ2) [m], [m/s]."""
        if self.dims != 3:
            raise IAGFError("_measured_xyz needs a 3-D arm (SimArm(dims=3)); use _measured_xy")
        meas = self.controller._measured_xyz()
        if meas is None:
            x, v = self.position, self.velocity
            return float(x[0]), float(x[1]), float(x[2]), float(v[0]), float(v[1]), float(v[2])
        return meas

    def _measured_xy(self) -> tuple[float, float, float, float]:
        """:meth:`measured_state` in the plane as four floats (x0, x1, ẋ0, ẋ1) [m], [m/s] (of
        either arm: the planar components)."""
        meas = self.controller._measured_xy()
        if meas is None:
            x, v = self.x, self.x_dot
            return float(x[0]), float(x[1]), float(v[0]), float(v[1])
        return meas

    def _sync(self) -> None:
        if not self._synced:
            self._mj.mj_kinematics(self.model, self.data)
            self._mj.mj_comPos(self.model, self.data)
            self._synced = True

    # ------------------------------------------------------------------ grasping
    def start_grasp(self) -> None:
        """Start the grasp primitive at the current TCP position (ignored while one runs).

        It centres on the item within the capture radius, if any (:mod:`iagf.sim.grasp`).
        """
        if self.grasp_primitive.active:
            return
        self._hold_xyz = None  # 3-D: after the grasp, hold where it ends (the lift height)
        self.grasp_primitive.start(self.time, self.x, self.z, self.item_positions())

    @property
    def grasp_status(self) -> GraspStatus:
        """Phase of the grasp primitive and the item it holds (``None`` if none)."""
        return self.grasp_primitive.status

    def _items_now(self) -> dict[str, NDArray[np.float64]]:
        """Item name → its centre (3,) [m]: live views into ``data.xpos`` (read them, don't keep them)."""
        return self._item_views

    def _touching(self, name: str) -> bool:
        g = self._item_geom[name]
        left = right = False
        d = self.data
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            if g1 == g or g2 == g:
                other = g2 if g1 == g else g1
                left |= other in self._left_geoms
                right |= other in self._right_geoms
        return left and right

    # ------------------------------------------------------------------ state
    @property
    def x(self) -> NDArray[np.float64]:
        """TCP position in the plane (2,) [m]."""
        self._sync()
        return self.data.site_xpos[self.controller.site][:2].copy()

    @property
    def position(self) -> NDArray[np.float64]:
        """TCP position (3,) [m] (world frame; z above the desk top)."""
        self._sync()
        return self.data.site_xpos[self.controller.site].copy()

    @property
    def velocity(self) -> NDArray[np.float64]:
        """TCP velocity (3,) [m/s] (world frame)."""
        self._sync()
        jacp = np.zeros((3, self.model.nv))
        self._mj.mj_jacSite(self.model, self.data, jacp, None, self.controller.site)
        return jacp[:, :7] @ self.data.qvel[:7]

    @property
    def z(self) -> float:
        """TCP height above the desk [m]."""
        self._sync()
        return float(self.data.site_xpos[self.controller.site][2])

    @property
    def x_dot(self) -> NDArray[np.float64]:
        """TCP velocity in the plane (2,) [m/s]."""
        self._sync()
        jacp = np.zeros((3, self.model.nv))
        self._mj.mj_jacSite(self.model, self.data, jacp, None, self.controller.site)
        return (jacp[:2, :7] @ self.data.qvel[:7]).copy()

    def measured_state(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(x, ẋ), (dims,) each [m], [m/s], as the controller measured them at the start of the
        last step: the plane's on a planar arm, x, y, z on a 3-D one.

        What a 1 kHz controller sees of its sensors: one step (1 ms) older than :attr:`x` /
        :attr:`position`, and free — no extra kinematics pass. Before the first step, the exact
        current state.
        """
        meas = self.controller.measured_state()
        if meas is None:
            if self.dims == 2:
                return self.x, self.x_dot
            return self.position, self.velocity
        return meas

    @property
    def q(self) -> NDArray[np.float64]:
        """Arm joint angles (7,) [rad]."""
        return self.data.qpos[:7].copy()

    @property
    def time(self) -> float:
        """Simulated time [s]."""
        return float(self.data.time)

    def item_positions(self) -> dict[str, NDArray[np.float64]]:
        """Item name → centre (3,) [m], world frame."""
        self._sync()
        return {n: self.data.xpos[b].copy() for n, b in self._item_body.items()}

    def item_plane(self, names: tuple[str, ...]) -> NDArray[np.float64]:
        """The plane positions (len(names), 2) [m] of the items ``names``, in that order: the
        rows of :meth:`item_positions`' x, y, in one read of ``data.xpos``."""
        self._sync()
        ids = self._item_rows.get(names)
        if ids is None:
            unknown = [n for n in names if n not in self._item_body]
            if unknown:
                raise IAGFError(f"no item named {unknown[0]!r}: the scene's items are {tuple(self._item_body)}")
            ids = self._item_rows[names] = np.array([self._item_body[n] for n in names])
        return self.data.xpos[ids, :2]

    def goal_points(self) -> dict[str, NDArray[np.float64]]:
        """Item name → its 3-D goal (pre-grasp point, (3,) [m]) where the item stands now
        (:func:`iagf.sim.scene.goal_point` of its current centre)."""
        items = {it.name: it for it in self.layout.items}
        return {n: goal_point(items[n], c) for n, c in self.item_positions().items()}

    def manipulability(self) -> float:
        """m(q) = sqrt(det(J Jᵀ)) of the 6×7 TCP Jacobian J at the current configuration (6-D
        Yoshikawa, as :meth:`PandaKinematics.manipulability`).

        J is MuJoCo's site Jacobian (translation at the TCP, rotation, world axes — pinocchio's
        LOCAL_WORLD_ALIGNED frame Jacobian of the same URDF chain) on the kinematics already
        computed for :attr:`x`, instead of a second forward pass in pinocchio, and the
        determinant is :func:`yoshikawa`'s; the two agree to rounding
        (tests/test_perf_controller.py holds them to 1e-12).
        """
        self._sync()
        jac = self._jac_m
        self._mj.mj_jacSite(self.model, self.data, jac[:3], jac[3:], self.controller.site)
        return yoshikawa(jac)

    def decision_read(self, names: tuple[str, ...], then=None, *args) -> tuple:
        """(x (2,) [m], m(q), ẋ (2,) [m/s], z [m], the plane positions (len(names), 2) [m] of the
        items ``names``) of a planar arm now, in one compiled call (:func:`read_for_decision`):
        the floats of :attr:`x`, :meth:`manipulability`, :meth:`_velocity_of_jacobian`,
        :attr:`z` and :meth:`item_plane`, on one kinematics pass (brought up to date in that
        call where a step has moved the arm since). Views of one fresh array.

        ``then``: a compiled function taking :func:`read_for_decision`'s arguments and then
        ``args``, which runs that read first and goes on with its result in the same call
        (:func:`iagf.trial.decide_kernel.decide_and_guide`); the return is then (its result,
        the five above)."""
        if self._read_rows != names:  # bound once per data and names
            rows = self.item_plane(names)  # checks the names
            d = self.data
            self._read_args = (mn.functions(), *mn.addresses(self.model, d), self.controller.site, self._jac_m,
                               d.qvel, d.site_xpos[self.controller.site], d.xpos, self._item_rows[names])
            self._read_rows = names
        out = np.empty(6 + 2 * len(names))
        r = (read_for_decision if then is None else then)(*self._read_args, out, not self._synced, *args)
        self._synced = True
        read = out[3:5], float(out[0]), out[1:3], float(out[5]), out[6:].reshape(-1, 2)
        return read if then is None else (r, read)

    def _velocity_of_jacobian(self) -> NDArray[np.float64]:
        """The TCP velocity (dims,) [m/s] (:attr:`x_dot` of a planar arm, :attr:`velocity` of a
        3-D one, the same arithmetic) from the Jacobian that :meth:`manipulability` has just
        filled: call it right after that, with no step in between (the decision step's read of
        x, ẋ and m(q) on one kinematics pass)."""
        return self._jac_m[:self.dims, :7] @ self.data.qvel[:7]

    def manipulability_gradient(self) -> NDArray[np.float64]:
        """∇_x m (3,) [1/m] at the current configuration."""
        return self.kinematics.manipulability_gradient(self.q)

    @property
    def warnings(self) -> int:
        """Total count of MuJoCo warnings raised so far."""
        return int(sum(self.data.warning[i].number for i in range(len(self.data.warning))))
