"""The 1 kHz fast paths of the trial loop give the same numbers as the array-based reference.

``Trial.tick`` keeps x_d, ẋ_d and f_c as Python floats, clamps the held x_d once per decision
step and calls ``SimArm._tick_xy``; ``ArrayTrial`` below is the tick written directly on (2,)
arrays — every reference mode of :class:`iagf.config.Reference`, the workspace clamp on every
tick, :func:`iagf.field.guidance_force` and the validated ``SimArm.tick``. Both must produce
bit-identical trajectories, including where the clamp acts; ``check_command_xy`` must refuse
exactly what ``validate_command`` refuses, with the same message.
"""

import math

import numpy as np
import pytest

from iagf.errors import CommandRefused
from dataclasses import replace

from iagf.config import IAGFConfig, Reference
from iagf.field import FieldMode, active_damping, guidance_force
from iagf.sim.controller import CommandLimits, check_command_xy, validate_command
from iagf.simulate import OPERATOR_RATE, run_trial
from iagf.events import TrialEvent
from iagf.trial import HumanCommand, Trial, TrialSpec, _clamp_to_workspace


class ArrayTrial(Trial):
    """The tick of the trial pipeline on numpy (2,) arrays (module docstring): x_d per
    ``IAGFConfig.reference``, moved into the workspace box and the reach on every tick (ẋ_d then
    (x_d − x)/τ), f_c by :func:`iagf.field.guidance_force`, stepped by the validated SimArm.tick.
    ``clamped`` counts the ticks where the clamp moved x_d."""

    clamped = 0

    def tick(self) -> None:
        if self.done:
            self.arm.hold()
            self._tick += 1
            return
        if self._tick % self.ticks_per_decision == 0:
            self._decide()
        self._handle_grasp_button()
        cfg = self.config
        x, x_dot = self.arm.measured_plane_state()
        xd_dot = self._xd_dot
        if not self._idle:
            if cfg.reference is Reference.PATH:
                x_d = np.array(self._anchor) + ((self._tick - self._tick_decided) * self.dt) * xd_dot
            elif cfg.reference is Reference.HELD:
                x_d = np.array(self._held)
            else:
                x_d = x + cfg.horizon * xd_dot
            c = np.array(_clamp_to_workspace(float(x_d[0]), float(x_d[1]), self._workspace, self._reach))
            if not np.array_equal(c, x_d):
                self.clamped += 1
                x_d = c
                xd_dot = (x_d - x) / cfg.horizon
            self._x_d = x_d
        x_d = self._x_d  # idle: held where idling began
        if self._f_mode is not None:
            D_a = active_damping(cfg.K_p * self._f_dh, K=cfg.K, M=cfg.M, zeta=cfg.field_damping_ratio)
            sample = replace(self._field, d_h=self._f_dh)
            f_c = guidance_force(sample, K_p=cfg.K_p, K_d=cfg.K_d, x_d=x_d, x=x, x_dot=x_dot,
                                 xd_dot=xd_dot, D_a=D_a if self._f_mode is FieldMode.ACTIVE else 0.0)
        else:
            f_c = np.zeros(2)
        self._f_c = f_c
        try:
            self.arm.tick(x_d, xd_dot, f_c)
        except CommandRefused as exc:
            self.events.append(TrialEvent(self.t, "command_refused", detail=str(exc)))
            self.arm.hold()
        self._tick += 1
        self._check_grasp()
        if not self.done and self.t >= self.spec.timeout_s - 1e-12:
            self._finish("timeout")
            self.events.append(TrialEvent(self.t, "timeout"))


def _run_pair(spec, ticks, heading):
    """Both trials under the same commands: a circle, then a push along ``heading`` (0.24 m/s)."""
    fast, ref = Trial(spec), ArrayTrial(spec)
    for k in range(ticks):
        if k % 17 == 0:
            ph = k * 1e-3 * 2.0
            v = (0.15 * math.cos(ph), 0.15 * math.sin(ph)) if k < 1000 else (0.24 * heading[0], 0.24 * heading[1])
            cmd = HumanCommand(v=np.array(v), grasp=False)
            fast.set_command(cmd)
            ref.set_command(cmd)
        fast.tick()
        ref.tick()
    return fast, ref


def _assert_same(fast, ref):
    np.testing.assert_array_equal(fast.arm.data.qpos, ref.arm.data.qpos)
    np.testing.assert_array_equal(fast.f_c, ref._f_c)
    assert len(fast.samples) == len(ref.samples)
    for a, b in zip(fast.samples, ref.samples):
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.f_c, b.f_c)
        assert a.d_h == b.d_h and a.field_mode == b.field_mode
    assert [e.kind for e in fast.events] == [e.kind for e in ref.events]


@pytest.mark.parametrize("method", ["IAGF-SA", "NA"])
def test_float_tick_equals_array_tick(method):
    spec = TrialSpec(method=method, task="A->C", seed=4, timeout_s=1.5, policy="analytic")
    fast, ref = _run_pair(spec, 1500, (0.0, 0.0))
    assert any(s.applied for s in fast.samples) == (method == "IAGF-SA")
    _assert_same(fast, ref)


@pytest.mark.parametrize("reference", list(Reference))
@pytest.mark.parametrize("method", ["IAGF-SA", "SA"])
def test_float_tick_equals_array_tick_at_the_workspace_edge(method, reference):
    """A push out of the reach (every reference mode): the clamp acts, and both ticks agree."""
    cfg = IAGFConfig(reference=reference)
    spec = TrialSpec(method=method, task="A->C", seed=4, timeout_s=3.0, policy="analytic", config=cfg)
    fast, ref = _run_pair(spec, 3000, (1.0, 0.2))
    assert ref.clamped > 0  # the edge was reached: the clamp moved x_d
    _assert_same(fast, ref)


def test_run_trial_is_deterministic_at_the_browser_input_rate():
    assert OPERATOR_RATE == 60.0
    spec = TrialSpec(method="IAGF-SA", task="B", seed=2, timeout_s=3.0, policy="analytic")
    a, b = run_trial(spec, operator_seed=1).trial, run_trial(spec, operator_seed=1).trial
    np.testing.assert_array_equal(a.arm.data.qpos, b.arm.data.qpos)
    assert [s.v_h.tolist() for s in a.samples] == [s.v_h.tolist() for s in b.samples]


LIM = CommandLimits()
BAD = [
    ((np.nan, 0.5), (0.0, 0.0), (0.0, 0.0)),
    ((0.5, 0.0), (0.0, np.inf), (0.0, 0.0)),
    ((0.5, 0.0), (0.0, 0.0), (-np.inf, 0.0)),
    ((0.05, 0.0), (0.0, 0.0), (0.0, 0.0)),  # inside r_min
    ((0.9, 0.0), (0.0, 0.0), (0.0, 0.0)),  # beyond r_max
    ((0.5, 0.0), (1.5, 1.5), (0.0, 0.0)),  # too fast
    ((0.5, 0.0), (0.0, 0.0), (90.0, 60.0)),  # too much force
]


@pytest.mark.parametrize("x_d, v, f", BAD)
def test_float_checks_refuse_what_validate_command_refuses(x_d, v, f):
    with pytest.raises(CommandRefused) as ref:
        validate_command(np.array(x_d), np.array(v), np.array(f), LIM)
    with pytest.raises(CommandRefused) as fast:
        check_command_xy(*x_d, *v, *f, LIM)
    assert str(fast.value) == str(ref.value)


def test_float_checks_accept_a_valid_command():
    check_command_xy(0.5, 0.1, 0.2, -0.1, 3.0, 1.0, LIM)
    xd, vd, fc = validate_command([0.5, 0.1], [0.2, -0.1], [3.0, 1.0], LIM)
    assert xd.dtype == np.float64 and xd.shape == vd.shape == fc.shape == (2,)
