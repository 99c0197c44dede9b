"""The 1 kHz tick in one compiled call steps exactly as the bindings' calls did.

``SimArm``'s tick runs ``mj_step1``, ``mj_jacSite``, ``mj_solveM``, the torque law and
``mj_step2`` in one compiled call (:func:`iagf.sim.osc_kernel.osc_step`, MuJoCo's functions by
address, :mod:`iagf.sim.mj_native`); ``Trial.run`` steps whole stretches between decision steps
in one call (:func:`iagf.sim.osc_kernel.osc_steps`). Here each is held, bit for bit, to the
sequence of Python calls it replaced — and the torques to the textbook formulation to 1e-9 N·m
(``tests/test_perf_controller.py``'s reference) — on the same MuJoCo data.
"""

import math

import mujoco
import numpy as np
import pytest

from iagf.command import HumanCommand
from iagf.errors import CommandRefused
from iagf.events import EventKind
from iagf.field import FieldMode
from iagf.sim import mj_native, osc_kernel
from iagf.sim.arm import SimArm
from iagf.simulate import run_trial
from iagf.trial import Trial, TrialSpec
from iagf.trial.guidance import Guidance
from tests.test_perf_controller import ReferenceOSC


def _commands(x0, n, dims=2):
    """A circle with a guidance force, then a far step (the speed cap): (x_d, ẋ_d, f_c) floats."""
    out = []
    for i in range(n):
        ph = 2 * math.pi * i / n
        x_d = [x0[0] + 0.04 * (math.cos(ph) - 1), x0[1] + 0.04 * math.sin(ph)]
        v = [-0.4 * math.sin(ph), 0.4 * math.cos(ph)]
        f = [3.0 * math.cos(3 * ph), -2.0]
        if dims == 3:
            x_d.append(x0[2] + 0.02 * math.sin(ph))
            v.append(0.1 * math.cos(ph))
            f.append(1.0)
        out.append((x_d, v, f))
    far = [x0[0], x0[1] + 0.25] + ([x0[2]] if dims == 3 else [])
    return out + [(far, [0.0] * dims, [0.0] * dims)] * (n // 2)


def test_functions_are_the_loaded_librarys_and_distinct():
    fns = mj_native.functions()
    assert fns.dtype == np.int64 and fns.shape == (6,)
    assert len(set(fns.tolist())) == 6 and all(a > 0 for a in fns.tolist())
    assert mj_native.functions() is fns  # looked up once per process


@pytest.mark.parametrize("dims", [2, 3])
def test_the_compiled_tick_equals_the_bindings_sequence_and_the_reference_law(dims):
    """Two arms of one seed: one stepped by the compiled tick, one by the bindings' mj_step1, the
    controller's torque call and mj_step2. Every tick: torques and state bit-equal; planar
    torques within 1e-9 N·m of the numpy formulation."""
    fused, bound = SimArm(seed=3, dims=dims), SimArm(seed=3, dims=dims)
    ref = ReferenceOSC(bound.controller)
    x0 = bound.position.tolist()
    m, d = bound.model, bound.data
    for x_d, v, f in _commands(x0, 400, dims):
        if dims == 2:
            fused._tick_xy(*x_d, *v, *f)
        else:
            fused._tick_xyz(*x_d, *v, *f)
        mujoco.mj_step1(m, d)
        if dims == 2:
            expected = ref.torques(d, np.array(x_d), np.array(v), np.array(f))
            bound.controller._compute_xy(d, *x_d, *v, *f, True)
            np.testing.assert_allclose(fused.controller.tau, expected, rtol=0, atol=1e-9)
        else:
            bound.controller._compute_xyz(d, *x_d, *v, *f, True)
        mujoco.mj_step2(m, d)
        np.testing.assert_array_equal(fused.data.ctrl, d.ctrl)
        np.testing.assert_array_equal(fused.data.qpos, d.qpos)
        np.testing.assert_array_equal(fused.data.qvel, d.qvel)
        assert fused.data.time == d.time


@pytest.mark.parametrize("mode", [FieldMode.PASSIVE, FieldMode.ACTIVE])
@pytest.mark.parametrize("dims", [2, 3])
def test_the_guided_tick_applies_guidance_force_on_the_measured_state(mode, dims):
    """f_c evaluated in the compiled tick (Guidance.law) is Guidance.force on the state the
    controller measured, bit for bit, and so is every tick after it."""
    g = Guidance(mode, -30.0 if mode is FieldMode.PASSIVE else 150.0, 0.0 if mode is FieldMode.PASSIVE else 12.0)
    guided, given = SimArm(seed=4, dims=dims), SimArm(seed=4, dims=dims)
    x0 = given.position.tolist()
    for arm in (guided, given):  # a first step: the guided path needs a measured state
        arm.hold()
    for x_d, v, _ in _commands(x0, 300, dims):
        meas = given._measured_xy() if dims == 2 else given._measured_xyz()
        f = g.force(tuple(x_d), tuple(v), meas)
        if dims == 2:
            assert guided._tick_guided_xy(*x_d, *v, g.law, g.k, g.D_a)
            given._tick_xy(*x_d, *v, *f)
        else:
            assert guided._tick_guided_xyz(*x_d, *v, g.law, g.k, g.D_a)
            given._tick_xyz(*x_d, *v, *f)
        assert guided._guided_fc() == f
        np.testing.assert_array_equal(guided.data.qpos, given.data.qpos)
    np.testing.assert_array_equal(guided.controller.tau, given.controller.tau)


def test_the_guided_tick_is_closed_before_a_measured_step_and_while_a_grasp_runs():
    arm = SimArm(seed=1)
    x = arm.x.tolist()
    t0 = arm.time
    assert arm._tick_guided_xy(*x, 0.0, 0.0, osc_kernel.FC_PASSIVE, -10.0, 0.0) is False
    assert arm.time == t0  # nothing stepped
    arm.hold()
    arm.start_grasp()
    assert arm._tick_guided_xy(*x, 0.0, 0.0, osc_kernel.FC_PASSIVE, -10.0, 0.0) is False
    assert arm._run_xy(10, *x, 0.0, 0.0, 0.0, 0.0, osc_kernel.FC_GIVEN, 0.0, 0.0) == 0


@pytest.mark.parametrize("law,k,c,f,v,refusal", [
    (osc_kernel.FC_ACTIVE, 0.0, -300.0, 0.0, 0.3, "f_c"),  # |f_c| = 300·|0.3 − ẋ| grows past 100 N
    (osc_kernel.FC_GIVEN, 0.0, 0.0, 99.0, 1.5, "from the TCP")])  # pushed away from x_d: |x_d − x| > 0.3 m
def test_a_stretch_equals_its_ticks_and_stops_before_the_refused_one(law, k, c, f, v, refusal):
    """osc_steps: n ticks in one call equal n ticks one by one (guided, or with a given f_c); it
    stops before the tick the checks refuse, and that tick, stepped alone, raises the refusal
    having changed nothing."""
    one, many = SimArm(seed=6), SimArm(seed=6)
    for arm in (one, many):
        arm.hold()
    x = one.x.tolist()
    cmd = (x[0], x[1], 0.0, v)
    n = 0
    with pytest.raises(CommandRefused, match=refusal):
        while n < 3000:
            if law == osc_kernel.FC_GIVEN:
                one._tick_xy(*cmd, 0.0, f)
            else:
                one._tick_guided_xy(*cmd, law, k, c)
            n += 1
    assert 2 < n < 3000
    stepped = many._run_xy(5000, *cmd, 0.0, f, law, k, c)
    assert stepped == n
    np.testing.assert_array_equal(many.data.qpos, one.data.qpos)
    np.testing.assert_array_equal(many.data.qvel, one.data.qvel)
    assert many.time == one.time
    before = many.data.qpos.copy(), many.data.time
    with pytest.raises(CommandRefused, match=refusal):
        if law == osc_kernel.FC_GIVEN:
            many._tick_xy(*cmd, 0.0, f)
        else:
            many._tick_guided_xy(*cmd, law, k, c)
    np.testing.assert_array_equal(many.data.qpos, before[0])
    assert many.data.time == before[1]


def _drive(trial, ticks, by_run):
    """A circle at 0.12 m/s set every 17 ticks, the grasp pressed for 30 ticks at tick 900."""
    k = 0
    while k < ticks and not trial.done:
        if k % 17 == 0 or k in (900, 930):
            ph = 2 * math.pi * k * 1e-3 / 4.0
            v = [0.12 * math.cos(ph), 0.12 * math.sin(ph)] + ([0.02] if trial.dims == 3 else [])
            trial.set_command(HumanCommand(v=np.array(v), grasp=900 <= k < 930))
        nxt = min(t for t in (17 * (k // 17 + 1), 900, 930, ticks) if t > k)
        if by_run:
            k += trial.run(nxt - k)
        else:
            for _ in range(nxt - k):
                trial.tick()
                k += 1
                if trial.done:
                    break


@pytest.mark.parametrize("method,policy,dims,timeout", [
    ("IAGF-SA", "act", 2, 1.7), ("NA", "analytic", 2, 1.3), ("IAGF-SA", "analytic", 3, 1.6),
    ("SA", "act", 2, 0.8)])
def test_trial_run_steps_exactly_what_its_ticks_step(method, policy, dims, timeout):
    """Trial.run against one Trial.tick per tick: samples, events, state and the latest f_c, x_d
    bit-equal, across decision steps, a grasp and the timeout that ends the trial. Before the
    grasp, the stretches and the decision steps' own ticks (each with the stretch after it) run
    in the arm's loop."""
    spec = TrialSpec(method=method, task="A->C", seed=2, policy=policy, dims=dims, timeout_s=timeout)
    a, b = Trial(spec), Trial(spec)
    stretches = []
    decision_ticks = []  # the loop's calls that start on a decision step's own tick
    loop = b.arm._run_xy if dims == 2 else b.arm._run_xyz

    def counted(n, *args):
        first = b._tick % b.ticks_per_decision == 0
        stretches.append(loop(n, *args))
        if first and stretches[-1]:
            decision_ticks.append(stretches[-1])
        return stretches[-1]

    if dims == 2:
        b.arm._run_xy = counted
    else:
        b.arm._run_xyz = counted
    _drive(a, 3000, by_run=False)
    _drive(b, 3000, by_run=True)
    assert sum(stretches) > 0.8 * min(900, round(b.t / b.dt))  # before the grasp: most in the arm's loop
    assert len(decision_ticks) > 0.8 * min(900, round(b.t / b.dt)) / b.ticks_per_decision
    assert (EventKind.GRASP_START in [e.kind for e in b.events]) == (timeout > 0.9)
    assert a.done and b.done and a.outcome is b.outcome
    assert [(e.t, e.kind, e.goal) for e in a.events] == [(e.t, e.kind, e.goal) for e in b.events]
    assert len(a.samples) == len(b.samples) > 10
    for sa, sb in zip(a.samples, b.samples):
        for name in ("t", "x", "x_dot", "a_SA", "posterior", "f_c", "d_h", "m", "applied"):
            np.testing.assert_array_equal(np.asarray(getattr(sa, name), dtype=float),
                                          np.asarray(getattr(sb, name), dtype=float))
    np.testing.assert_array_equal(a.arm.data.qpos, b.arm.data.qpos)
    np.testing.assert_array_equal(a.f_c, b.f_c)
    np.testing.assert_array_equal(a.x_d, b.x_d)
    assert a.t == b.t
    if method == "IAGF-SA":
        assert any(s.applied for s in b.samples) and np.any([s.f_c for s in b.samples])


def test_run_trial_in_stretches_equals_it_tick_by_tick():
    """The headless driver (Trial.run up to each operator act) against the same run with a
    per-tick callback (one Trial.tick per tick)."""
    spec = TrialSpec(method="IAGF-SA", task="B->A", seed=3, policy="act", timeout_s=20.0)
    seen = []
    a = run_trial(spec, operator_seed=2).trial
    b = run_trial(spec, operator_seed=2, on_tick=lambda t: seen.append(t.t)).trial
    assert len(seen) == round(b.t / b.dt)
    assert a.outcome is b.outcome and a.t == b.t
    assert a.metrics() == b.metrics()
    np.testing.assert_array_equal(a.arm.data.qpos, b.arm.data.qpos)
    assert [(e.t, e.kind) for e in a.events] == [(e.t, e.kind) for e in b.events]


@pytest.mark.parametrize("dims,hold_z", [(2, False), (3, False), (3, True)])
def test_the_compiled_finish_equals_the_torque_call_and_mj_step2(dims, hold_z):
    """The grasp primitive's ticks: the caller's mj_step1, then the compiled rest of the tick
    (controller._finish_xy / _finish_xyz: torques and mj_step2), against the controller's torque
    call and the bindings' mj_step2 on a twin arm, tick by tick, bit for bit."""
    a, b = SimArm(seed=2, dims=dims), SimArm(seed=2, dims=dims)
    x0 = b.position.tolist()
    for x_d, v, f in _commands(x0, 200, dims):
        for arm in (a, b):
            mujoco.mj_step1(arm.model, arm.data)
        if dims == 2:
            a.controller._finish_xy(a.data, *x_d, *v, *f)
            b.controller._compute_xy(b.data, *x_d, *v, *f)
        else:
            a.controller._finish_xyz(a.data, *x_d, *v, *f, hold_z)
            b.controller._compute_xyz(b.data, *x_d, *v, *f, False, hold_z)
        mujoco.mj_step2(b.model, b.data)
        np.testing.assert_array_equal(a.data.ctrl, b.data.ctrl)
        np.testing.assert_array_equal(a.data.qpos, b.data.qpos)
        assert a.data.time == b.data.time


def test_a_grasp_runs_to_its_end_through_the_compiled_finish():
    """A grasp over an item (the primitive's centring, descent, closing, lift and hold, each tick
    finished by the compiled call) grasps it."""
    trial = Trial(TrialSpec(method="NA", task="A", seed=0, policy="analytic", timeout_s=8.0))
    goal = trial.goal_positions["A"]
    while not trial.done and trial.t < 6.0:
        e = goal - trial.arm.x
        n = float(np.hypot(*e))
        v = e / n * min(0.15, 3 * n) if n > 1e-3 else np.zeros(2)
        trial.set_command(HumanCommand(v=v, grasp=n < 0.01))
        trial.run(17)
    kinds = [ev.kind for ev in trial.events]
    assert EventKind.GRASP_START in kinds and trial.arm.grasp_status.phase.value == "grasped"
