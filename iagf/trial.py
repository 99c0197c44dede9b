"""One trial, headless: the single pipeline that the browser, the evaluation, the demonstrations
and the study all drive.

Per 1 ms tick (:meth:`Trial.tick`)::

    every 1/policy_rate s (decision step):
        a_h = x + τ·v_h;  a_g = π_g(o_t);  P_t(g), g*, C, β;  a_r = Σ P(g)·a_g
        NA:             ẋ_d = v_h                      (raw human input)
        SA, IAGF-SA:    ẋ_d = (a_SA − x)/τ,  a_SA = (1 − β)·a_h + β·a_r
        field (always evaluated, applied in IAGF-SA only):
            IntGF(v_h, v_r,I; C)  ⊕  SinGF(v_h, v_r,S; m(q))  →  mode, d_h
    every tick:
        x_d = a_SA of the last decision step, held (``IAGFConfig.reference``)
        f_c = −K_d·d_h·ẋ (passive) or K_p·d_h·(x_d − x) + D_a·(ẋ_d − ẋ) (active);  0 in NA and SA
        Eq. 1 → operational-space torques → mj_step  (:class:`iagf.sim.arm.SimArm`)

Choices the paper leaves open, documented here:

* The robot only assists while the human commands: with ‖v_h‖ < ``min_speed`` the reference
  stops (ẋ_d = 0, x_d = x) and the arm holds — in every method. This is also what the input
  lease relies on: a stale or missing input holds the arm.
* x_d is the paper's a_SA, the blended next position x_k + τ·ẋ_d of decision step k, held
  until step k + 1 (``IAGFConfig.reference``, :class:`iagf.config.Reference`: the paper's text
  and the Franka controllers' practice), and ẋ_d the blended velocity; NA holds x_k + τ·v_h. With
  decision period T, Eq. 1 then settles near ẋ ≈ (K·τ + D)/(K·T/2 + D)·ẋ_d in every method; the
  stiffness field adds K_p·d_h to K — agile where the human agrees with the robot — with its
  matched damping D_a (``IAGFConfig.field_damping_ratio``, no overshoot), and the damping field
  adds K_d·d_h to D — sluggish where they disagree — under the controller's speed cap.
* With no human direction (‖v_h‖ < min_speed) no field is defined (d_h needs v_h), f_c = 0.
* v_r,I is the direction of π_{g*}'s action; v_r,S is the paper's sign(Δm)·Δx over consecutive
  decision steps, and, where that is undefined (the arm did not move), the direction of the
  manipulability gradient ∇_x m in the plane.
* Switch prompts: the first when the end-effector crosses the switching line on the way from
  the start to the first goal; S3's second when it crosses the same kind of line on the way
  from where the first prompt was heard to the second goal (:meth:`Layout.switch_line`).
* Items are where MuJoCo has them now: the policies' observations, the switching lines' goals,
  :attr:`Trial.goal_positions` (the simulated operator's view) and the metrics' final goal (its
  position when the grasp began) follow an item that was nudged — as the paper's camera does.

The 3-D mode beyond the paper (``TrialSpec(dims=3)``, issue #19) is :mod:`iagf.trial_3d`:
``Trial(spec)`` builds its :class:`~iagf.trial_3d.Trial3D`, the same pipeline on 3-vectors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from iagf.command import HumanCommand
from iagf.config import IAGFConfig, Reference
from iagf.decision import DecisionLoop, DecisionOutput, PolicyKind
from iagf.errors import CommandRefused, IAGFError
from iagf.events import EventKind, TrialEvent, TrialOutcome
from iagf.methods import Method
from iagf.field import (
    FieldMode,
    FieldSample,
    active_damping,
    fuse,
    guidance_force,
    intent_field,
    singularity_direction,
    singularity_field,
)
from iagf.policies.observation import PolicyObservation
from iagf.scenarios import GOALS, Scenario, Task
from iagf.sim.arm import SimArm
from iagf.sim.grasp import GraspPhase
from iagf.sim.scene import LAYOUTS

__all__ = [
    "HumanCommand",
    "Method",
    "Trial",
    "TrialEvent",
    "TrialSample",
    "TrialSpec",
    "TrialState",
    "load_decision",
]


DEVICES = ("joystick", "haptic")


@dataclass(frozen=True)
class TrialSpec:
    """What one trial is: method, task (hence scenario), device, desk layout and seed.

    timeout_s: the trial ends unsuccessfully after this much simulated time [s].
    policy: "act" (learned policies, the paper's method) or "analytic" (ablation, fast).
    use_intent_field / use_singularity_field: ablations of IntGF / SinGF in IAGF-SA.
    free_play: the browser's free play — grasping any item ends the trial successfully (the
        task's goals still seed the switch prompts, which free play does not use).
    dims: 2 — the paper's planar protocol (default) — or 3, the 3-D mode beyond the paper
        (:mod:`iagf.trial_3d`): the layout must support it (``Layout.dims``) and ACT in 3-D
        needs the 3-D weights (``iagf-sa collect --dims 3`` then ``iagf-sa train --dims 3``).
    """

    method: Method
    task: Task
    device: str = "joystick"
    layout: str = "default"
    seed: int = 0
    timeout_s: float = 60.0
    policy: str = "act"
    use_intent_field: bool = True
    use_singularity_field: bool = True
    free_play: bool = False
    config: IAGFConfig = field(default_factory=IAGFConfig)
    dims: int = 2

    def __post_init__(self) -> None:
        object.__setattr__(self, "method", Method.parse(self.method))
        if isinstance(self.task, str):
            object.__setattr__(self, "task", Task.parse(self.task))
        if not isinstance(self.task, Task):
            raise IAGFError(f"task must be a Task or a name like 'A->C', got {self.task!r}")
        if self.device not in DEVICES:
            raise IAGFError(f"device must be one of {DEVICES}, got {self.device!r}")
        if self.layout not in LAYOUTS:
            raise IAGFError(f"unknown layout {self.layout!r}; valid: {sorted(LAYOUTS)}")
        PolicyKind.parse(self.policy)
        if not (isinstance(self.seed, int) and not isinstance(self.seed, bool)):
            raise IAGFError(f"seed must be an integer, got {self.seed!r}")
        if not (math.isfinite(self.timeout_s) and self.timeout_s > 0):
            raise IAGFError(f"timeout_s must be > 0 [s], got {self.timeout_s!r}")
        if isinstance(self.dims, bool) or not isinstance(self.dims, int) or self.dims not in (2, 3):
            raise IAGFError(f"dims must be 2 (planar, the paper) or 3 (the 3-D mode), got {self.dims!r}")
        supported = tuple(getattr(LAYOUTS[self.layout], "dims", (2,)))
        if self.dims not in supported:
            fit = sorted(n for n, lay in LAYOUTS.items() if self.dims in getattr(lay, "dims", (2,)))
            raise IAGFError(f"layout {self.layout!r} supports dims {supported}, not {self.dims}; "
                            f"layouts with dims {self.dims}: {fit}")
        if self.dims == 3 and PolicyKind.parse(self.policy) is PolicyKind.ACT:
            from iagf.policies.store import weights_available

            if not weights_available(self.dims):
                raise IAGFError(f"policy 'act' in {self.dims}-D needs the {self.dims}-D weights (act3, encoder3), "
                                "which are not installed: run `iagf-sa collect --dims 3` and "
                                "`iagf-sa train --dims 3`, or use policy='analytic'")

    @property
    def scenario(self) -> Scenario:
        return self.task.scenario


@dataclass(frozen=True, eq=False)
class TrialSample:
    """One decision step's record: the paper's time series (SI units; plane vectors (2,), or
    world vectors (3,) in a 3-D trial).

    ``target`` is the goal the participant is currently asked to pursue (the schedule).
    ``field_mode`` is None where no field is defined; ``applied`` says whether f_c acted.
    """

    t: float
    x: NDArray[np.float64]
    x_dot: NDArray[np.float64]
    v_h: NDArray[np.float64]
    a_h: NDArray[np.float64]
    a_r: NDArray[np.float64]
    a_SA: NDArray[np.float64]
    posterior: NDArray[np.float64]
    g_star: int
    C: float
    beta: float
    field_mode: str | None
    d_h: float | None
    f_c: NDArray[np.float64]
    m: float
    target: str
    applied: bool


@dataclass(frozen=True, eq=False)
class TrialState:
    """A snapshot of a running trial (see :class:`TrialSample` for units)."""

    t: float
    x: NDArray[np.float64]
    x_dot: NDArray[np.float64]
    z: float
    q: NDArray[np.float64]
    v_h: NDArray[np.float64]
    posterior: NDArray[np.float64]
    g_star: int
    C: float
    beta: float
    a_h: NDArray[np.float64]
    a_r: NDArray[np.float64]
    a_SA: NDArray[np.float64]
    intent: FieldSample | None
    singular: FieldSample | None
    field: FieldSample | None
    f_c: NDArray[np.float64]
    m: float
    target: str
    events: tuple[TrialEvent, ...]
    grasp_phase: str
    done: bool
    outcome: str | None  # "success", "wrong_item", "timeout" or None while running
    dims: int = 2  # 2: plane vectors (2,); 3: world vectors (3,) (z = x[2] then)


def _clamp_to_workspace(r0: float, r1: float, box: tuple[float, float, float, float],
                        reach: float) -> tuple[float, float]:
    """(r0, r1) [m] moved into the box (x_min, x_max, y_min, y_max) and then within ``reach`` [m]
    of the base's axis (the nearest point of the disc, radially); unchanged when inside both."""
    lo0, hi0, lo1, hi1 = box
    r0 = min(max(r0, lo0), hi0)
    r1 = min(max(r1, lo1), hi1)
    d = math.hypot(r0, r1)
    if d > reach:
        r0, r1 = r0 * (reach / d), r1 * (reach / d)
    return r0, r1


@lru_cache(maxsize=1)
def _encoder():
    """The packaged command encoder (stateless, so one instance serves every trial)."""
    from iagf.policies.encoder import CommandEncoder

    return CommandEncoder.load()


@lru_cache(maxsize=1)
def _encoder3():
    """The packaged 3-D command encoder (``encoder3``), shared like :func:`_encoder`."""
    from iagf.policies.encoder import CommandEncoder

    return CommandEncoder.load(dims=3)


def load_decision(policy: str, config: IAGFConfig, dims: int = 2) -> DecisionLoop:
    """A fresh decision loop over the packaged policies (``"act"`` or ``"analytic"``) for
    ``dims`` 2 (planar) or 3 (the 3-D weights ``act3`` / ``encoder3``).

    Policies keep per-trial state (temporal ensembling, path progress), so every trial gets
    its own instances; the stateless encoder is shared.
    """
    from iagf.policies.act import ACTPolicies
    from iagf.policies.analytic import AnalyticPolicies

    kind = PolicyKind.parse(policy)
    if dims == 2:
        policies = ACTPolicies.load() if kind is PolicyKind.ACT else AnalyticPolicies(horizon=config.horizon)
        return DecisionLoop(policies, _encoder(), config=config)
    if dims != 3:
        raise IAGFError(f"dims must be 2 or 3, got {dims!r}")
    policies = (ACTPolicies.load(dims=3) if kind is PolicyKind.ACT
                else AnalyticPolicies(horizon=config.horizon, dims=3))
    return DecisionLoop(policies, _encoder3(), config=config)


class Trial:
    """One trial of :class:`TrialSpec`, stepped one 1 ms tick at a time.

    Not thread-safe: one owner (a session's loop thread, or a headless driver) calls
    :meth:`set_command`, :meth:`tick` and reads :attr:`state`.

    ``Trial(spec)`` with ``spec.dims == 3`` builds the 3-D trial, :class:`iagf.trial_3d.Trial3D`
    (a subclass): the planar tick below stays as it is, with no per-tick test of the mode.
    """

    #: 2: the paper's planar trial; :class:`iagf.trial_3d.Trial3D` has 3.
    dims = 2

    def __new__(cls, spec: TrialSpec, *args, **kwargs):
        if cls is Trial and isinstance(spec, TrialSpec) and spec.dims == 3:
            from iagf.trial_3d import Trial3D

            cls = Trial3D
        return super().__new__(cls)

    def __init__(self, spec: TrialSpec, *, decision: DecisionLoop | None = None) -> None:
        if not isinstance(spec, TrialSpec):
            raise IAGFError(f"spec must be a TrialSpec, got {type(spec).__name__}")
        self.spec = spec
        cfg = spec.config
        self.config = cfg
        self.arm = SimArm(LAYOUTS[spec.layout], config=cfg, seed=spec.seed)
        self.decision = decision if decision is not None else load_decision(spec.policy, cfg)
        self.decision.reset()
        self.dt = float(self.arm.model.opt.timestep)
        self.ticks_per_decision = max(1, int(round(cfg.policy_period / self.dt)))
        self._tick = 0
        self._cmd = HumanCommand.zero()
        self._grasp_was_down = False
        self.events: list[TrialEvent] = []
        self.samples: list[TrialSample] = []
        self.done = False
        self.outcome: str | None = None
        self.start_goal_positions = self.goal_positions  # where the items stood at the start
        self._goal_at_grasp: NDArray[np.float64] | None = None
        self._workspace = tuple(float(v) for v in self.arm.layout.workspace)
        self._reach = float(self.arm.layout.reach)
        x = self.arm.x
        self._x_d = x.copy()
        self._xd_dot = np.zeros(2)
        self._f_mode: FieldMode | None = None
        self._f_dh = 0.0
        self._f_Da = 0.0
        self._f_c = np.zeros(2)
        self._reference = cfg.reference
        self._anchor = (float(x[0]), float(x[1]))
        self._set_held(*self._anchor)
        self._tick_decided = 0
        self._prompts: list[float] = []
        self._line_origin: NDArray[np.float64] | None = None  # None: from the layout's start
        self._switch_line = self.arm.layout.switch_line(self.goal_positions[spec.task.goals[0]])
        self._x_prev_decision = x.copy()
        self._m_prev = self.arm.manipulability()
        self._m = self._m_prev
        self._out: DecisionOutput | None = None
        self._intent: FieldSample | None = None
        self._singular: FieldSample | None = None
        self._field: FieldSample | None = None

    # -- input --------------------------------------------------------------------------------

    def set_command(self, cmd: HumanCommand) -> None:
        """The latest human command; held until replaced. Refuses speeds above the cap."""
        if not isinstance(cmd, HumanCommand):
            raise CommandRefused(f"cmd must be a HumanCommand, got {type(cmd).__name__}")
        if cmd.v.shape != (2,):
            raise CommandRefused(f"a planar trial takes a 2-component command, got {cmd.v.shape[0]} components")
        speed = float(np.hypot(cmd.v[0], cmd.v[1]))
        if not math.isfinite(speed) or speed > self.config.max_speed * (1 + 1e-9):
            raise CommandRefused(f"|v| = {speed} m/s is not finite or exceeds {self.config.max_speed} m/s")
        self._cmd = cmd

    # -- stepping -----------------------------------------------------------------------------

    @property
    def t(self) -> float:
        return self._tick * self.dt

    @property
    def target(self) -> str:
        """The goal the participant is currently asked to pursue."""
        return self.spec.task.goals[min(len(self._prompts), len(self.spec.task.goals) - 1)]

    @property
    def prompts(self) -> tuple[float, ...]:
        return tuple(self._prompts)

    @property
    def decision_output(self) -> DecisionOutput | None:
        """The latest decision step's output (read-only; None before the first)."""
        return self._out

    def step(self, cmd: HumanCommand, duration_s: float) -> TrialState:
        """Set ``cmd`` and advance ``duration_s`` [s] (or until the trial ends)."""
        self.set_command(cmd)
        n = max(1, int(round(duration_s / self.dt)))
        for _ in range(n):
            if self.done:
                break
            self.tick()
        return self.state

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
        # x_d and f_c in Python floats (the same IEEE operations as on (2,) arrays)
        x0, x1, v0, v1 = self.arm._measured_xy()
        s0, s1 = self._vref
        if not self._idle:
            h = self.config.horizon
            ref = self._reference
            if ref is Reference.PATH:
                e = (self._tick - self._tick_decided) * self.dt
                a0, a1 = self._anchor
                r0, r1 = a0 + e * s0, a1 + e * s1
            elif ref is Reference.HELD:
                r0, r1 = self._held
            else:
                r0, r1 = x0 + h * s0, x1 + h * s1
            # x_d kept inside the workspace (the held one is, from its decision step): a reference
            # that would leave it stops at the edge and ẋ_d = (x_d − x)/τ, so it slides along it
            if ref is Reference.HELD:  # the held x_d's clamp, computed once per decision step
                moved = self._held_clamped
                if moved is not None:
                    r0, r1 = moved
                    s0, s1 = (r0 - x0) / h, (r1 - x1) / h
            else:
                c0, c1 = _clamp_to_workspace(r0, r1, self._workspace, self._reach)
                if c0 != r0 or c1 != r1:
                    r0, r1 = c0, c1
                    s0, s1 = (r0 - x0) / h, (r1 - x1) / h
            self._ref = (r0, r1)
        else:
            r0, r1 = self._ref  # held where idling began
        mode = self._f_mode
        if mode is FieldMode.PASSIVE:
            k = -self.config.K_d * self._f_dh
            f0, f1 = k * v0, k * v1
        elif mode is FieldMode.ACTIVE:
            k = self.config.K_p * self._f_dh
            c = self._f_Da
            f0, f1 = k * (r0 - x0) + c * (s0 - v0), k * (r1 - x1) + c * (s1 - v1)
        else:
            f0 = f1 = 0.0
        self._fref = (f0, f1)
        try:
            self.arm._tick_xy(r0, r1, s0, s1, f0, f1)
        except CommandRefused as exc:
            self.events.append(TrialEvent(self.t, "command_refused", detail=str(exc)))
            self.arm.hold()
        self._tick += 1
        self._check_grasp()
        if not self.done and self._tick * self.dt >= self.spec.timeout_s - 1e-12:  # self.t
            self._finish("timeout")
            self.events.append(TrialEvent(self.t, "timeout"))

    # -- the decision step ----------------------------------------------------------------------

    def _decide(self) -> None:
        cfg = self.config
        arm = self.arm
        x = arm.x
        x_dot = arm.x_dot
        v_h = np.array(self._cmd.v, dtype=float)
        grasping = arm.grasp_primitive.active
        gripper = 1.0 if grasping else 0.0
        items = arm.item_positions()  # live MuJoCo poses: an item nudged is assisted where it is now
        items_xy = np.array([items[g][:2] for g in GOALS])
        obs = PolicyObservation.make(x, arm.z, gripper, items_xy)
        out = self.decision.step(obs, v_h)
        self._out = out
        self._idle = bool(math.hypot(v_h[0], v_h[1]) < cfg.min_speed) or grasping
        method = self.spec.method
        if self._idle:
            xd_dot = np.zeros(2)
            self._x_d = x.copy()
        elif method is Method.NA:
            xd_dot = v_h
        else:
            xd_dot = (out.a_SA - x) / cfg.horizon
        s = math.hypot(xd_dot[0], xd_dot[1])
        if s > cfg.max_speed:
            xd_dot = xd_dot * (cfg.max_speed / s)
        self._xd_dot = xd_dot
        self._anchor = (float(x[0]), float(x[1]))
        self._tick_decided = self._tick
        # the held x_d kept inside the workspace box, ẋ_d made consistent with it on a clamped axis
        h = cfg.horizon
        x0, x1 = self._anchor
        s0, s1 = self._vref
        r0, r1 = _clamp_to_workspace(x0 + h * s0, x1 + h * s1, self._workspace, self._reach)
        if self._reference is Reference.HELD:
            self._vref = ((r0 - x0) / h, (r1 - x1) / h)
        self._set_held(r0, r1)
        # manipulability and the singularity direction over consecutive decision steps
        m_now = arm.manipulability()
        v_r_S = singularity_direction(self._m_prev, m_now, self._x_prev_decision, x)
        if v_r_S is None and not self._idle and m_now <= cfg.m_th:  # only where SinGF needs it
            g = arm.manipulability_gradient()[:2]
            ng = math.hypot(g[0], g[1])
            v_r_S = g / ng if ng > 1e-12 else None
        self._conclude_decision(out, v_h, x, x_dot, m_now, v_r_S, items_xy)

    def _conclude_decision(self, out: DecisionOutput, v_h, x, x_dot, m_now: float, v_r_S,
                           goals) -> None:
        """The decision step's end, the same in every mode: the fields and f_c along v_h, what
        the tick applies of them, the switch prompts and the step's :class:`TrialSample`.

        ``goals`` (G, dims): where each goal stands now (the plane position of each item; in 3-D
        its goal point), the switching line's heading; vectors have the trial's dims.
        """
        cfg = self.config
        arm = self.arm
        method = self.spec.method
        self._m_prev, self._m = m_now, m_now
        self._x_prev_decision = x.copy()
        intent, singular, fused, f_c = self._fields(v_h, out, m_now, v_r_S, x, x_dot)
        self._intent, self._singular, self._field = intent, singular, fused
        applied = method is Method.IAGF_SA and fused is not None
        self._f_mode = fused.mode if applied else None
        self._f_dh = fused.d_h if applied else 0.0
        self._f_Da = (
            active_damping(cfg.K_p * fused.d_h, K=cfg.K, M=cfg.M, zeta=cfg.field_damping_ratio)
            if applied and fused.mode is FieldMode.ACTIVE
            else 0.0
        )
        # switch prompts: crossing the line on the way to the goal pursued now
        n_switch = len(self.spec.task.goals) - 1
        if len(self._prompts) < n_switch and not self.done:
            # the line on the way to the goal pursued now, toward where that item stands now
            heading = goals[GOALS.index(self.spec.task.goals[len(self._prompts)])]
            self._switch_line = arm.layout.switch_line(heading, origin=self._line_origin)
            if self._switch_line.signed_distance(x) >= 0.0:
                self._prompts.append(self.t)
                self.events.append(TrialEvent(self.t, "switch_prompt", goal=self.target))
                self._line_origin = x.copy()
        self.samples.append(
            TrialSample(
                t=self.t,
                x=x,
                x_dot=x_dot,
                v_h=v_h,
                a_h=out.a_h,
                a_r=out.a_r,
                a_SA=out.a_SA if method is not Method.NA else out.a_h,
                posterior=out.posterior,
                g_star=out.g_star,
                C=out.C,
                beta=out.beta if method is not Method.NA else 0.0,
                field_mode=fused.mode.value if fused is not None else None,
                d_h=fused.d_h if fused is not None else None,
                f_c=f_c,
                m=m_now,
                target=self.target,
                applied=applied,
            )
        )

    def _fields(self, v_h, out: DecisionOutput, m_now: float, v_r_S, x, x_dot):
        """IntGF, SinGF and their fusion along the human's direction, and f_c (zero unless applied).

        Returns (intent, singular, fused, f_c); the fields are None where not defined.
        """
        cfg = self.config
        intent = singular = fused = None
        if not self._idle:
            v_hat = v_h / self._length(v_h)
            if self.spec.use_intent_field and np.any(out.v_r_I):
                intent = intent_field(v_hat, out.v_r_I, C=out.C, C_th=cfg.C_th, d1=cfg.d1)
            if self.spec.use_singularity_field:
                singular = singularity_field(v_hat, v_r_S, m=m_now, m_th=cfg.m_th, m_crit=cfg.m_crit, d1=cfg.d1)
            if intent is not None:
                fused = fuse(intent, singular, alpha=cfg.alpha)
            else:
                fused = singular
        applied = self.spec.method is Method.IAGF_SA and fused is not None
        if applied:
            D_a = 0.0
            if fused.mode is FieldMode.ACTIVE:
                D_a = active_damping(cfg.K_p * fused.d_h, K=cfg.K, M=cfg.M, zeta=cfg.field_damping_ratio)
            f_c = guidance_force(fused, K_p=cfg.K_p, K_d=cfg.K_d, x_d=self._decided_reference(x), x=x,
                                 x_dot=x_dot, xd_dot=self._xd_dot, D_a=D_a)
        else:
            f_c = np.zeros(self.dims)
        return intent, singular, fused, f_c

    @staticmethod
    def _length(v) -> float:
        """‖v‖ of a plane vector (the planar trial's hypot; :class:`iagf.trial_3d.Trial3D` has its own)."""
        return math.hypot(v[0], v[1])

    _idle = True

    @property
    def goal_positions(self) -> dict[str, NDArray[np.float64]]:
        """Every item's current plane position [m] (MuJoCo), by name: what the policies, the
        switching lines and the simulated operator see."""
        items = self.arm.item_positions()
        return {g: items[g][:2].copy() for g in GOALS}

    def _set_held(self, r0: float, r1: float) -> None:
        """Hold x_d = (r0, r1) [m] until the next decision step; ``_held_clamped`` is what the
        tick's workspace clamp makes of it (None: unchanged), the same on every tick of the step."""
        self._held = (r0, r1)
        c = _clamp_to_workspace(r0, r1, self._workspace, self._reach)
        self._held_clamped = None if c == (r0, r1) else c

    def _decided_reference(self, x) -> NDArray[np.float64]:
        """x_d [m] on the decision step's own tick (see :class:`iagf.config.Reference`)."""
        if self._idle:
            return np.array(x, dtype=float)
        if self._reference is Reference.PATH:
            return np.array(self._anchor)
        if self._reference is Reference.HELD:
            return np.array(self._held)
        r = np.asarray(x, dtype=float) + self.config.horizon * self._xd_dot
        return np.array(_clamp_to_workspace(float(r[0]), float(r[1]), self._workspace, self._reach))

    @property
    def f_c(self) -> NDArray[np.float64]:
        """The guidance force [N] applied on the latest tick (zero in NA and SA), a copy."""
        return np.array(self._fref)

    # the reference x_d [m], ẋ_d [m/s] and f_c [N], kept as floats for the 1 kHz loop
    @property
    def _x_d(self) -> NDArray[np.float64]:
        return np.array(self._ref)

    @_x_d.setter
    def _x_d(self, value) -> None:
        self._ref = (float(value[0]), float(value[1]))

    @property
    def _xd_dot(self) -> NDArray[np.float64]:
        return np.array(self._vref)

    @_xd_dot.setter
    def _xd_dot(self, value) -> None:
        self._vref = (float(value[0]), float(value[1]))

    @property
    def _f_c(self) -> NDArray[np.float64]:
        return np.array(self._fref)

    @_f_c.setter
    def _f_c(self, value) -> None:
        self._fref = (float(value[0]), float(value[1]))

    # -- grasping -----------------------------------------------------------------------------

    def _handle_grasp_button(self) -> None:
        down = self._cmd.grasp
        if down and not self._grasp_was_down and not self.arm.grasp_primitive.active:
            self._goal_at_grasp = self.goal_positions[self.spec.task.final_goal]
            self.arm.start_grasp()
            self.events.append(TrialEvent(self.t, "grasp_start"))
        self._grasp_was_down = down

    def _check_grasp(self) -> None:
        status = self.arm.grasp_primitive.status
        if status.t_done is None or not status.phase.finished:  # t_done: set only when finished
            return
        if getattr(self, "_grasp_seen", None) == status.t_done:
            return
        self._grasp_seen = status.t_done
        final = self.spec.task.final_goal
        if status.phase is GraspPhase.GRASPED and self.spec.free_play:
            self.events.append(TrialEvent(self.t, "grasp_success", goal=status.item))
            self._finish("success")
        elif status.phase is GraspPhase.GRASPED and status.item == final and len(self._prompts) >= len(self.spec.task.goals) - 1:
            self.events.append(TrialEvent(self.t, "grasp_success", goal=status.item))
            self._finish("success")
        elif status.phase is GraspPhase.GRASPED:
            self.events.append(TrialEvent(self.t, "grasp_wrong", goal=status.item))
            self._finish("wrong_item")
        else:
            self.events.append(TrialEvent(self.t, "grasp_missed"))

    def _finish(self, outcome: str) -> None:
        self.done = True
        self.outcome = outcome
        self._xd_dot = np.zeros(2)
        self._f_mode = None

    # -- reading ------------------------------------------------------------------------------

    @property
    def state(self) -> TrialState:
        out = self._out
        x = self.arm.x
        zero = np.zeros(2)
        G = len(GOALS)
        return TrialState(
            t=self.t,
            x=x,
            x_dot=self.arm.x_dot,
            z=self.arm.z,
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
            f_c=self._f_c.copy() if self._f_c is not None else zero,
            m=self._m,
            target=self.target,
            events=tuple(self.events),
            grasp_phase=self.arm.grasp_status.phase.value,
            done=self.done,
            outcome=self.outcome,
        )

    # -- the paper's objective metrics ----------------------------------------------------------

    @property
    def t_grasp(self) -> float | None:
        """Start [s] of the grasp that succeeded (the participant's grasp command), else None."""
        if self.outcome != "success":
            return None
        starts = [e.t for e in self.events if e.kind == "grasp_start"]
        return starts[-1] if starts else None

    def metrics(self) -> dict[str, float]:
        """The four objective metrics (:mod:`iagf.metrics`) of this trial so far.

        Completion time runs from the trial start to the grasp command that succeeded: the grasp
        primitive that follows takes the same time in every method, so it is left out. The
        alignment radius is about the final goal (:data:`iagf.metrics.ALIGNMENT_RADIUS`), where it
        stood when the last grasp began (where it stands now without a grasp).
        """
        from iagf.metrics import trial_metrics

        s = self.samples
        if not s:
            raise IAGFError("the trial has no samples yet: step it first")
        tg = self.t_grasp
        if tg is not None:
            tg = min(max(tg, s[0].t), s[-1].t)
        return trial_metrics(
            np.array([k.t for k in s]),
            np.array([k.x for k in s]),
            np.array([k.a_h for k in s]),
            np.array([k.a_r for k in s]),
            np.array([k.m for k in s]),
            self._goal_at_grasp if self._goal_at_grasp is not None else self.goal_positions[self.spec.task.final_goal],
            t_grasp=tg,
        ).as_dict()
