"""The 3-D trial (issue #19): TrialSpec(dims=3), the 3-D pipeline and the simulated operator in 3-D.

A 3-D trial reaches and grasps the raised goal (the shelf's item) under NA, SA and IAGF-SA with the
simulated operator; the command, the reference and the field act on z; the planar trial is untouched.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from iagf.command import HumanCommand
from iagf.config import IAGFConfig
from iagf.errors import CommandRefused, IAGFError
from iagf.methods import Method
from iagf.operators import (
    VERTICAL_DEADZONE,
    GoalDirectedOperator,
    JoystickDevice,
    OperatorObservation,
    OperatorParams,
)
from iagf.policies.store import weights_available
from iagf.simulate import run_trial
from iagf.sim.scene import LAYOUTS
from iagf.trial import Trial, TrialSpec
from iagf.trial import Trial3D
from iagf.trial.workspace import clamp_to_volume

SHELF = LAYOUTS["shelf"]
RAISED = next(it.name for it in SHELF.items if it.base_z > 0)  # the item on the shelf
V = 0.25


def spec3(method="IAGF-SA", task=RAISED, **kw) -> TrialSpec:
    kw = {"layout": "shelf", "policy": "analytic", "timeout_s": 30.0, "seed": 3} | kw
    return TrialSpec(method=method, task=task, dims=3, **kw)


# --- the spec and the command ---------------------------------------------------------------------

def test_spec_dims_is_validated_naming_what_is_wrong():
    with pytest.raises(IAGFError, match="dims"):
        TrialSpec(method="NA", task="A", dims=4)
    with pytest.raises(IAGFError, match="dims"):
        TrialSpec(method="NA", task="A", dims=True)
    with pytest.raises(IAGFError, match="layout 'shelf' supports dims"):
        TrialSpec(method="NA", task="A", layout="shelf")  # the shelf is a 3-D layout
    for name, layout in LAYOUTS.items():
        if 3 not in layout.dims:
            with pytest.raises(IAGFError, match=f"layout '{name}' supports dims"):
                TrialSpec(method="NA", task="A", layout=name, dims=3)
    if not weights_available(3):
        with pytest.raises(IAGFError, match="3-D weights"):
            TrialSpec(method="NA", task="A", layout="shelf", dims=3, policy="act")


def test_trial_of_a_3d_spec_is_the_3d_trial_and_a_planar_one_is_unchanged():
    t3 = Trial(spec3())
    assert type(t3) is Trial3D and isinstance(t3, Trial) and t3.dims == 3 and t3.arm.dims == 3
    t2 = Trial(TrialSpec(method="NA", task="A", policy="analytic"))
    assert type(t2) is Trial and t2.dims == 2
    st = t3.state
    assert st.dims == 3 and st.x.shape == (3,) and st.z == st.x[2] and st.f_c.shape == (3,)
    goals = t3.goal_positions
    assert set(goals) == {"A", "B", "C"} and all(g.shape == (3,) for g in goals.values())
    # the raised item's goal point is above the desk items' ones
    assert goals[RAISED][2] > max(g[2] for n, g in goals.items() if n != RAISED) + 0.1


def test_each_trial_takes_commands_of_its_own_dimension():
    t3 = Trial(spec3())
    with pytest.raises(CommandRefused, match="3-component"):
        t3.set_command(HumanCommand.from_velocity([0.1, 0.0], max_speed=V))
    t3.set_command(HumanCommand.from_velocity([0.0, 0.0, 0.1], max_speed=V))
    t2 = Trial(TrialSpec(method="NA", task="A", policy="analytic"))
    with pytest.raises(CommandRefused, match="2-component"):
        t2.set_command(HumanCommand.from_velocity([0.0, 0.0, 0.1], max_speed=V))
    with pytest.raises(CommandRefused, match="exceeds"):
        HumanCommand.from_velocity([0.2, 0.0, 0.2], max_speed=V)  # 0.28 m/s over all three
    c = HumanCommand.from_deflection([1.0, 0.0, 1.0], max_speed=V, dims=3)
    assert c.dims == 3 and math.hypot(*c.v) == pytest.approx(V)  # capped onto the unit ball
    with pytest.raises(CommandRefused, match="3 components"):
        HumanCommand.from_deflection([1.0, 0.0], max_speed=V, dims=3)
    assert HumanCommand.zero(3).v.tolist() == [0.0, 0.0, 0.0]


# --- the pipeline on z ----------------------------------------------------------------------------

def test_a_vertical_command_lifts_the_tcp_and_the_volume_stops_it_at_z_max():
    trial = Trial(spec3(method="NA", timeout_s=60.0))
    x0 = trial.arm.position
    trial.step(HumanCommand.from_velocity([0.0, 0.0, 0.1], max_speed=V), 1.0)
    x1 = trial.arm.position
    assert 0.06 < x1[2] - x0[2] < 0.13  # about 0.1 m/s for 1 s, Eq. 1 on z
    assert np.linalg.norm(x1[:2] - x0[:2]) < 0.01
    s = trial.samples[-1]
    assert s.v_h.shape == s.a_h.shape == s.a_r.shape == s.x.shape == (3,)
    np.testing.assert_allclose(s.a_h, s.x + trial.config.horizon * s.v_h, atol=1e-12)
    z_max = SHELF.z_range[1]
    trial.step(HumanCommand.from_velocity([0.0, 0.0, 0.2], max_speed=V), 4.0)
    assert trial.x_d[2] <= z_max + 1e-12 and trial.arm.position[2] < z_max + 0.01
    assert not any(e.kind == "command_refused" for e in trial.events)


def test_clamp_to_the_workspace_volume():
    vol = (0.2, 0.8, -0.4, 0.4, 0.05, 0.45)
    assert clamp_to_volume(0.5, 0.0, 0.2, vol, 0.78) == (0.5, 0.0, 0.2)
    assert clamp_to_volume(0.5, 0.0, 0.9, vol, 0.78) == (0.5, 0.0, 0.45)
    assert clamp_to_volume(0.5, 0.0, -0.1, vol, 0.78) == (0.5, 0.0, 0.05)
    r0, r1, r2 = clamp_to_volume(0.8, 0.4, 0.3, vol, 0.78)
    assert math.hypot(r0, r1) == pytest.approx(0.78) and r2 == 0.3 and r1 / r0 == pytest.approx(0.5)


def test_the_field_acts_on_z_in_iagf_sa():
    run = run_trial(spec3(method="IAGF-SA"), operator_seed=1)
    applied = [s for s in run.trial.samples if s.applied]
    assert applied, "the guidance force never acted"
    assert max(abs(s.f_c[2]) for s in applied) > 0.1  # [N] a vertical component of f_c
    assert all(s.f_c.shape == (3,) for s in run.trial.samples)


# --- reaching the raised goal ---------------------------------------------------------------------

@pytest.mark.parametrize("method", list(Method))
def test_a_3d_trial_grasps_the_raised_goal_under_each_method(method):
    run = run_trial(spec3(method=method), operator_seed=2)
    trial = run.trial
    assert trial.outcome == "success", [e for e in trial.events if e.kind != "switch_prompt"]
    assert [e.goal for e in trial.events if e.kind == "grasp_success"] == [RAISED]
    goal = trial.start_goal_positions[RAISED]
    t_grasp = trial.t_grasp
    at = min(trial.samples, key=lambda s: abs(s.t - t_grasp))
    assert at.x[2] == pytest.approx(goal[2], abs=0.03)  # the operator brought the TCP up to it
    m = trial.metrics()
    assert all(math.isfinite(v) for v in m.values())
    assert 0 < m["completion_time"] < 30 and 0 <= m["alignment_time"] <= m["completion_time"]
    assert trial.arm.warnings == 0
    assert any(s.applied for s in trial.samples) == (method is Method.IAGF_SA)
    # half way to the grasp the inference has told the raised goal from the desk item below it
    half = min(trial.samples, key=lambda s: abs(s.t - t_grasp / 2))
    k = ("A", "B", "C").index(RAISED)
    assert half.g_star == k and half.posterior[k] > 0.5, half.posterior


def test_a_3d_switch_from_the_shelf_to_the_desk_item_below_is_prompted_and_completed():
    other = next(n for n in ("A", "C") if f"{RAISED}->{n}" in ("B->A", "B->C"))
    run = run_trial(spec3(method="SA", task=f"{RAISED}->{other}", device="haptic"), operator_seed=4)
    trial = run.trial
    prompts = [e for e in trial.events if e.kind == "switch_prompt"]
    assert len(prompts) == 1 and prompts[0].goal == other
    assert trial.outcome == "success"


@pytest.mark.skipif(not weights_available(3), reason="the 3-D ACT weights are not installed")
def test_a_3d_trial_with_the_act_policies_grasps_the_raised_goal():
    run = run_trial(spec3(method="IAGF-SA", policy="act"), operator_seed=5)
    assert run.trial.outcome == "success"


# --- the operator in 3-D --------------------------------------------------------------------------

def _obs(t, x, goal):
    return OperatorObservation(t=t, x=np.asarray(x, float), x_dot=np.zeros(3), goals={"A": np.asarray(goal, float)},
                               goal_sequence=("A",), f_c=np.zeros(3))


def test_the_joystick_operator_uses_two_sticks_in_3d():
    quiet = OperatorParams(noise_sd=0.0, noise_floor=0.0, visual_delay=0.0)
    op = GoalDirectedOperator(quiet, JoystickDevice(), max_speed=V, rng=np.random.default_rng(0))
    cmd = op.act(_obs(0.0, [0.5, 0.0, 0.2], [0.5, 0.0, 0.4]))  # straight up: the right stick only
    assert cmd.dims == 3 and cmd.v[:2].tolist() == [0.0, 0.0] and cmd.v[2] > 0
    # a vertical error inside the right stick's deadzone gives no z, the left stick still acts
    dz = 0.5 * VERTICAL_DEADZONE * V / quiet.approach_gain
    cmd = op.act(_obs(0.01, [0.5, 0.0, 0.2], [0.6, 0.0, 0.2 + dz]))
    assert cmd.v[2] == 0.0 and cmd.v[0] > 0
    assert math.hypot(*cmd.v) <= V * (1 + 1e-9)


def test_the_operator_lifts_the_hand_clear_of_a_shelf_it_passes_over():
    from iagf.operators import HAND_MARGIN, SHELF_CLEARANCE, _over_shelves

    tray = ((0.675, 0.765, -0.05, 0.05, 0.27),)
    x = np.array([0.68, 0.0, 0.28])  # over the tray's near edge, goal on the desk in front of it
    err = np.array([0.60, 0.02, 0.145]) - x
    aim = _over_shelves(err, x, tray)
    assert aim[:2].tolist() == err[:2].tolist() and aim[2] == pytest.approx(0.27 + SHELF_CLEARANCE - 0.28)
    x_off = np.array([0.675 - HAND_MARGIN - 0.06, 0.0, 0.28])  # clear of it, nothing ahead: descends
    assert _over_shelves(np.array([0.60, 0.02, 0.145]) - x_off, x_off, tray)[2] < 0
    up = np.array([0.72, 0.0, 0.345]) - x  # the goal on the tray lies above the clearance: unchanged
    assert _over_shelves(up, x, tray).tolist() == up.tolist()
    planar = np.array([0.1, 0.0])
    assert _over_shelves(planar, np.zeros(2), tray) is planar


def test_a_missed_3d_grasp_returns_to_where_it_began_and_the_trial_goes_on():
    trial = Trial(spec3(method="SA", task="A"))
    trial.step(HumanCommand.zero(3), 0.2)
    x0 = trial.arm.position  # at the start, high above the desk and far from every item
    trial.step(HumanCommand(v=np.zeros(3), grasp=True), 0.05)
    trial.step(HumanCommand.zero(3), 4.5)
    kinds = [e.kind for e in trial.events]
    assert kinds == ["grasp_start", "grasp_missed"] and not trial.done
    assert np.linalg.norm(trial.arm.position - x0) < 0.005  # lifted back, held there by x_d
    trial.step(HumanCommand.from_velocity([0.0, 0.0, -0.1], max_speed=V), 0.5)
    assert trial.arm.position[2] < x0[2] - 0.02  # and it takes commands again


def test_the_metrics_on_3d_series_use_the_ball_around_the_goal_point():
    from iagf.metrics import ALIGNMENT_RADIUS, alignment_time, trial_metrics

    t = np.arange(5) * 0.5
    goal = np.array([0.6, 0.0, 0.15])
    # horizontally on the goal throughout; only the last two samples are within the radius in height
    x = np.array([[0.6, 0.0, 0.15 + h] for h in (0.20, 0.12, 0.08, 0.03, 0.0)])
    assert alignment_time(t, x, goal, t_grasp=2.0) == pytest.approx(0.5)  # from t = 1.5 s
    assert alignment_time(t, x[:, :2], goal[:2], t_grasp=2.0) == pytest.approx(2.0)  # the planar disc: all
    assert ALIGNMENT_RADIUS == 0.05
    a_h = x + np.array([0.0, 0.0, -0.01])  # the human goes straight down
    a_r = x + np.array([0.01, 0.0, 0.0])  # the robot sideways: orthogonal in 3-D
    m = trial_metrics(t, x, a_h, a_r, np.full(5, 0.06), goal, t_grasp=2.0)
    assert m.disagreement == pytest.approx(1.0) and m.completion_time == 2.0


def test_a_3d_trial_refuses_a_planar_decision_loop():
    from iagf.trial import load_decision

    planar = load_decision("analytic", IAGFConfig())
    with pytest.raises(IAGFError, match="3-D decision loop"):
        Trial(spec3(), decision=planar)
    assert load_decision("analytic", IAGFConfig(), dims=3).dims == 3
    with pytest.raises(IAGFError, match="dims"):
        load_decision("analytic", IAGFConfig(), dims=4)


@pytest.mark.parametrize("reference", ["path", "reanchored"])
def test_the_other_reference_modes_run_in_3d(reference):
    from dataclasses import replace

    cfg = replace(IAGFConfig(), reference=reference)
    run = run_trial(spec3(method="IAGF-SA", task="A", config=cfg), operator_seed=6)
    assert run.trial.outcome == "success" and run.trial.arm.warnings == 0
    assert not any(e.kind == "command_refused" for e in run.trial.events)


def test_3d_samples_record_the_force_applied_on_their_tick():
    """A 3-D IAGF-SA trial: every decision step's sample carries the f_c its own tick applied."""
    trial = Trial(TrialSpec(method="IAGF-SA", task="B", layout="shelf", dims=3, policy="analytic", seed=1))
    trial.set_command(HumanCommand(v=np.array([0.05, 0.08, 0.02]), grasp=False))
    applied = 0
    for _ in range(800):
        n = len(trial.samples)
        trial.tick()
        if len(trial.samples) > n:
            np.testing.assert_array_equal(trial.samples[-1].f_c, trial.f_c)
            applied += trial.samples[-1].applied
    assert applied > 0
