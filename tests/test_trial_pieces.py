"""The trial's pure pieces in closed form: reference, workspace clamp, guidance force, switch
prompter and grasp judge (:mod:`iagf.trial`)."""

import math

import numpy as np
import pytest

from iagf.config import IAGFConfig, Reference
from iagf.events import EventKind, TrialOutcome
from iagf.field import FieldMode, FieldSample, FieldSource, active_damping, guidance_force
from iagf.sim.grasp import GraspPhase
from iagf.sim.scene import SwitchLine
from iagf.trial.grasp_judge import judge_grasp
from iagf.trial.guidance import NO_GUIDANCE, Guidance
from iagf.trial.prompter import SwitchPrompter
from iagf.trial.reference import commanded_velocity, plan_reference, tick_reference
from iagf.trial.workspace import PlaneWorkspace, clamp_to_workspace

H = 0.2  # τ [s]
BOX = PlaneWorkspace((0.2, 0.7, -0.4, 0.4), 0.6)
NORM = lambda v: math.hypot(v[0], v[1])  # noqa: E731


def test_clamp_moves_into_the_box_then_radially_into_the_reach():
    assert clamp_to_workspace(0.4, 0.1, BOX.box, BOX.reach) == (0.4, 0.1)  # inside: the same floats
    assert clamp_to_workspace(0.1, 0.0, BOX.box, BOX.reach) == (0.2, 0.0)  # below x_min
    r0, r1 = clamp_to_workspace(0.6, 0.3, BOX.box, BOX.reach)  # in the box, beyond the reach
    assert math.hypot(r0, r1) == pytest.approx(0.6) and r1 / r0 == pytest.approx(0.5)
    assert BOX.clamp((0.9, 0.0)) == (0.6, 0.0)  # box: 0.7, then reach: 0.6


def test_commanded_velocity_per_method_and_the_speed_cap():
    x, v_h, a_SA = np.array([0.4, 0.0]), np.array([0.1, 0.0]), np.array([0.4, 0.02])
    kw = dict(horizon=H, max_speed=0.25, norm=NORM)
    assert not np.any(commanded_velocity(v_h, a_SA, x, blends=True, idle=True, **kw))
    np.testing.assert_array_equal(commanded_velocity(v_h, a_SA, x, blends=False, idle=False, **kw), v_h)
    np.testing.assert_allclose(commanded_velocity(v_h, a_SA, x, blends=True, idle=False, **kw), [0.0, 0.1])
    far = np.array([0.4, 0.2])  # (a_SA − x)/τ = 1 m/s: capped to 0.25 m/s along +y
    np.testing.assert_allclose(commanded_velocity(v_h, far, x, blends=True, idle=False, **kw), [0.0, 0.25])


def test_held_plan_clamps_x_d_and_makes_xd_dot_consistent():
    plan = plan_reference((0.5, 0.0), (0.5, 0.0), mode=Reference.HELD, horizon=H, clamp=BOX.clamp)
    assert plan.held == (0.6, 0.0)  # x_k + τ·ẋ_d = 0.6 + 0 … = (0.6, 0): on the reach
    assert plan.xd_dot == pytest.approx((0.5, 0.0))  # (0.6 − 0.5)/0.2
    assert plan.constant == (plan.held, plan.xd_dot)
    r, s = tick_reference(plan, (0.55, 0.0), mode=Reference.HELD, elapsed=0.01, horizon=H, clamp=BOX.clamp)
    assert (r, s) == plan.constant
    inside = plan_reference((0.4, 0.0), (0.1, 0.0), mode=Reference.HELD, horizon=H, clamp=BOX.clamp)
    assert inside.held == pytest.approx((0.42, 0.0)) and inside.xd_dot == pytest.approx((0.1, 0.0))


def test_path_and_reanchored_references_per_tick_and_their_clamp():
    plan = plan_reference((0.4, 0.0), (0.1, 0.2), mode=Reference.PATH, horizon=H, clamp=BOX.clamp)
    r, s = tick_reference(plan, (0.41, 0.0), mode=Reference.PATH, elapsed=0.03, horizon=H, clamp=BOX.clamp)
    assert r == pytest.approx((0.403, 0.006)) and s == (0.1, 0.2)
    r, s = tick_reference(plan, (0.41, 0.0), mode=Reference.REANCHORED, elapsed=0.03, horizon=H, clamp=BOX.clamp)
    assert r == pytest.approx((0.43, 0.04)) and s == (0.1, 0.2)
    fast = plan_reference((0.55, 0.0), (1.0, 0.0), mode=Reference.REANCHORED, horizon=H, clamp=BOX.clamp)
    r, s = tick_reference(fast, (0.58, 0.0), mode=Reference.REANCHORED, elapsed=0.0, horizon=H, clamp=BOX.clamp)
    assert r == (0.6, 0.0) and s == pytest.approx(((0.6 - 0.58) / H, 0.0))  # stops at the edge, slides


def _field(mode, d_h=0.5):
    u = np.array([1.0, 0.0])
    return FieldSample(mode=mode, d1=1.0, d2=0.5, d_h=d_h, v_r=u, v_h=u, source=FieldSource.INTENT)


def test_guidance_force_closed_form_and_the_field_formula():
    cfg = IAGFConfig()
    meas = (0.40, 0.10, 0.05, -0.02)  # x, ẋ as measured
    x_d, xd_dot = (0.43, 0.12), (0.1, 0.05)
    passive = Guidance.of(_field(FieldMode.PASSIVE), applies=True, config=cfg)
    assert passive.k == -cfg.K_d * 0.5
    f = passive.force(x_d, xd_dot, meas)
    assert f == (passive.k * 0.05, passive.k * -0.02)
    assert f[0] * meas[2] + f[1] * meas[3] <= 0.0  # it only damps
    active = Guidance.of(_field(FieldMode.ACTIVE), applies=True, config=cfg)
    D_a = active_damping(cfg.K_p * 0.5, K=cfg.K, M=cfg.M, zeta=cfg.field_damping_ratio)
    assert (active.k, active.D_a) == (cfg.K_p * 0.5, D_a)
    f = active.force(x_d, xd_dot, meas)
    want = [cfg.K_p * 0.5 * (x_d[i] - meas[i]) + D_a * (xd_dot[i] - meas[2 + i]) for i in (0, 1)]
    assert f == pytest.approx(want, rel=1e-15)
    for mode, g in ((FieldMode.PASSIVE, passive), (FieldMode.ACTIVE, active)):
        ref = guidance_force(_field(mode), K_p=cfg.K_p, K_d=cfg.K_d, x_d=x_d, x=meas[:2], x_dot=meas[2:],
                             xd_dot=xd_dot, D_a=D_a if mode is FieldMode.ACTIVE else 0.0)
        np.testing.assert_allclose(g.force(x_d, xd_dot, meas), ref, rtol=1e-15)
    assert Guidance.of(_field(FieldMode.ACTIVE), applies=False, config=cfg) is NO_GUIDANCE
    assert Guidance.of(None, applies=True, config=cfg) is NO_GUIDANCE
    assert NO_GUIDANCE.force(x_d, xd_dot, meas) == (0.0, 0.0)
    assert NO_GUIDANCE.force((0.0,) * 3, (0.0,) * 3, (0.0,) * 6) == (0.0, 0.0, 0.0)


def _line_at(x0):
    """A line x = x0 with its normal +x, whatever the heading and origin."""
    return lambda toward, origin=None: SwitchLine(point=(x0, 0.0), normal=(1.0, 0.0))


def test_switch_prompter_prompts_on_the_line_and_moves_its_origin():
    goals = np.array([[0.6, 0.2], [0.6, 0.0], [0.6, -0.2]])
    p = SwitchPrompter(("A", "B", "A"))
    assert p.target == "A" and p.pending
    p, line = p.step(1.0, np.array([0.45, 0.0]), goals, _line_at(0.5))
    assert p.prompts == () and line.normal == (1.0, 0.0)
    p, _ = p.step(1.1, np.array([0.5, 0.0]), goals, _line_at(0.5))  # n·(x − p) = 0: on the line
    assert p.prompts == (1.1,) and p.target == "B" and p.origin.tolist() == [0.5, 0.0]
    p, _ = p.step(1.2, np.array([0.7, 0.0]), goals, _line_at(0.6))
    assert p.prompts == (1.1, 1.2) and p.target == "A" and not p.pending
    same, line = p.step(1.3, np.array([0.9, 0.0]), goals, _line_at(0.6))
    assert same is p and line is None  # no prompt left: no line


@pytest.mark.parametrize("phase, item, prompted_all, free_play, want", [
    (GraspPhase.GRASPED, "C", True, False, (EventKind.GRASP_SUCCESS, "C", TrialOutcome.SUCCESS)),
    (GraspPhase.GRASPED, "C", False, False, (EventKind.GRASP_WRONG, "C", TrialOutcome.WRONG_ITEM)),
    (GraspPhase.GRASPED, "A", True, False, (EventKind.GRASP_WRONG, "A", TrialOutcome.WRONG_ITEM)),
    (GraspPhase.GRASPED, "A", False, True, (EventKind.GRASP_SUCCESS, "A", TrialOutcome.SUCCESS)),
    (GraspPhase.MISSED, None, True, False, (EventKind.GRASP_MISSED, None, None)),
    (GraspPhase.MISSED, None, True, True, (EventKind.GRASP_MISSED, None, None)),
])
def test_grasp_judge(phase, item, prompted_all, free_play, want):
    v = judge_grasp(phase, item, final_goal="C", prompted_all=prompted_all, free_play=free_play)
    assert (v.event, v.goal, v.outcome) == want


def test_spec_parses_its_vocabulary_into_enums():
    from iagf.policies.kind import PolicyKind
    from iagf.devices import Device
    from iagf.errors import IAGFError
    from iagf.trial import TrialSpec

    spec = TrialSpec(method="SA", task="A", device="haptic", policy="analytic")
    assert spec.device is Device.HAPTIC and spec.policy is PolicyKind.ANALYTIC
    with pytest.raises(IAGFError, match=r"device must be one of \['joystick', 'haptic'\]"):
        TrialSpec(method="SA", task="A", device="mouse")
    with pytest.raises(IAGFError, match=r"policy must be one of \['act', 'analytic'\]"):
        TrialSpec(method="SA", task="A", policy="oracle")
