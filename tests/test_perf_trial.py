"""The 1 kHz tick of the trial applies what its pure pieces and the array formulas say.

``Trial.tick`` keeps x_d, ẋ_d and f_c as Python floats and calls ``SimArm._tick_xy``; here the
real tick is checked, tick by tick, against the public array API: x_d stays inside the workspace
(box and reach) in every reference mode of :class:`iagf.config.Reference`, also where a push
leaves it; f_c is :func:`iagf.field.guidance_force` of the fused field at the tick's x_d, ẋ_d and
the state the controller measured (:meth:`SimArm.measured_state`), zero where the method does not
apply it; the decision step's sample records the f_c of its own tick.
"""

import math

import numpy as np
import pytest

from iagf.config import IAGFConfig, Reference
from iagf.events import EventKind
from iagf.field import FieldMode, active_damping, guidance_force
from iagf.command import HumanCommand
from iagf.simulate import OPERATOR_RATE, run_trial
from iagf.trial import Trial, TrialSpec


def _run_checked(spec, ticks, heading):
    """The real tick under a circle, then a push along ``heading`` (0.24 m/s); every tick's x_d,
    f_c and sample checked (module docstring). Returns the trial and the ticks where x_d lay on
    the workspace's edge."""
    trial = Trial(spec)
    cfg = spec.config
    box, reach = trial.workspace.box, trial.workspace.reach
    on_edge = 0
    for k in range(ticks):
        if k % 17 == 0:
            ph = k * 1e-3 * 2.0
            v = (0.15 * math.cos(ph), 0.15 * math.sin(ph)) if k < 1000 else (0.24 * heading[0], 0.24 * heading[1])
            trial.set_command(HumanCommand(v=np.array(v), grasp=False))
        x_m, v_m = trial.arm.measured_state()
        n = len(trial.samples)
        trial.tick()
        x_d, xd_dot, f_c = trial.x_d, trial.xd_dot, trial.f_c
        assert box[0] <= x_d[0] <= box[1] and box[2] <= x_d[1] <= box[3]
        assert math.hypot(*x_d) <= reach * (1 + 1e-12)
        if math.hypot(*x_d) >= reach * (1 - 1e-9) or x_d[0] in box[:2] or x_d[1] in box[2:]:
            on_edge += 1
        field = trial.state.field
        if spec.method.applies_field and field is not None:
            D_a = (active_damping(cfg.K_p * field.d_h, K=cfg.K, M=cfg.M, zeta=cfg.field_damping_ratio)
                   if field.mode is FieldMode.ACTIVE else 0.0)
            want = guidance_force(field, K_p=cfg.K_p, K_d=cfg.K_d, x_d=x_d, x=x_m, x_dot=v_m,
                                  xd_dot=xd_dot, D_a=D_a)
            np.testing.assert_allclose(f_c, want, rtol=1e-12, atol=1e-12)
        else:
            assert not np.any(f_c)
        if len(trial.samples) > n:  # a decision step's tick: its sample has this tick's f_c
            np.testing.assert_array_equal(trial.samples[-1].f_c, f_c)
    assert not [e for e in trial.events if e.kind is EventKind.COMMAND_REFUSED]
    return trial, on_edge


@pytest.mark.parametrize("method", ["IAGF-SA", "NA"])
def test_the_tick_applies_the_guidance_force_of_the_fused_field(method):
    spec = TrialSpec(method=method, task="A->C", seed=4, timeout_s=1.5, policy="analytic")
    trial, _ = _run_checked(spec, 1500, (0.0, 0.0))
    assert any(s.applied for s in trial.samples) == (method == "IAGF-SA")


@pytest.mark.parametrize("reference", list(Reference))
@pytest.mark.parametrize("method", ["IAGF-SA", "SA"])
def test_the_tick_keeps_x_d_inside_the_workspace_at_its_edge(method, reference):
    """A push out of the reach (every reference mode): x_d reaches the edge and stays on it."""
    cfg = IAGFConfig(reference=reference)
    spec = TrialSpec(method=method, task="A->C", seed=4, timeout_s=3.0, policy="analytic", config=cfg)
    trial, on_edge = _run_checked(spec, 3000, (1.0, 0.2))
    assert on_edge > 100  # the edge was reached: the clamp held x_d there


def test_run_trial_is_deterministic_at_the_browser_input_rate():
    assert OPERATOR_RATE == 60.0
    spec = TrialSpec(method="IAGF-SA", task="B", seed=2, timeout_s=3.0, policy="analytic")
    a, b = run_trial(spec, operator_seed=1).trial, run_trial(spec, operator_seed=1).trial
    np.testing.assert_array_equal(a.arm.data.qpos, b.arm.data.qpos)
    assert [s.v_h.tolist() for s in a.samples] == [s.v_h.tolist() for s in b.samples]


def test_the_fields_are_built_when_read_once_per_decision_step_and_equal_the_checked_ones(monkeypatch):
    """The decision step keeps its fields as floats (what the tick and the sample need); the
    FieldSample objects are built on the first read of the state after it, once, and are what
    the checked functions give for the step's inputs."""
    import iagf.trial.shell as shell
    from iagf.field import intent_field

    built = []
    real = shell.samples_of
    monkeypatch.setattr(shell, "samples_of", lambda *a, **k: built.append(1) or real(*a, **k))
    spec = TrialSpec(method="IAGF-SA", task="A->C", seed=4, timeout_s=30.0, policy="analytic")
    cfg = spec.config
    trial = Trial(spec)
    trial.set_command(HumanCommand(v=np.array([0.15, 0.05]), grasp=False))
    assert trial.run(501) == 501  # 11 decision steps, nothing read
    assert built == []
    first, again = trial.state, trial.state
    assert len(built) == 1 and first.field is again.field and first.intent is again.intent
    out, sample = trial.decision_output, trial.samples[-1]
    v = np.array([0.15, 0.05])
    want = intent_field(v / math.hypot(*v), out.v_r_I, C=out.C, C_th=cfg.C_th, d1=cfg.d1)
    got = first.intent
    assert (got.mode, got.d1, got.d2, got.d_h) == (want.mode, want.d1, want.d2, want.d_h)
    assert got.v_h.tobytes() == want.v_h.tobytes() and got.v_r.tobytes() == want.v_r.tobytes()
    assert (first.field.mode.value, first.field.d_h) == (sample.field_mode, sample.d_h)
    trial.run(50)  # the next decision step: its own fields, built at the next read
    assert len(built) == 1
    assert trial.state.field is not first.field and len(built) == 2
