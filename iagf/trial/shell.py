"""The trial's stepping shell: :class:`Trial` steps the pure pieces one 1 ms tick at a time.

Per tick (:meth:`Trial.tick`): on the decision period the decision step (:meth:`Trial._decide`:
the arm's state read in one call (``SimArm.decision_read``), the decision loop — with the planar
ACT policies the two in one compiled call, :func:`~iagf.trial.decide_kernel.read_and_decide` —
:func:`~iagf.trial.reference.commanded_velocity`, :func:`~iagf.trial.reference.plan_reference`,
:func:`~iagf.trial.guidance.fields_along`, :meth:`~iagf.trial.guidance.Guidance.of_length`,
:meth:`~iagf.trial.prompter.SwitchPrompter.step`;
the fields' :class:`~iagf.field.FieldSample` objects are built from their floats when the state
is read);
then the grasp button, :func:`~iagf.trial.reference.tick_reference`,
:meth:`~iagf.trial.guidance.Guidance.force` and the arm's step (Eq. 1); after it the grasp judge
(:func:`~iagf.trial.grasp_judge.judge_grasp`) and the timeout. The decision step's
:class:`~iagf.trial.sample.TrialSample` is completed on its own tick with the f_c that tick
applies. The shell keeps the tick's x_d, ẋ_d and f_c as float tuples (the arm's float entries:
``SimArm._tick_guided_xy``, where the compiled tick evaluates f_c from :attr:`Guidance.law`, else
``_tick_xy`` with :meth:`Guidance.force`); :meth:`Trial.run` steps the stretches between decision
steps in which only the arm moves in one call of the arm's loop (``SimArm._run_xy``), and the
decision step's own tick in one more, bit for bit what as many ticks do. Everything dimension-specific is in the few hooks that
:class:`iagf.trial.shell_3d.Trial3D` overrides.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
from numpy.typing import NDArray

from iagf.command import HumanCommand
from iagf.config import Reference
from iagf.decision import DecisionLoop, DecisionOutput
from iagf.errors import CommandRefused, IAGFError
from iagf.events import EventKind, TrialEvent, TrialOutcome
from iagf.field import FieldMode, _singularity_direction, samples_of
from iagf.metrics import sample_metrics
from iagf.policies.observation import PolicyObservation
from iagf.records import project, record
from iagf.scenarios import GOALS
from iagf.sim.arm import SimArm
from iagf.sim.scene import LAYOUTS, SwitchLine
from iagf.trial.decide_kernel import decide_and_guide
from iagf.trial.grasp_judge import judge_grasp
from iagf.trial.guidance import NO_GUIDANCE, Guidance, fields_along
from iagf.trial.guide_kernel import (R_D_A, R_FUSED, R_FUSED_D_H, R_GRADIENT, R_HELD, R_HELD_TICK, R_IDLE,
                                     R_INTENT, R_K, R_LAW, R_MOVED, R_SINGULAR, R_SIZE, R_XD_DOT,
                                     SINGULAR_EPS, pack_guide_params)
from iagf.trial.policies import load_decision
from iagf.trial.prompter import SwitchPrompter
from iagf.trial.reference import ReferencePlan, commanded_velocity, plan_reference, tick_reference
from iagf.trial.sample import TrialSample, TrialState
from iagf.trial.spec import TrialSpec
from iagf.trial.workspace import PlaneWorkspace

#: :func:`~iagf.trial.guidance.fields_along` where no field is defined (idle, or before the first decision step).
_NO_FIELDS = (None, None, None, None)
#: the guide kernel's mode codes (iagf.trial.guide_kernel: 0 none, −1 passive, +1 active)
_MODE_OF_CODE = {0.0: None, -1.0: FieldMode.PASSIVE, 1.0: FieldMode.ACTIVE}


def _field_lengths_of(g: list[float], at: int) -> tuple | None:
    """The :data:`iagf.field.FieldLengths` (mode, d2, d_h, v̂_h, v̂_r) of the guide kernel's field
    at ``g[at:at + FIELD_SIZE]``, None where it is not defined."""
    if not g[at]:
        return None
    return _MODE_OF_CODE[g[at + 1]], g[at + 2], g[at + 3], (g[at + 4], g[at + 5]), (g[at + 6], g[at + 7])

#: The trial class of each dims (2: :class:`Trial`; 3: registered by :mod:`iagf.trial.shell_3d`).
TRIAL_OF_DIMS: dict[int, type] = {}


class Trial:
    """One trial of :class:`~iagf.trial.spec.TrialSpec`, stepped one 1 ms tick at a time.

    Not thread-safe: one owner (a session's loop thread, or a headless driver) calls
    :meth:`set_command`, :meth:`tick` and reads :attr:`state`.

    ``Trial(spec)`` with ``spec.dims == 3`` builds the 3-D trial, :class:`iagf.trial.Trial3D`
    (a subclass): the same shell on 3-vectors.
    """

    #: 2: the paper's planar trial; :class:`iagf.trial.Trial3D` has 3.
    dims = 2
    _command_shape = "a planar trial takes a 2-component command"

    def __new__(cls, spec: TrialSpec, *args, **kwargs):
        if cls is Trial and isinstance(spec, TrialSpec):
            cls = TRIAL_OF_DIMS.get(spec.dims, Trial)
        return super().__new__(cls)

    def __init__(self, spec: TrialSpec, *, decision: DecisionLoop | None = None) -> None:
        if not isinstance(spec, TrialSpec):
            raise IAGFError(f"spec must be a TrialSpec, got {type(spec).__name__}")
        if spec.dims != self.dims:
            raise IAGFError(f"{type(self).__name__} needs a spec with dims {self.dims}, got dims {spec.dims}")
        if decision is not None and getattr(decision, "dims", 2) != self.dims:
            raise IAGFError(f"a {self.dims}-D trial needs a {self.dims}-D decision loop, "
                            f"got dims {getattr(decision, 'dims', 2)}")
        self.spec = spec
        cfg = spec.config
        self.config = cfg
        self.arm = SimArm(LAYOUTS[spec.layout], config=cfg, seed=spec.seed, dims=self.dims)
        self.decision = decision if decision is not None else load_decision(spec.policy, cfg, dims=self.dims)
        self.decision.reset()
        self.dt = float(self.arm.model.opt.timestep)
        self.ticks_per_decision = max(1, int(round(cfg.policy_period / self.dt)))
        self.events: list[TrialEvent] = []
        self.samples: list[TrialSample] = []
        self.done = False
        self.outcome: TrialOutcome | None = None
        self.start_goal_positions = self.goal_positions  # where the items stood at the start
        self._tick = 0
        self._cmd = HumanCommand.zero(self.dims)
        self._grasp_was_down = False
        self._grasp_seen: float | None = None
        self._goal_at_grasp: NDArray[np.float64] | None = None
        self._workspace = self._make_workspace()
        self._reference = cfg.reference
        x = self._position()
        x_k = tuple([float(c) for c in x])
        zero = (0.0,) * self.dims
        self._plan = ReferencePlan(anchor=x_k, xd_dot=zero, held=x_k, held_tick=None)
        self._tick_decided = 0
        self._idle = True
        self._ref, self._sref, self._fref = x_k, zero, zero  # the last tick's x_d, ẋ_d, f_c
        self._guidance = NO_GUIDANCE
        self._prompter = SwitchPrompter(spec.task.goals, origin=self._first_line_origin())
        self._switch_line = self.arm.layout.switch_line(self.goal_positions[spec.task.goals[0]],
                                                        origin=self._prompter.origin)
        self._x_prev_decision = x_k
        self._m_prev = self.arm.manipulability()
        self._m = self._m_prev
        self._out: DecisionOutput | None = None
        self._lengths, self._samples = _NO_FIELDS, None  # the fields of the latest decision step (_fields)
        self._pending: tuple | None = None  # (decision output, the sample's other fields), less the tick's f_c
        # the planar ACT loop's step and the arm's read in one compiled call (_read_and_decide),
        # where the loop's goals are the items the read gives, in that order
        self._fused_decision = (self.dims == 2 and getattr(self.decision, "act_compiled", False)
                                and tuple(getattr(self.decision, "goals", ())) == GOALS)
        if self._fused_decision:  # and what the step makes of the loop's output, in the same call
            ws = self._workspace
            self._guide_params = pack_guide_params(
                cfg, blends=spec.method.blends, applies_field=spec.method.applies_field,
                use_intent=spec.use_intent_field, use_singularity=spec.use_singularity_field,
                box=ws.box, reach=ws.reach)
        self._measure = self.arm._measured_xy if self.dims == 2 else self.arm._measured_xyz
        self._step_arm = self.arm._tick_xy if self.dims == 2 else self.arm._tick_xyz
        self._step_guided = self.arm._tick_guided_xy if self.dims == 2 else self.arm._tick_guided_xyz

    # -- the dimension's hooks (the planar ones; Trial3D has its own) ------------------------------

    def _make_workspace(self):
        lay = self.arm.layout
        return PlaneWorkspace(tuple(float(v) for v in lay.workspace), float(lay.reach))

    def _first_line_origin(self) -> NDArray[np.float64] | None:
        return None  # the layout's start

    def _position(self) -> NDArray[np.float64]:
        return self.arm.x

    def _velocity(self) -> NDArray[np.float64]:
        return self.arm.x_dot

    def _height(self, x) -> float:
        return self.arm.z

    def _decision_inputs(self, gripper: float) -> tuple:
        """(x [m], m(q), ẋ [m/s], the policies' observation, the goals' points (G, dims) [m] where
        the items stand now) at the decision step, on one kinematics pass: the planar arm's
        :meth:`~iagf.sim.arm.SimArm.decision_read`, one compiled call. The observation is the
        arm's own state, valid by construction (MuJoCo's floats; a non-finite one would give
        non-finite actions, which the decision loop refuses), so it is built unchecked."""
        x, m, x_dot, z, items_xy = self.arm.decision_read(GOALS)  # live: an item nudged is assisted where it is now
        return x, m, x_dot, record(PolicyObservation, x=x, z=z, gripper=gripper, items=items_xy), items_xy

    def _read_and_decide(self, v_h: NDArray[np.float64], grasping: bool) -> tuple:
        """(x [m], m(q), ẋ [m/s], the goals' points (G, dims) [m], the decision loop's
        :class:`~iagf.decision.DecisionOutput`, the guide) of the decision step with the human
        command v_h (dims,) [m/s] (checked by :meth:`set_command`), a grasp running or not:
        :meth:`_decision_inputs` then ``DecisionLoop.step`` (the guide None: :meth:`_guide`
        computes it); with the planar compiled ACT loop, the two and the guide in one compiled
        call (:func:`iagf.trial.decide_kernel.decide_and_guide`, the same floats; the guide is
        :func:`iagf.trial.guide_kernel.guide`'s result as a list)."""
        dl = self.decision
        gripper = 1.0 if grasping else 0.0
        if self._fused_decision:
            out, a_g = dl._buffers()
            guided = np.empty(R_SIZE)
            xp = self._x_prev_decision
            count, (x, m, x_dot, _, items) = self.arm.decision_read(
                GOALS, decide_and_guide, gripper, *dl._act_arguments(v_h, a_g, out),
                self._guide_params, grasping, self._m_prev, xp[0], xp[1], guided)
            return x, m, x_dot, items, dl._act_output(count, a_g, out), guided.tolist()
        x, m, x_dot, obs, items = self._decision_inputs(gripper)
        return x, m, x_dot, items, dl.step(obs, v_h), None

    @staticmethod
    def _length(v) -> float:
        """‖v‖ of a plane vector, √(v₀² + v₁²): the compiled decision step's arithmetic
        (:mod:`iagf.trial.guide_kernel`), which C's hypot would round apart from in the last bit."""
        return math.sqrt(v[0] * v[0] + v[1] * v[1])

    @staticmethod
    def _command_speed(v) -> float:
        """‖v‖ of a planar command's velocity array (nan where a component is nan)."""
        v0, v1 = v.tolist()
        return math.hypot(v0, v1)

    @property
    def goal_positions(self) -> dict[str, NDArray[np.float64]]:
        """Every item's current plane position [m] (MuJoCo), by name: what the policies, the
        switching lines and the simulated operator see."""
        items = self.arm.item_positions()
        return {g: items[g][:2].copy() for g in GOALS}

    # -- input --------------------------------------------------------------------------------

    def set_command(self, cmd: HumanCommand) -> None:
        """The latest human command (``dims`` components [m/s]); held until replaced. Refuses
        speeds above the cap."""
        if not isinstance(cmd, HumanCommand):
            raise CommandRefused(f"cmd must be a HumanCommand, got {type(cmd).__name__}")
        if cmd.v.shape != (self.dims,):
            raise CommandRefused(f"{self._command_shape}, got {cmd.v.shape[0]} components")
        speed = self._command_speed(cmd.v)
        if not math.isfinite(speed) or speed > self.config.max_speed * (1 + 1e-9):
            raise CommandRefused(f"|v| = {speed} m/s is not finite or exceeds {self.config.max_speed} m/s")
        self._cmd = cmd

    # -- reading ------------------------------------------------------------------------------

    @property
    def t(self) -> float:
        """Trial time [s]: ticks stepped × dt."""
        return self._tick * self.dt

    @property
    def target(self) -> str:
        """The goal the participant is currently asked to pursue."""
        return self._prompter.target

    @property
    def prompts(self) -> tuple[float, ...]:
        """Trial times [s] of the switch prompts so far."""
        return self._prompter.prompts

    @property
    def switch_line(self) -> SwitchLine:
        """The switching line (plane, in 3-D) checked at the latest decision step."""
        return self._switch_line

    @property
    def workspace(self):
        """The workspace x_d is kept in (:class:`~iagf.trial.workspace.PlaneWorkspace`; in 3-D
        :class:`~iagf.trial.workspace.VolumeWorkspace`, with the arm's reach ball)."""
        return self._workspace

    @property
    def decision_output(self) -> DecisionOutput | None:
        """The latest decision step's output (read-only; None before the first)."""
        return self._out

    def _fields(self):
        """(IntGF, SinGF, fused) :class:`~iagf.field.FieldSample` of the latest decision step
        (None where not defined), built from its floats on the first read after it."""
        if self._samples is None:
            cfg = self.config
            self._samples = samples_of(self._lengths, d1=cfg.d1, alpha=cfg.alpha)
        return self._samples

    def _fc_now(self) -> tuple[float, ...]:
        """f_c [N] of the latest tick: the shell's, or the arm's compiled tick's (``_fref`` None)."""
        f = self._fref
        return self.arm._guided_fc() if f is None else f

    @property
    def f_c(self) -> NDArray[np.float64]:
        """The guidance force f_c [N] (dims,) applied on the latest tick (zero in NA and SA), a copy."""
        return np.array(self._fc_now())

    @property
    def x_d(self) -> NDArray[np.float64]:
        """The reference x_d [m] (dims,) of the latest tick (inside the workspace), a copy."""
        return np.array(self._ref)

    @property
    def xd_dot(self) -> NDArray[np.float64]:
        """The reference velocity ẋ_d [m/s] (dims,) of the latest tick, a copy."""
        return np.array(self._sref)

    @property
    def state(self) -> TrialState:
        """The trial now (:class:`TrialState`): the decision step's fields projected from its output."""
        out = self._out
        x = self._position()
        intent, singular, fused = self._fields()
        if out is None:
            G = len(GOALS)
            out = SimpleNamespace(posterior=np.full(G, 1.0 / G), g_star=0, C=0.0, beta=0.0, a_h=x, a_r=x, a_SA=x)
        return project(
            out, TrialState,
            t=self.t, x=x, x_dot=self._velocity(), z=self._height(x), q=self.arm.q,
            v_h=np.array(self._cmd.v),
            beta=out.beta if self.spec.method.blends else 0.0,
            intent=intent, singular=singular, field=fused,
            f_c=np.array(self._fc_now()), m=self._m, target=self.target, events=tuple(self.events),
            grasp_phase=self.arm.grasp_status.phase.value, done=self.done, outcome=self.outcome,
            dims=self.dims,
        )

    # -- stepping -----------------------------------------------------------------------------

    def step(self, cmd: HumanCommand, duration_s: float) -> TrialState:
        """Set ``cmd`` and advance ``duration_s`` [s] (or until the trial ends)."""
        self.set_command(cmd)
        self.run(max(1, int(round(duration_s / self.dt))))
        return self.state

    def run(self, ticks: int) -> int:
        """Advance ``ticks`` ticks, or until the trial ends (returns the ticks advanced): what as
        many :meth:`tick` calls do, bit for bit. The stretches in which only the arm moves — no
        decision step, no grasp button or primitive, a reference constant over the stretch
        (HELD, or idle), no sample pending, no timeout — go to the arm's compiled loop in one
        call (``SimArm._run_xy``), and so does a decision step's own tick, with the stretch
        after it, under the same conditions (:meth:`_run_decision_ticks`, after :meth:`_decide`);
        every other tick is :meth:`tick`'s."""
        start = self._tick
        end = start + int(ticks)
        per = self.ticks_per_decision
        while self._tick < end and not self.done:
            phase = self._tick % per
            n = min(end - self._tick, per - phase)
            free = not (self._cmd.grasp or self._grasp_was_down) \
                and (self._tick + n) * self.dt < self.spec.timeout_s - 1e-12
            if phase == 0:  # the decision step, then its own tick and the n − 1 after it in the
                self._decide()  # arm's loop where they may be
                if not (free and self._run_decision_ticks(n)):
                    self._step_tick()
                continue
            if n > 1 and free and self._pending is None and self._run_stretch(n):
                continue
            self.tick()
        return self._tick - start

    def _held_reference(self) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
        """(x_d, ẋ_d) where every tick of this decision step applies the same — idle (held
        where idling began) or the plan's constant reference (recorded as the tick's x_d) —
        else None (the tick's reference depends on the measured state)."""
        if self._idle:
            return self._ref, self._plan.xd_dot
        held = self._plan.constant
        if held is not None:
            self._ref = held[0]
        return held

    def _run_stretch(self, n: int) -> bool:
        """Up to ``n`` ticks of the arm's compiled loop with this decision step's constant x_d,
        ẋ_d and guidance (see :meth:`run`); False (nothing stepped) where it does not apply."""
        held = self._held_reference()
        if held is None:
            return False
        r, s = held
        g = self._guidance
        if self.dims == 2:
            k = self.arm._run_xy(n, r[0], r[1], s[0], s[1], 0.0, 0.0, g.law, g.k, g.D_a)
        else:
            k = self.arm._run_xyz(n, r[0], r[1], r[2], s[0], s[1], s[2], 0.0, 0.0, 0.0, g.law, g.k, g.D_a)
        if k == 0:
            return False
        self._sref, self._fref = s, (None if g.mode is not None else g.force(r, s, None))
        self._tick += k
        return True

    def _run_decision_ticks(self, n: int) -> bool:
        """The decision step's own tick and up to n − 1 after it in the arm's compiled loop
        (:meth:`_run_stretch` of n ticks), then the step's sample with its own tick's f_c (the
        stretch's first), as :meth:`_step_tick` completes it; False (nothing stepped) where the
        loop does not apply."""
        if not self._run_stretch(n):
            return False
        f = self._fref
        self._complete_sample(self.arm._guided_fc_first() if f is None else f)
        return True

    def _complete_sample(self, f_c: tuple[float, ...] | None = None) -> None:
        """The pending decision step's sample, with the f_c [N] of its tick (``f_c``; None: the
        tick just stepped, :meth:`_fc_now`), into :attr:`samples`."""
        out, extra = self._pending
        self.samples.append(project(out, TrialSample, **extra, f_c=np.array(self._fc_now() if f_c is None else f_c)))
        self._pending = None

    def tick(self) -> None:
        """Advance one physics step (1 ms); runs the decision step on its own period."""
        if self.done:
            self.arm.hold()
            self._tick += 1
            return
        if self._tick % self.ticks_per_decision == 0:
            self._decide()
        self._step_tick()

    def _step_tick(self) -> None:
        """The tick after the decision step (where it is this tick's): the grasp button, the
        reference, the guidance force and the arm's step, the pending sample, the grasp judge
        and the timeout."""
        if self._cmd.grasp or self._grasp_was_down:
            self._handle_grasp_button()
        meas = None  # (x..., ẋ...) as the controller measured them, float locals, where needed
        held = self._held_reference()
        if held is not None:
            r, s = held
        else:
            meas = self._measure()
            r, s = tick_reference(
                self._plan, meas[: self.dims], mode=self._reference,
                elapsed=(self._tick - self._tick_decided) * self.dt,
                horizon=self.config.horizon, clamp=self._workspace.clamp)
            self._ref = r
        g = self._guidance
        f = None  # None: the arm's compiled tick evaluated f_c (g.law), read back by _fc_now
        refused = None
        try:  # positional floats: the arm's float entries (a starred call costs more)
            guided = g.mode is not None and meas is None and (
                self._step_guided(r[0], r[1], s[0], s[1], g.law, g.k, g.D_a) if self.dims == 2 else
                self._step_guided(r[0], r[1], r[2], s[0], s[1], s[2], g.law, g.k, g.D_a))
            if not guided:  # no field, the first step, a grasp running, or a reference that needed meas
                if meas is None and g.mode is not None:
                    meas = self._measure()
                f = g.force(r, s, meas)
                if self.dims == 2:
                    self._step_arm(r[0], r[1], s[0], s[1], f[0], f[1])
                else:
                    self._step_arm(r[0], r[1], r[2], s[0], s[1], s[2], f[0], f[1], f[2])
        except CommandRefused as exc:
            refused = exc
        self._sref, self._fref = s, f
        if self._pending is not None:  # the decision step's sample, with the f_c of its tick
            self._complete_sample()
        if refused is not None:
            self.events.append(TrialEvent(self.t, EventKind.COMMAND_REFUSED, detail=str(refused)))
            self.arm.hold()
        self._tick += 1
        self._check_grasp()
        if not self.done and self._tick * self.dt >= self.spec.timeout_s - 1e-12:  # self.t
            self._finish(TrialOutcome.TIMEOUT)
            self.events.append(TrialEvent(self.t, EventKind.TIMEOUT))

    def _decide(self) -> None:
        """The decision step: decision loop, reference, fields, guidance, prompts, the sample."""
        arm = self.arm
        method = self.spec.method
        v_h = np.array(self._cmd.v, dtype=float)
        grasping = arm.grasp_primitive.active
        x, m_now, x_dot, goal_points, out, guided = self._read_and_decide(v_h, grasping)
        self._out = out
        x_k = tuple(x.tolist())
        if guided is None or guided[R_GRADIENT]:  # v_r,S from the gradient: the whole guide here
            self._guide(v_h, x_k, m_now, out, grasping)
        else:
            self._take_guide(guided, x_k)
        self._tick_decided = self._tick
        self._m_prev = self._m = m_now
        self._x_prev_decision = x_k
        self._samples = None
        mode, d_h = self._lengths[2], self._lengths[3]
        applied = method.applies_field and mode is not None
        if not self.done:
            before = len(self._prompter.prompts)
            self._prompter, line = self._prompter.step(self.t, x, goal_points, arm.layout.switch_line)
            if line is not None:
                self._switch_line = line
            if len(self._prompter.prompts) > before:
                self.events.append(TrialEvent(self.t, EventKind.SWITCH_PROMPT, goal=self.target))
        # the decision step's own fields (a_h, a_r, posterior, g_star, C, …) by name from its
        # output; what the trial adds or overrides here
        self._pending = (out, dict(
            t=self.t, x=x, x_dot=x_dot, v_h=v_h,
            a_SA=out.a_SA if method.blends else out.a_h, beta=out.beta if method.blends else 0.0,
            field_mode=mode.value if mode is not None else None, d_h=d_h, m=m_now, target=self.target,
            applied=applied,
        ))

    def _guide(self, v_h: NDArray[np.float64], x_k: tuple[float, ...], m_now: float, out: DecisionOutput,
               grasping: bool) -> None:
        """What the decision step makes of the loop's output ``out`` at x_k [m] and m(q), with the
        command v_h [m/s]: the idle test, ẋ_d and the reference plan, the singularity direction,
        the fields and the gains (:attr:`_idle`, :attr:`_plan`, :attr:`_lengths`,
        :attr:`_guidance`; :func:`iagf.trial.guide_kernel.guide` is the same in one compiled call)."""
        cfg = self.config
        spec = self.spec
        method = spec.method
        v_k = tuple(v_h.tolist())
        speed = self._length(v_k)
        idle = bool(speed < cfg.min_speed) or grasping
        self._idle = idle
        if idle:
            self._ref = x_k
        xd_dot = commanded_velocity(v_k, out.a_SA.tolist(), x_k, blends=method.blends, idle=idle,
                                    horizon=cfg.horizon, max_speed=cfg.max_speed, norm=self._length)
        self._plan = plan_reference(x_k, xd_dot, mode=self._reference, horizon=cfg.horizon,
                                    clamp=self._workspace.clamp)
        # the singularity direction over consecutive decision steps (x and m(q) come from the
        # arm's own kinematics: valid, so singularity_direction's checks are left to its core),
        # only where SinGF reads it: a step that moves (not idle) at m(q) <= m_th (above m_th
        # SinGF is not defined), with SinGF on
        v_r_S = None
        if not idle and m_now <= cfg.m_th and spec.use_singularity_field:
            v_r_S = _singularity_direction(self._m_prev, m_now, self._x_prev_decision, x_k, SINGULAR_EPS)
            if v_r_S is None:  # no Δx or no Δm over the step: the gradient's direction
                g = np.asarray(self.arm.manipulability_gradient(), dtype=float)[: self.dims]
                ng = self._length(g)
                v_r_S = tuple((g / ng).tolist()) if ng > 1e-12 else None
        # the fields' floats now; their FieldSample objects when read (_fields)
        self._lengths = _NO_FIELDS if idle else fields_along(
            v_k, speed, out, m=m_now, v_r_S=v_r_S, config=cfg, use_intent=spec.use_intent_field,
            use_singularity=spec.use_singularity_field)
        mode, d_h = self._lengths[2], self._lengths[3]
        self._guidance = Guidance.of_length(mode, d_h, applies=method.applies_field and mode is not None,
                                            config=cfg)

    def _take_guide(self, g: list[float], x_k: tuple[float, ...]) -> None:
        """:meth:`_guide`'s attributes from :func:`iagf.trial.guide_kernel.guide`'s result ``g``
        (``R_*`` layout, as a list) at x_k [m]: the same objects and floats."""
        idle = g[R_IDLE] != 0.0
        self._idle = idle
        if idle:
            self._ref = x_k
        xd_dot = (g[R_XD_DOT], g[R_XD_DOT + 1])
        held = (g[R_HELD], g[R_HELD + 1])
        held_tick = (g[R_HELD_TICK], g[R_HELD_TICK + 1]) if g[R_MOVED] else None
        constant = (held, xd_dot) if self._reference is Reference.HELD and held_tick is None else None
        self._plan = record(ReferencePlan, anchor=x_k, xd_dot=xd_dot, held=held, held_tick=held_tick,
                            constant=constant)
        if idle:
            self._lengths = _NO_FIELDS
        else:
            mode = _MODE_OF_CODE[g[R_FUSED]]
            self._lengths = (_field_lengths_of(g, R_INTENT), _field_lengths_of(g, R_SINGULAR), mode,
                             None if mode is None else g[R_FUSED_D_H])
        law = g[R_LAW]
        self._guidance = NO_GUIDANCE if law == 0.0 else Guidance(_MODE_OF_CODE[law], g[R_K], g[R_D_A])

    # -- grasping -----------------------------------------------------------------------------

    def _handle_grasp_button(self) -> None:
        down = self._cmd.grasp
        if down and not self._grasp_was_down and not self.arm.grasp_primitive.active:
            self._goal_at_grasp = self.goal_positions[self.spec.task.final_goal]
            self.arm.start_grasp()
            self.events.append(TrialEvent(self.t, EventKind.GRASP_START))
        self._grasp_was_down = down

    def _check_grasp(self) -> None:
        status = self.arm.grasp_primitive.status
        if status.t_done is None or not status.phase.finished:  # t_done: set only when finished
            return
        if self._grasp_seen == status.t_done:
            return
        self._grasp_seen = status.t_done
        task = self.spec.task
        verdict = judge_grasp(status.phase, status.item, final_goal=task.final_goal,
                              prompted_all=not self._prompter.pending, free_play=self.spec.free_play)
        self.events.append(TrialEvent(self.t, verdict.event, goal=verdict.goal))
        if verdict.outcome is not None:
            self._finish(verdict.outcome)

    def _finish(self, outcome: TrialOutcome) -> None:
        self.done = True
        self.outcome = outcome
        self._guidance = NO_GUIDANCE

    # -- the paper's objective metrics ----------------------------------------------------------

    @property
    def t_grasp(self) -> float | None:
        """Start [s] of the grasp that succeeded (the participant's grasp command), else None."""
        if self.outcome is not TrialOutcome.SUCCESS:
            return None
        starts = [e.t for e in self.events if e.kind is EventKind.GRASP_START]
        return starts[-1] if starts else None

    def metrics(self) -> dict[str, float]:
        """The four objective metrics (:mod:`iagf.metrics`) of this trial's samples so far.

        Completion time runs from the trial start to the grasp command that succeeded: the grasp
        primitive that follows takes the same time in every method, so it is left out. The
        alignment radius is about the final goal (:data:`iagf.metrics.ALIGNMENT_RADIUS`), where it
        stood when the last grasp began (where it stands now without a grasp).
        """
        s = self.samples
        if not s:
            raise IAGFError("the trial has no samples yet: step it first")
        tg = self.t_grasp
        if tg is not None:
            tg = min(max(tg, s[0].t), s[-1].t)
        goal = self._goal_at_grasp
        if goal is None:
            goal = self.goal_positions[self.spec.task.final_goal]
        return sample_metrics(s, goal, t_grasp=tg).as_dict()


TRIAL_OF_DIMS[Trial.dims] = Trial
