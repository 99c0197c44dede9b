"""The 3-D trial (issue #19, beyond the paper): the pipeline of :mod:`iagf.trial` on 3-vectors.

``Trial(TrialSpec(..., dims=3))`` builds a :class:`Trial3D`. Every plane vector of the planar
trial becomes a world vector (x, y, z) [m, m/s, N] with z up: the TCP position x =
``SimArm.position``, ẋ, v_h, a_h, a_g, a_r, a_SA, x_d, ẋ_d, f_c, v_r,I, v_r,S and ∇_x m; the
posterior is unchanged. The tool orientation stays held (pointing down). Per 1 ms tick the
same steps as the planar trial (see :mod:`iagf.trial`); where they differ:

* Eq. 1 acts on x, y and z (``SimArm._tick_xyz``): M, K, D of :class:`iagf.config.IAGFConfig`
  per axis, and the field's f_c on all three axes.
* The decision loop is the 3-D one (``load_decision(policy, config, dims=3)``); the goal of an
  item, in the policies' observations, the switching planes, :attr:`Trial3D.goal_positions`
  (the simulated operator's view) and the metrics, is its pre-grasp point
  (``SimArm.goal_points``: item centre x, y; item top + the approach height), where it stands now.
* v_r,S is sign(Δm)·Δx over consecutive decision steps in 3-D and, where undefined, the full
  ∇_x m (3,) direction (:data:`SINGULARITY_GRADIENT`).
* x_d is kept inside the workspace *volume* (:data:`WORKSPACE_CLAMP`).
* Switch prompts: the same rule, with the switching line a plane (normal along origin → goal
  point in 3-D); the first origin is the layout's 3-D start (start_xy, plane_z).
* The grasp primitive starts from the current height (``SimArm.start_grasp``); the metrics'
  alignment radius is a ball around the goal point (:data:`iagf.metrics.ALIGNMENT_RADIUS`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from iagf.command import HumanCommand
from iagf.decision import DecisionLoop
from iagf.errors import CommandRefused, IAGFError
from iagf.field import FieldMode, singularity_direction
from iagf.methods import Method
from iagf.config import Reference
from iagf.policies.observation import PolicyObservation
from iagf.scenarios import GOALS
from iagf.sim.arm import SimArm
from iagf.sim.scene import LAYOUTS
from iagf.events import TrialEvent
from iagf.trial import Trial, TrialSample, TrialSpec, TrialState, load_decision

WORKSPACE_CLAMP = "box, reach cylinder, reach ball, z_range"
"""How x_d is kept inside the 3-D workspace: clamped into the layout's box (x, y) and its height
into ``Layout.z_range``, then moved radially (horizontally, at its height) within the reach of
the base's axis at that height: ``min(Layout.reach, ρ_ball(z))`` (:func:`reach_at_height`).
Criterion: the planar clamp unchanged on x, y (the horizontal reach that keeps the stretched
singular pose out of every method's reach), and, since the arm straightens sooner the higher
the TCP, a ball around the shoulder on the wrist point with the stretch the planar reach allows
at the height where it was measured (:data:`REACH_CALIBRATION_Z`). A reference that would
leave the volume stops at its edge and slides along it, at the height commanded."""

REACH_CALIBRATION_Z = 0.20
"""Height [m] of the TCP above the desk top at which ``Layout.reach`` (0.78 m) was measured:
the planar layouts' task plane. The reach ball (:class:`ReachBall`) passes through the planar
reach at this height, so every height gets the wrist-to-shoulder stretch the planar protocol
allows (m(q) ≈ 0.077 under the posture task, 3 cm short of the straightened pose); above it
the horizontal reach shrinks (≈ 0.72 m at z = 0.42 m, where the straight arm lies at ≈ 0.75 m),
below it the reach cylinder governs."""

SINGULARITY_GRADIENT = "full"
"""Where sign(Δm)·Δx is undefined, v_r,S is the direction of the full ∇_x m (3,) (the planar trial
projects it on the desk plane). Criterion: in 3-D the field acts on all three axes, so the
direction of steepest manipulability ascent is the one to guide along."""


class ReachBall:
    """The arm's reach at each height (see :data:`WORKSPACE_CLAMP`): the wrist point W (joint 6's
    anchor) of a TCP at horizontal distance ρ and height z [m] lies ``wrist_back`` [m] nearer the
    base's axis and ``wrist_up`` [m] above it (the tool held pointing down); the TCP is within
    reach when |W − S| ≤ ``radius`` [m], S the shoulder (joint 2's anchor, on the base's axis at
    ``shoulder_z`` [m]). Read from the arm's own model at its start pose."""

    __slots__ = ("shoulder_z", "wrist_back", "wrist_up", "radius")

    def __init__(self, shoulder_z: float, wrist_back: float, wrist_up: float, radius: float) -> None:
        self.shoulder_z = float(shoulder_z)
        self.wrist_back = float(wrist_back)
        self.wrist_up = float(wrist_up)
        self.radius = float(radius)

    @classmethod
    def of_arm(cls, arm: SimArm, reach: float, calibration_z: float = REACH_CALIBRATION_Z) -> "ReachBall":
        """The ball of ``arm``'s model through the planar reach ``reach`` [m] at
        ``calibration_z`` [m] (:data:`REACH_CALIBRATION_Z`)."""
        import mujoco

        m, d = arm.model, arm.data
        j2 = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "panda_joint2")
        j6 = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "panda_joint6")
        if j2 < 0 or j6 < 0:
            raise IAGFError("the arm model has no panda_joint2/panda_joint6 to measure its reach from")
        s = np.asarray(d.xanchor[j2], dtype=float)
        w = np.asarray(d.xanchor[j6], dtype=float)
        x = np.asarray(arm.position, dtype=float)
        rho_x = math.hypot(x[0], x[1])
        wrist_back = rho_x - math.hypot(w[0], w[1])
        wrist_up = float(w[2] - x[2])
        radius = math.hypot(reach - wrist_back, calibration_z + wrist_up - s[2])
        return cls(s[2], wrist_back, wrist_up, radius)

    def horizontal_reach(self, z: float) -> float:
        """The largest horizontal distance ρ [m] of a TCP at height ``z`` [m] within the ball
        (0 where the ball does not reach that height)."""
        dz = z + self.wrist_up - self.shoulder_z
        q = self.radius * self.radius - dz * dz
        return self.wrist_back + math.sqrt(q) if q > 0.0 else 0.0


def reach_at_height(z: float, reach: float, ball: ReachBall | None) -> float:
    """The horizontal reach [m] at TCP height ``z`` [m]: ``min(reach, ball.horizontal_reach(z))``
    (``reach`` alone without a ball)."""
    return reach if ball is None else min(reach, ball.horizontal_reach(z))


def _clamp_to_volume(r0: float, r1: float, r2: float, volume: tuple[float, ...],
                     reach: float, ball: ReachBall | None = None) -> tuple[float, float, float]:
    """(r0, r1, r2) [m] moved into the box (x_min, x_max, y_min, y_max, z_min, z_max), then
    horizontally within the reach at its height (:func:`reach_at_height`: ``reach`` [m] of the
    base's axis, and inside ``ball`` when given); unchanged when inside (see
    :data:`WORKSPACE_CLAMP`)."""
    lo0, hi0, lo1, hi1, lo2, hi2 = volume
    r0 = min(max(r0, lo0), hi0)
    r1 = min(max(r1, lo1), hi1)
    r2 = min(max(r2, lo2), hi2)
    d = math.hypot(r0, r1)
    lim = reach if ball is None else min(reach, ball.horizontal_reach(r2))
    if d > lim:
        r0, r1 = r0 * (lim / d), r1 * (lim / d)
    return r0, r1, r2


def _norm(v) -> float:
    return math.sqrt(float(v[0]) ** 2 + float(v[1]) ** 2 + float(v[2]) ** 2)


class Trial3D(Trial):
    """One 3-D trial of a :class:`~iagf.trial.TrialSpec` with ``dims == 3`` (module docstring).

    Same interface as :class:`~iagf.trial.Trial`; vectors are (3,). Not thread-safe.
    """

    dims = 3

    def __init__(self, spec: TrialSpec, *, decision: DecisionLoop | None = None) -> None:
        if not isinstance(spec, TrialSpec):
            raise IAGFError(f"spec must be a TrialSpec, got {type(spec).__name__}")
        if spec.dims != 3:
            raise IAGFError(f"Trial3D needs a spec with dims 3, got dims {spec.dims}")
        self.spec = spec
        cfg = spec.config
        self.config = cfg
        self.arm = SimArm(LAYOUTS[spec.layout], config=cfg, seed=spec.seed, dims=3)
        if decision is not None and getattr(decision, "dims", 2) != 3:
            raise IAGFError(f"a 3-D trial needs a 3-D decision loop, got dims {getattr(decision, 'dims', 2)}")
        self.decision = decision if decision is not None else load_decision(spec.policy, cfg, dims=3)
        self.decision.reset()
        self.dt = float(self.arm.model.opt.timestep)
        self.ticks_per_decision = max(1, int(round(cfg.policy_period / self.dt)))
        self._tick = 0
        self._cmd = HumanCommand.zero(3)
        self._grasp_was_down = False
        self.events: list[TrialEvent] = []
        self.samples: list[TrialSample] = []
        self.done = False
        self.outcome: str | None = None
        self.start_goal_positions = self.goal_positions
        self._goal_at_grasp: NDArray[np.float64] | None = None
        self._volume = tuple(float(v) for v in self.arm.layout.workspace_volume)
        self._reach = float(self.arm.layout.reach)
        self._ball = ReachBall.of_arm(self.arm, self._reach)
        x = self.arm.position
        self._ref = (float(x[0]), float(x[1]), float(x[2]))
        self._vref = (0.0, 0.0, 0.0)
        self._fref = (0.0, 0.0, 0.0)
        self._f_mode: FieldMode | None = None
        self._f_dh = 0.0
        self._f_Da = 0.0
        self._reference = cfg.reference
        self._anchor = self._ref
        self._set_held(*self._anchor)
        self._tick_decided = 0
        self._prompts: list[float] = []
        # the first switching plane's origin: the layout's start in 3-D (start_xy, plane_z)
        self._line_origin: NDArray[np.float64] = np.asarray(self.arm.layout.start, dtype=float).copy()
        self._switch_line = self.arm.layout.switch_line(self.goal_positions[spec.task.goals[0]],
                                                        origin=self._line_origin)
        self._x_prev_decision = x.copy()
        self._m_prev = self.arm.manipulability()
        self._m = self._m_prev
        self._out = None
        self._intent = self._singular = self._field = None

    # -- input --------------------------------------------------------------------------------

    def set_command(self, cmd: HumanCommand) -> None:
        """The latest human command (3 components); held until replaced. Refuses speeds above
        the cap (the norm over x, y, z)."""
        if not isinstance(cmd, HumanCommand):
            raise CommandRefused(f"cmd must be a HumanCommand, got {type(cmd).__name__}")
        if cmd.v.shape != (3,):
            raise CommandRefused(f"a 3-D trial takes a 3-component command (x, y, z), got {cmd.v.shape[0]} components")
        speed = _norm(cmd.v)
        if not math.isfinite(speed) or speed > self.config.max_speed * (1 + 1e-9):
            raise CommandRefused(f"|v| = {speed} m/s is not finite or exceeds {self.config.max_speed} m/s")
        self._cmd = cmd

    # -- stepping -----------------------------------------------------------------------------

    def tick(self) -> None:
        """Advance one physics step (1 ms); runs the decision step on its own period."""
        if self.done:
            self.arm.hold()
            self._tick += 1
            return
        if self._tick % self.ticks_per_decision == 0:
            self._decide()
        if self._cmd.grasp or self._grasp_was_down:
            self._handle_grasp_button()
        x0, x1, x2, v0, v1, v2 = self.arm._measured_xyz()
        s0, s1, s2 = self._vref
        if not self._idle:
            h = self.config.horizon
            ref = self._reference
            if ref is Reference.PATH:
                e = (self._tick - self._tick_decided) * self.dt
                a0, a1, a2 = self._anchor
                r0, r1, r2 = a0 + e * s0, a1 + e * s1, a2 + e * s2
            elif ref is Reference.HELD:
                r0, r1, r2 = self._held
            else:
                r0, r1, r2 = x0 + h * s0, x1 + h * s1, x2 + h * s2
            if ref is Reference.HELD:
                moved = self._held_clamped
                if moved is not None:
                    r0, r1, r2 = moved
                    s0, s1, s2 = (r0 - x0) / h, (r1 - x1) / h, (r2 - x2) / h
            else:
                c = _clamp_to_volume(r0, r1, r2, self._volume, self._reach, self._ball)
                if c != (r0, r1, r2):
                    r0, r1, r2 = c
                    s0, s1, s2 = (r0 - x0) / h, (r1 - x1) / h, (r2 - x2) / h
            self._ref = (r0, r1, r2)
        else:
            r0, r1, r2 = self._ref
        mode = self._f_mode
        if mode is FieldMode.PASSIVE:
            k = -self.config.K_d * self._f_dh
            f0, f1, f2 = k * v0, k * v1, k * v2
        elif mode is FieldMode.ACTIVE:
            k = self.config.K_p * self._f_dh
            c = self._f_Da
            f0 = k * (r0 - x0) + c * (s0 - v0)
            f1 = k * (r1 - x1) + c * (s1 - v1)
            f2 = k * (r2 - x2) + c * (s2 - v2)
        else:
            f0 = f1 = f2 = 0.0
        self._fref = (f0, f1, f2)
        try:
            self.arm._tick_xyz(r0, r1, r2, s0, s1, s2, f0, f1, f2)
        except CommandRefused as exc:
            self.events.append(TrialEvent(self.t, "command_refused", detail=str(exc)))
            self.arm.hold()
        self._tick += 1
        self._check_grasp()
        if not self.done and self._tick * self.dt >= self.spec.timeout_s - 1e-12:
            self._finish("timeout")
            self.events.append(TrialEvent(self.t, "timeout"))

    # -- the decision step ----------------------------------------------------------------------

    def _decide(self) -> None:
        cfg = self.config
        arm = self.arm
        x = arm.position
        x_dot = arm.velocity
        v_h = np.array(self._cmd.v, dtype=float)
        grasping = arm.grasp_primitive.active
        gripper = 1.0 if grasping else 0.0
        points = arm.goal_points()  # live: an item nudged is assisted where it stands now
        items = np.array([points[g] for g in GOALS], dtype=float)
        obs = PolicyObservation.make(x, float(x[2]), gripper, items)
        out = self.decision.step(obs, v_h)
        self._out = out
        self._idle = bool(_norm(v_h) < cfg.min_speed) or grasping
        method = self.spec.method
        if self._idle:
            xd_dot = np.zeros(3)
            self._ref = (float(x[0]), float(x[1]), float(x[2]))
        elif method is Method.NA:
            xd_dot = v_h
        else:
            xd_dot = (out.a_SA - x) / cfg.horizon
        s = _norm(xd_dot)
        if s > cfg.max_speed:
            xd_dot = xd_dot * (cfg.max_speed / s)
        self._vref = (float(xd_dot[0]), float(xd_dot[1]), float(xd_dot[2]))
        self._anchor = (float(x[0]), float(x[1]), float(x[2]))
        self._tick_decided = self._tick
        h = cfg.horizon
        x0, x1, x2 = self._anchor
        s0, s1, s2 = self._vref
        r0, r1, r2 = _clamp_to_volume(x0 + h * s0, x1 + h * s1, x2 + h * s2, self._volume, self._reach, self._ball)
        if self._reference is Reference.HELD:
            self._vref = ((r0 - x0) / h, (r1 - x1) / h, (r2 - x2) / h)
        self._set_held(r0, r1, r2)
        m_now = arm.manipulability()
        v_r_S = singularity_direction(self._m_prev, m_now, self._x_prev_decision, x)
        if v_r_S is None and not self._idle and m_now <= cfg.m_th:
            g = np.asarray(arm.manipulability_gradient(), dtype=float)  # (3,), see SINGULARITY_GRADIENT
            ng = _norm(g)
            v_r_S = g / ng if ng > 1e-12 else None
        self._conclude_decision(out, v_h, x, x_dot, m_now, v_r_S, items)

    @staticmethod
    def _length(v) -> float:
        """‖v‖ of a 3-vector [same unit as v]."""
        return _norm(v)

    @property
    def goal_positions(self) -> dict[str, NDArray[np.float64]]:
        """Every item's current 3-D goal point [m] (its pre-grasp point, where it stands now):
        what the policies, the switching planes and the simulated operator see."""
        return {g: np.asarray(p, dtype=float).copy() for g, p in self.arm.goal_points().items()}

    def _set_held(self, r0: float, r1: float, r2: float) -> None:  # type: ignore[override]
        """Hold x_d = (r0, r1, r2) [m] until the next decision step; ``_held_clamped`` is what
        the tick's volume clamp makes of it (None: unchanged)."""
        self._held = (r0, r1, r2)
        c = _clamp_to_volume(r0, r1, r2, self._volume, self._reach, self._ball)
        self._held_clamped = None if c == (r0, r1, r2) else c

    def _decided_reference(self, x) -> NDArray[np.float64]:
        """x_d [m] on the decision step's own tick (see :class:`iagf.config.Reference`)."""
        if self._idle:
            return np.array(x, dtype=float)
        if self._reference is Reference.PATH:
            return np.array(self._anchor)
        if self._reference is Reference.HELD:
            return np.array(self._held)
        r = np.asarray(x, dtype=float) + self.config.horizon * self._xd_dot
        return np.array(_clamp_to_volume(float(r[0]), float(r[1]), float(r[2]), self._volume, self._reach, self._ball))

    # the reference x_d [m], ẋ_d [m/s] and f_c [N] as float triples for the 1 kHz loop
    @property
    def _x_d(self) -> NDArray[np.float64]:
        return np.array(self._ref)

    @_x_d.setter
    def _x_d(self, value) -> None:
        self._ref = (float(value[0]), float(value[1]), float(value[2]))

    @property
    def _xd_dot(self) -> NDArray[np.float64]:
        return np.array(self._vref)

    @_xd_dot.setter
    def _xd_dot(self, value) -> None:
        self._vref = (float(value[0]), float(value[1]), float(value[2]))

    @property
    def _f_c(self) -> NDArray[np.float64]:
        return np.array(self._fref)

    @_f_c.setter
    def _f_c(self, value) -> None:
        self._fref = (float(value[0]), float(value[1]), float(value[2]))

    def _finish(self, outcome: str) -> None:
        self.done = True
        self.outcome = outcome
        self._vref = (0.0, 0.0, 0.0)
        self._f_mode = None

    # -- reading ------------------------------------------------------------------------------

    @property
    def state(self) -> TrialState:
        out = self._out
        x = self.arm.position
        G = len(GOALS)
        return TrialState(
            t=self.t,
            x=x,
            x_dot=self.arm.velocity,
            z=float(x[2]),
            q=self.arm.q,
            v_h=np.array(self._cmd.v),
            posterior=out.posterior if out else np.full(G, 1.0 / G),
            g_star=out.g_star if out else 0,
            C=out.C if out else 0.0,
            beta=(out.beta if self.spec.method is not Method.NA else 0.0) if out else 0.0,
            a_h=out.a_h if out else x,
            a_r=out.a_r if out else x,
            a_SA=out.a_SA if out else x,
            intent=self._intent,
            singular=self._singular,
            field=self._field,
            f_c=np.array(self._fref),
            m=self._m,
            target=self.target,
            events=tuple(self.events),
            grasp_phase=self.arm.grasp_status.phase.value,
            done=self.done,
            outcome=self.outcome,
            dims=3,
        )
