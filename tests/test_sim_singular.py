"""The "singular" free-play layout: m ≤ m_crit is reachable inside its workspace box, and a real
IAGF-SA trial there switches SinGF on — SinGF-D slows the approach to the base column against SA,
SinGF-S takes over at m ≤ m_crit."""

import numpy as np
import pytest

from iagf.command import HumanCommand
from iagf.config import IAGFConfig
from iagf.sim.arm import SimArm
from iagf.sim.scene import LAYOUTS, get_layout
from iagf.trial import Trial, TrialSpec

from tests.test_sim_grasp import drive_to, grasp

CFG = IAGFConfig()
#: Beyond the item by the base column, inside the workspace box (x ≥ 0.22 m).
COLUMN = np.array([0.22, -0.09])
#: Beyond the item near the edge of reach (the box ends at x = 0.82 m).
EDGE = np.array([0.82, -0.06])


def _min_m_on_the_way(arm, target, v=0.1, seconds=4.0):
    lo, hi = arm.layout.workspace[0], arm.layout.workspace[1]
    assert lo <= target[0] <= hi
    ms = []
    for i in range(int(seconds * 1000)):
        e = target - arm.x
        n = float(np.linalg.norm(e))
        vel = e / n * min(v, 2 * n) if n > 1e-9 else np.zeros(2)
        arm.tick(arm.x + arm.config.horizon * vel, vel)
        if i % 50 == 0:
            ms.append(arm.manipulability())
    return min(ms)


def test_the_layout_is_selectable_and_its_items_stand_where_m_is_low():
    lay = get_layout("singular")
    assert LAYOUTS["singular"] is lay
    arm = SimArm(lay, seed=None)
    assert arm.manipulability() > CFG.m_th  # the start is comfortable
    drive_to(arm, lay.item("C").xy)
    assert CFG.m_crit < arm.manipulability() <= CFG.m_th  # over C: SinGF-D
    assert grasp(arm).succeeded("C")
    assert arm.warnings == 0


@pytest.mark.parametrize("target", [COLUMN, EDGE], ids=["base-column", "edge-of-reach"])
def test_m_at_or_below_m_crit_is_reachable_inside_the_workspace(target):
    arm = SimArm(get_layout("singular"), seed=None)
    assert _min_m_on_the_way(arm, target) <= CFG.m_crit
    assert arm.warnings == 0


def _approach(method: str, seconds: float = 4.0):
    """Steer at 0.1 m/s from the start toward the base column, past C (SinGF alone in IAGF-SA)."""
    trial = Trial(TrialSpec(method=method, task="C", layout="singular", seed=0, timeout_s=30,
                            policy="analytic", use_intent_field=False, free_play=True))
    t_band = None
    while trial.t < seconds:
        e = COLUMN - trial.arm.x
        trial.step(HumanCommand.from_velocity(e / np.linalg.norm(e) * 0.1, max_speed=CFG.max_speed), 0.01)
        if t_band is None and trial.arm.x[0] <= 0.34:
            t_band = trial.t
    return trial, t_band


@pytest.fixture(scope="module")
def approaches():
    return {m: _approach(m) for m in ("SA", "IAGF-SA")}


def test_singgf_d_slows_the_approach_to_the_singular_region(approaches):
    (sa, t_sa), (iagf, t_iagf) = approaches["SA"], approaches["IAGF-SA"]
    assert t_sa is not None and t_iagf is not None
    assert t_iagf >= 1.3 * t_sa  # the same command, damped once m ≤ m_th
    damped = [s for s in iagf.samples if s.applied and s.field_mode == "passive"]
    assert damped and all(CFG.m_crit < s.m <= CFG.m_th for s in damped)
    assert all(float(np.dot(s.f_c, s.x_dot)) <= 1e-12 for s in damped)  # it only resists
    assert not any(s.applied for s in sa.samples)
    assert iagf.arm.warnings == 0 and sa.arm.warnings == 0


def test_singgf_s_takes_over_at_m_crit(approaches):
    iagf, _ = approaches["IAGF-SA"]
    stiff = [s for s in iagf.samples if s.applied and s.m <= CFG.m_crit]
    assert stiff, "the trial never reached m ≤ m_crit"
    assert all(s.field_mode == "active" for s in stiff)
    assert any(np.linalg.norm(s.f_c) > 0 for s in stiff)


def test_singgf_s_is_stiffer_steering_away_than_toward_the_singularity():
    """At m ≤ m_crit the stiffness field's radial length along v_h is d1 + d2·v_hᵀv_r,S with
    v_r,S = sign(Δm)·Δx: shorter than d1 while the hand keeps heading into the singular region,
    longer than d1 once it steers away — the paper's active assistance out of it."""
    trial, _ = _approach("IAGF-SA", seconds=3.0)
    toward = [s for s in trial.samples if s.applied and s.m <= CFG.m_crit and s.field_mode == "active"]
    assert toward and all(s.d_h < CFG.d1 for s in toward[2:])
    n = len(trial.samples)
    away = (trial.arm.x - COLUMN) / np.linalg.norm(trial.arm.x - COLUMN)
    for _ in range(8):
        trial.step(HumanCommand.from_velocity(away * 0.1, max_speed=CFG.max_speed), 0.05)
    back = [s for s in trial.samples[n + 1:] if s.applied and s.field_mode == "active" and s.m <= CFG.m_crit]
    assert back, "the retreat left m ≤ m_crit at once"
    assert all(s.d_h > CFG.d1 for s in back)
    # the stiffness force pulls along the retreat
    assert all(float(np.dot(s.f_c, away)) > 0 for s in back)
