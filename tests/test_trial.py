"""The one trial pipeline: methods, field application, holding, prompts, grasp outcomes, determinism."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from iagf.command import HumanCommand
from iagf.config import IAGFConfig
from iagf.errors import CommandRefused, IAGFError
from iagf.methods import Method
from iagf.simulate import run_trial
from iagf.trial import Trial, TrialSpec

V = 0.25  # speed cap [m/s]


def cmd(vx, vy, grasp=False):
    return HumanCommand.from_velocity([vx, vy], grasp=grasp, max_speed=V)


def drive_to(trial: Trial, goal: str, *, speed=0.12, tol=0.004, max_s=10.0):
    """Scripted operator: straight to ``goal`` then stop."""
    g = trial.goal_positions[goal]
    for _ in range(int(max_s / 0.01)):
        e = g - trial.arm.x
        d = float(np.linalg.norm(e))
        if d < tol:
            break
        v = e / d * min(speed, 3.0 * d)
        trial.step(cmd(*v), 0.01)
    trial.step(cmd(0, 0), 0.3)


@pytest.fixture(scope="module")
def runs():
    """One simulated-operator trial per method on S2 (A→C), shared by the tests below."""
    return {m: run_trial(TrialSpec(method=m, task="A->C", seed=3, timeout_s=30, policy="act"), operator_seed=3) for m in Method}


def test_every_method_completes_with_the_simulated_operator(runs):
    for method, run in runs.items():
        trial = run.trial
        assert trial.outcome == "success", (method, trial.events)
        kinds = [e.kind for e in trial.events]
        assert kinds.count("switch_prompt") == 1 and kinds[-1] == "grasp_success"
        assert trial.events[-1].goal == "C"
        m = trial.metrics()
        assert 0 < m["completion_time"] < 30
        assert 0 <= m["disagreement"] <= 2
        assert 0 <= m["alignment_time"] <= m["completion_time"]
        assert 0 < m["min_manipulability"] < 0.2
        assert trial.arm.warnings == 0


def test_guidance_force_acts_in_iagf_sa_only_and_passive_force_only_damps(runs):
    for method, run in runs.items():
        applied = [s for s in run.trial.samples if s.applied]
        if method is Method.IAGF_SA:
            assert len(applied) > 10
            assert any(np.linalg.norm(s.f_c) > 0.1 for s in applied)
            for s in applied:
                if s.field_mode == "passive":
                    assert float(s.f_c @ s.x_dot) <= 1e-9
        else:
            assert not applied
            assert all(np.all(s.f_c == 0) for s in run.trial.samples)
    # the field is still evaluated (for display and recording) in every method
    assert any(s.field_mode for s in runs[Method.SA].trial.samples)


def test_blending_is_absent_in_na_only(runs):
    assert all(s.beta == 0.0 for s in runs[Method.NA].trial.samples)
    assert max(s.beta for s in runs[Method.SA].trial.samples) > 0.1
    na = runs[Method.NA].trial.samples
    assert all(np.array_equal(s.a_SA, s.a_h) for s in na)


def _steady_speed(method: str, speed: float, **cfg_kw) -> tuple[float, Trial]:
    """Median |ẋ| [m/s] over 0.4 s after 0.8 s of a constant command toward +y."""
    cfg = replace(IAGFConfig(), **cfg_kw)
    trial = Trial(TrialSpec(method=method, task="B", seed=0, policy="act", config=cfg))
    trial.step(cmd(0.0, speed), 0.8)
    v = []
    for _ in range(8):
        trial.step(cmd(0.0, speed), 0.05)
        v.append(float(np.linalg.norm(trial.arm.x_dot)))
    return float(np.median(v)), trial


def test_na_executes_the_raw_human_command_at_eq1_steady_state():
    """NA with x_d = a_SA held between decision steps (the default): Eq. 1 settles near
    ẋ = (K·τ + D)/(K·T/2 + D)·v_h along v_h (the spring's mean stretch over one period T)."""
    speed, trial = _steady_speed("NA", 0.08)
    v = trial.arm.x_dot
    c = trial.config
    T = c.policy_period
    assert math.degrees(math.atan2(v[0], v[1])) == pytest.approx(0.0, abs=5.0)
    assert speed == pytest.approx((c.K * c.horizon + c.D) / (c.K * T / 2 + c.D) * 0.08, rel=0.05)


@pytest.mark.parametrize(
    "reference, ratio",
    [("reanchored", lambda c: 1 + c.K * c.horizon / c.D),
     ("held", lambda c: (c.K * c.horizon + c.D) / (c.K * c.policy_period / 2 + c.D)),
     ("path", lambda c: 1.0)],
)
def test_each_reference_gives_its_documented_steady_speed(reference, ratio):
    speed, trial = _steady_speed("NA", 0.08, reference=reference)
    assert trial.config.reference.value == reference
    assert speed == pytest.approx(ratio(trial.config) * 0.08, rel=0.05)


def test_held_reference_is_the_decision_steps_a_SA():
    """Between decision steps x_d stays at the step's a_SA (NA: x_k + τ·v_h), not at x + τ·v."""
    trial = Trial(TrialSpec(method="NA", task="B", seed=0, policy="act"))
    trial.step(cmd(0.0, 0.08), 0.5)
    while round(trial.t / trial.dt) % trial.ticks_per_decision != 0:
        trial.tick()
    trial.tick()  # the decision step's tick
    a_SA = trial.samples[-1].a_SA
    refs = []
    for _ in range(trial.ticks_per_decision - 1):
        trial.tick()
        refs.append(tuple(trial.x_d))
    np.testing.assert_allclose(np.array(refs), np.tile(a_SA, (len(refs), 1)), atol=1e-12)
    assert float(np.linalg.norm(trial.arm.x - trial.samples[-1].x)) > 1e-3  # the arm moved meanwhile


def test_unknown_reference_is_refused_by_name():
    with pytest.raises(IAGFError, match="unknown reference 'tick'.*held"):
        IAGFConfig(reference="tick")
    with pytest.raises(IAGFError, match="field_damping_ratio"):
        IAGFConfig(field_damping_ratio=-1.0)


def test_active_field_brings_its_critical_damping():
    """IAGF-SA, confident and aligned: the recorded active f_c is K_p·d_h·(x_d − x) plus
    D_a·(ẋ_d − ẋ) with D_a = 2·(√((K + K_p·d_h)·M) − √(K·M)); with ζ = 0 it is the paper's term.
    x, ẋ are the state the controller measured for the sample's tick (one tick older than the
    sample's x), x_d = a_SA held and ẋ_d = (a_SA − x_k)/τ."""
    from iagf.field import active_damping

    for zeta in (1.0, 0.0):
        cfg = replace(IAGFConfig(), field_damping_ratio=zeta)
        trial = Trial(TrialSpec(method="IAGF-SA", task="A", seed=0, policy="act", config=cfg))
        trial.step(cmd(0.02, 0.1), 1.2)
        while round(trial.t / trial.dt) % trial.ticks_per_decision != 0:
            trial.tick()
        x_m, v_m = trial.arm.measured_state()
        trial.tick()  # the decision step's tick: its sample records the f_c this tick applies
        s = trial.samples[-1]
        assert s.applied and s.field_mode == "active"
        np.testing.assert_array_equal(s.f_c, trial.f_c)
        D_a = active_damping(cfg.K_p * s.d_h, K=cfg.K, M=cfg.M, zeta=zeta)
        assert (D_a > 5.0) if zeta else (D_a == 0.0)
        xd_dot = (s.a_SA - s.x) / cfg.horizon
        want = cfg.K_p * s.d_h * (s.a_SA - x_m) + D_a * (xd_dot - v_m)
        np.testing.assert_allclose(s.f_c, want, atol=1e-9)


def _speeds(method, v, seconds, **kw):
    trial = Trial(TrialSpec(method=method, seed=0, policy="act", **kw))
    speeds, ms = [], []
    for _ in range(int(seconds / 0.05)):
        trial.step(cmd(*v), 0.05)
        speeds.append(float(np.linalg.norm(trial.arm.x_dot)))
        ms.append(trial.samples[-1].m)
    return np.array(speeds), np.array(ms), trial


def test_stiffness_field_makes_motion_toward_the_inferred_goal_agile():
    """Confident and aligned: IntGF-S adds K_p·d_h to K (and its matched damping D_a to D), so
    IAGF-SA moves faster than SA toward the inferred goal."""
    sa, _, _ = _speeds("SA", (0.02, 0.1), 1.2, task="A")
    iagf, _, trial = _speeds("IAGF-SA", (0.02, 0.1), 1.2, task="A")
    last = trial.samples[-1]
    assert last.applied and last.field_mode == "active" and last.C > trial.config.C_th
    assert iagf[-5:].mean() > 1.04 * sa[-5:].mean()


def test_damping_field_resists_motion_toward_a_singularity():
    """SinGF-D (IntGF ablated): toward the base column m falls below m_th; IAGF-SA damps the
    motion that lowers m, so it is slower there and keeps m higher than SA."""
    sa, m_sa, _ = _speeds("SA", (-0.1, 0.0), 2.5, task="C", use_intent_field=False)
    iagf, m_iagf, trial = _speeds("IAGF-SA", (-0.1, 0.0), 2.5, task="C", use_intent_field=False)
    passive = [s for s in trial.samples if s.applied]
    assert passive and all(s.field_mode == "passive" for s in passive)
    assert min(s.m for s in passive) < trial.config.m_th
    assert iagf[-10:].mean() < 0.75 * sa[-10:].mean()
    assert m_iagf.min() > m_sa.min()


@pytest.mark.parametrize("method", list(Method))
def test_no_input_holds_the_arm_in_every_method(method):
    trial = Trial(TrialSpec(method=method, task="A", seed=0, policy="act"))
    trial.step(cmd(0.0, 0.15), 0.8)  # moving toward A, the posterior grows confident
    assert float(np.linalg.norm(trial.arm.x_dot)) > 0.08
    trial.step(HumanCommand.zero(), 0.15)
    assert float(np.linalg.norm(trial.arm.x_dot)) < 0.01
    x0 = trial.arm.x
    trial.step(HumanCommand.zero(), 1.0)
    assert float(np.linalg.norm(trial.arm.x - x0)) < 0.002  # the robot never moves on its own


@pytest.mark.parametrize("deflection", [(0.0, -1.0), (1.0, 0.0), (-1.0, 0.0), (0.7, 0.7)])
def test_the_arm_stays_in_the_workspace_box(deflection):
    """Full deflection toward any edge: the TCP stops at the desk's workspace box and slides
    along it, it never sweeps off the desk."""
    trial = Trial(TrialSpec(method="IAGF-SA", task="A", seed=0, policy="analytic"))
    x_lo, x_hi, y_lo, y_hi = trial.arm.layout.workspace
    for _ in range(60):
        trial.step(HumanCommand.from_deflection(deflection, max_speed=V), 0.05)
        x = trial.arm.x
        assert x_lo - 0.01 <= x[0] <= x_hi + 0.01 and y_lo - 0.01 <= x[1] <= y_hi + 0.01, x
    assert trial.arm.warnings == 0


def test_speed_cap_holds_under_full_deflection():
    trial = Trial(TrialSpec(method="IAGF-SA", task="A", seed=0, policy="act"))
    peak = 0.0
    for _ in range(60):
        trial.step(HumanCommand.from_deflection([0.0, 1.0], max_speed=V), 0.01)
        peak = max(peak, float(np.linalg.norm(trial.arm.x_dot)))
    assert peak <= V * 1.05


def test_prompts_per_scenario():
    for task, n in [("B", 0), ("B->A", 1), ("A->B->A", 2)]:
        trial = run_trial(TrialSpec(method="SA", task=task, seed=1, timeout_s=30, policy="analytic"), operator_seed=1).trial
        prompts = [e for e in trial.events if e.kind == "switch_prompt"]
        assert len(prompts) == n, (task, trial.events)
        assert [e.goal for e in prompts] == list(trial.spec.task.goals[1:])
        assert trial.outcome == "success"


def test_wrong_item_and_timeout_are_recorded():
    trial = Trial(TrialSpec(method="NA", task="B", seed=0, policy="analytic", timeout_s=20))
    drive_to(trial, "A")
    trial.step(cmd(0, 0, grasp=True), 0.05)
    while not trial.done:
        trial.step(cmd(0, 0), 0.1)
    assert trial.outcome == "wrong_item"
    assert [e.goal for e in trial.events if e.kind == "grasp_wrong"] == ["A"]
    assert math.isnan(trial.metrics()["completion_time"])

    free = Trial(TrialSpec(method="NA", task="B", seed=0, policy="analytic", timeout_s=20, free_play=True))
    drive_to(free, "A")
    free.step(cmd(0, 0, grasp=True), 0.05)
    while not free.done:
        free.step(cmd(0, 0), 0.1)
    assert free.outcome == "success" and free.events[-1].goal == "A"  # free play: any item

    short = Trial(TrialSpec(method="SA", task="B", seed=0, policy="analytic", timeout_s=0.5))
    short.step(cmd(0.05, 0), 2.0)
    assert short.done and short.outcome == "timeout" and short.events[-1].kind == "timeout"
    assert short.t == pytest.approx(0.5, abs=0.002)


def test_same_seeds_give_identical_trials_and_other_seeds_differ():
    def series(seed, op_seed):
        r = run_trial(TrialSpec(method="IAGF-SA", task="C", seed=seed, timeout_s=20, policy="act"), operator_seed=op_seed)
        return np.array([np.r_[s.x, s.f_c, s.posterior] for s in r.trial.samples])

    a, b = series(5, 5), series(5, 5)
    assert a.shape == b.shape and np.array_equal(a, b)
    c = series(5, 6)
    assert c.shape != a.shape or not np.array_equal(a, c)


def test_bad_input_is_refused_and_changes_nothing():
    trial = Trial(TrialSpec(method="SA", task="A", seed=0, policy="analytic"))
    trial.step(cmd(0.1, 0.0), 0.2)
    with pytest.raises(CommandRefused, match="HumanCommand"):
        trial.set_command("go left")  # type: ignore[arg-type]
    with pytest.raises(CommandRefused, match="exceeds"):
        HumanCommand.from_velocity([1.0, 0.0], max_speed=V)
    with pytest.raises(CommandRefused, match="finite"):
        HumanCommand.from_velocity([float("nan"), 0.0], max_speed=V)
    with pytest.raises(CommandRefused, match=r"\[-1, 1\]"):
        HumanCommand.from_deflection([1.5, 0.0], max_speed=V)
    # the last valid command still drives the arm
    x0 = trial.arm.x
    trial.step(cmd(0.1, 0.0), 0.3)
    assert trial.arm.x[0] > x0[0] + 0.01


@pytest.mark.parametrize(
    "kwargs, words",
    [
        (dict(method="teleop", task="A"), "unknown method"),
        (dict(method="SA", task="A->A"), "consecutive goals must differ"),
        (dict(method="SA", task="A->B"), "not a task of S2"),
        (dict(method="SA", task="A", device="wiimote"), "device must be"),
        (dict(method="SA", task="A", layout="moon"), "unknown layout"),
        (dict(method="SA", task="A", timeout_s=-1), "timeout_s"),
        (dict(method="SA", task="A", policy="oracle"), "policy must be one of"),
    ],
)
def test_bad_specs(kwargs, words):
    with pytest.raises(IAGFError) as exc:
        TrialSpec(**kwargs)
    assert words in str(exc.value)


def _move_item(trial: Trial, name: str, dxy) -> None:
    """Slide item ``name`` on the desk by dxy [m] (its free joint), as a push would."""
    import mujoco

    m, d = trial.arm.model, trial.arm.data
    j = m.body(f"item_{name}").jntadr[0]
    a = m.jnt_qposadr[j]
    d.qpos[a:a + 2] += np.asarray(dxy, dtype=float)
    d.qvel[m.jnt_dofadr[j]:m.jnt_dofadr[j] + 6] = 0.0
    mujoco.mj_forward(m, d)


@pytest.mark.parametrize("method", ["SA", "IAGF-SA"])
def test_the_assistance_goes_to_where_an_item_is_now(method):
    """Push A 8 cm sideways mid-trial: the policies, the goal positions and the robot's intended
    direction follow it (before: the start pose — the robot assisted toward empty desk)."""
    trial = Trial(TrialSpec(method=method, task="A", seed=0))
    start_A = trial.goal_positions["A"].copy()
    trial.step(cmd(0.0, 0.1), 0.6)
    _move_item(trial, "A", (0.0, 0.08))
    new_A = trial.goal_positions["A"]
    assert np.linalg.norm(new_A - start_A) == pytest.approx(0.08, abs=0.003)
    np.testing.assert_allclose(trial.start_goal_positions["A"], start_A)
    to_new = new_A - trial.arm.x
    trial.step(HumanCommand(v=0.1 * to_new / np.linalg.norm(to_new), grasp=False), 0.5)
    out = trial.decision_output
    x = trial.arm.x
    u_new = (new_A - x) / np.linalg.norm(new_A - x)
    u_old = (start_A - x) / np.linalg.norm(start_A - x)
    assert out.g_star == 0
    assert float(out.v_r_I @ u_new) > 0.9 and float(out.v_r_I @ u_new) > float(out.v_r_I @ u_old)
    a_A = out.a_g[0] - x
    assert float(a_A @ u_new) / np.linalg.norm(a_A) > 0.9  # π_A heads for A where it is now


def test_the_switching_line_follows_the_first_goal():
    a = Trial(TrialSpec(method="NA", task="A->C", seed=0))
    line0 = a.switch_line
    _move_item(a, "A", (0.0, 0.08))
    a.step(HumanCommand.zero(), 0.06)
    assert a.switch_line.normal != line0.normal
    g = a.goal_positions["A"]
    d = g - np.asarray(a.arm.layout.start_xy)
    np.testing.assert_allclose(a.switch_line.normal, d / np.linalg.norm(d), atol=1e-9)


@pytest.mark.parametrize("method", ["NA", "SA", "IAGF-SA"])
def test_pushing_every_edge_keeps_the_box_the_reach_and_away_from_the_stretched_pose(method):
    """Full deflection toward each of 8 headings for 5 s: the TCP stays in the workspace box and
    within the reach, and m(q) never falls to the stretched arm's (≈ 0 past 0.80 m)."""
    for k in range(8):
        a = k * math.pi / 4
        trial = Trial(TrialSpec(method=method, task="A", seed=0, policy="analytic", timeout_s=30.0))
        lay = trial.arm.layout
        x_lo, x_hi, y_lo, y_hi = lay.workspace
        m_min = 1.0
        for _ in range(100):
            trial.step(HumanCommand.from_deflection([math.cos(a), math.sin(a)], max_speed=V), 0.05)
            x = trial.arm.x
            assert x_lo - 0.01 <= x[0] <= x_hi + 0.01 and y_lo - 0.01 <= x[1] <= y_hi + 0.01, (k, x)
            assert math.hypot(*x) <= lay.reach + 0.01, (k, x)
            m_min = min(m_min, trial.samples[-1].m)
        assert m_min > 0.02, (method, k, m_min)
        assert trial.arm.warnings == 0
