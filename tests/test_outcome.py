"""Free-play outcomes (iagf.outcome): closed forms of the tilt and the classification, and the
real physics: a grasp that closes on nothing is a miss, an item pushed over is knocked over,
a grasp that holds an item is a success and the desk resets (arm and items) after the stated
delay — the engine's snapshot carries each."""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
import pytest

from app.session.input import LeasedCommand
from app.session.trial_engine import FREE_PLAY_RESTART_S, TrialEngine
from iagf.errors import IAGFError
from iagf.outcome import (KNOCKED_TILT_RAD, MISSED_SHOW_S, OutcomeKind, free_play_outcome,
                          knocked_over, tilt)

LEASE = LeasedCommand(u=(0.0, 0.0), grasp=False, live=True, reason="live", seq=0, t_client=0.0,
                      expired_at=None)
UP = (1.0, 0.0, 0.0, 0.0)


def about_x(angle: float) -> tuple[float, float, float, float]:
    return (math.cos(angle / 2), math.sin(angle / 2), 0.0, 0.0)


@dataclass(frozen=True)
class Ev:
    t: float
    kind: str
    goal: str | None = None


# ----------------------------------------------------------------------------- closed forms
@pytest.mark.parametrize("angle", [0.0, 0.3, math.pi / 3, 2.0, math.pi])
def test_tilt_is_the_angle_of_a_rotation_about_a_horizontal_axis(angle):
    assert tilt(about_x(angle)) == pytest.approx(angle, abs=1e-7)
    q = (math.cos(angle / 2), 0.0, math.sin(angle / 2), 0.0)  # about y
    assert tilt(q) == pytest.approx(angle, abs=1e-7)


def test_yaw_is_not_tilt_and_bad_quaternions_are_refused():
    assert tilt((math.cos(0.7), 0.0, 0.0, math.sin(0.7))) == pytest.approx(0.0, abs=1e-9)
    for bad in [(1, 0, 0), (2.0, 0, 0, 0), (float("nan"), 0, 0, 0), (0, 0, 0, 0)]:
        with pytest.raises(IAGFError, match="quaternion"):
            tilt(bad)
    with pytest.raises(IAGFError, match="threshold"):
        knocked_over({"A": UP}, threshold=0.0)


def test_knocked_over_uses_the_documented_threshold():
    assert KNOCKED_TILT_RAD == pytest.approx(math.radians(60))
    quats = {"A": about_x(KNOCKED_TILT_RAD + 1e-3), "B": about_x(KNOCKED_TILT_RAD - 1e-3), "C": UP}
    assert knocked_over(quats) == ("A",)


def test_classification_priority_and_the_miss_window():
    up = {"A": UP, "B": UP, "C": UP}
    assert free_play_outcome([], up, t=1.0) is None
    missed = [Ev(1.0, "grasp_start"), Ev(2.5, "grasp_missed")]
    o = free_play_outcome(missed, up, t=2.5 + MISSED_SHOW_S)
    assert o is not None and o.kind is OutcomeKind.MISSED and o.t == 2.5
    assert o.title == "Missed — nothing between the fingers" and not o.sticky
    assert free_play_outcome(missed, up, t=2.5 + MISSED_SHOW_S + 1e-6) is None  # shown 3 s
    assert free_play_outcome(missed + [Ev(3.0, "grasp_start")], up, t=3.1) is None  # next try
    fallen = dict(up, C=about_x(math.pi / 2))
    o = free_play_outcome(missed, fallen, t=2.6)
    assert o.kind is OutcomeKind.KNOCKED_OVER and o.item == "C" and o.sticky
    assert o.title == "Item C knocked over — Restart"
    done = missed + [Ev(4.0, "grasp_start"), Ev(5.5, "grasp_success", "B")]
    o = free_play_outcome(done, fallen, t=6.0)
    assert o.kind is OutcomeKind.GRASPED and o.item == "B" and o.title == "Grasped B ✓"
    with pytest.raises(IAGFError, match="t must be finite"):
        free_play_outcome([], up, t=float("inf"))


# ----------------------------------------------------------------------------- real physics
def snap(engine):
    return engine.observe(method=engine.method, lease=LEASE)


def run(engine, v, grasp, seconds):
    for _ in range(int(seconds * 1000)):
        engine.command(np.asarray(v, dtype=float), grasp)
        engine.tick()


def drive(engine, target, *, tol=0.003, max_s=8.0):
    """Steer (NA: the command is the motion) until the TCP rests over ``target``."""
    for _ in range(int(max_s * 1000)):
        e = np.asarray(target) - engine.arm.x
        d = float(np.linalg.norm(e))
        if d < tol and np.linalg.norm(engine.arm.x_dot) < 0.01:
            break
        engine.command(e / d * min(0.15, 3 * d) if d > 1e-9 else np.zeros(2), False)
        engine.tick()
    run(engine, (0, 0), False, 0.2)


def grasp(engine, max_s=8.0):
    """Press and hold the grasp button until the primitive finished (then release)."""
    trial = engine.trial
    n = len(trial.events)
    for _ in range(int(max_s * 1000)):
        engine.command(np.zeros(2), True)
        engine.tick()
        kinds = [e.kind for e in trial.events[n:]]
        if "grasp_missed" in kinds or "grasp_success" in kinds or trial.done:
            break
    run(engine, (0, 0), False, 0.05)


def test_a_grasp_on_empty_desk_is_a_miss():
    engine = TrialEngine("NA", policy="analytic", seed=0)
    assert snap(engine).outcome is None
    grasp(engine)  # at the start pose, nothing under the fingers
    s = snap(engine)
    assert s.outcome is not None and s.outcome.kind is OutcomeKind.MISSED, s.events
    assert s.to_json()["outcome"]["title"] == "Missed — nothing between the fingers"
    run(engine, (0, 0), False, MISSED_SHOW_S + 0.1)
    assert snap(engine).outcome is None
    assert not engine.trial.done


def test_an_item_pushed_over_is_knocked_over_until_restart():
    engine = TrialEngine("NA", policy="analytic", seed=0)
    m, d = engine.arm.model, engine.arm.data
    j = m.joint("item_A_free").id
    adr, vadr = m.jnt_qposadr[j], m.jnt_dofadr[j]
    d.qvel[vadr:vadr + 3] = 0.0
    d.qvel[vadr + 3] = 12.0  # a flick about x: the glue stick falls over under MuJoCo's physics
    run(engine, (0, 0), False, 1.5)
    q = d.qpos[adr + 3:adr + 7]
    assert tilt(q) > KNOCKED_TILT_RAD
    s = snap(engine)
    assert s.outcome is not None and s.outcome.kind is OutcomeKind.KNOCKED_OVER
    assert s.outcome.item == "A"
    assert engine.arm.warnings == 0


def test_a_successful_grasp_is_reported_then_the_desk_resets():
    engine = TrialEngine("NA", policy="analytic", seed=0)
    b0 = engine.trial.start_goal_positions["B"].copy()
    drive(engine, b0)
    grasp(engine)
    s = snap(engine)
    assert s.outcome is not None and s.outcome.kind is OutcomeKind.GRASPED, s.events
    assert s.outcome.item == "B" and s.reset_in is not None
    assert 0.0 < s.reset_in <= FREE_PLAY_RESTART_S
    old = engine.trial
    run(engine, (0, 0), False, s.reset_in - 0.5)
    assert engine.trial is old and snap(engine).outcome.kind is OutcomeKind.GRASPED  # still shown
    run(engine, (0, 0), False, 1.0)
    assert engine.trial is not old
    s = snap(engine)
    assert s.outcome is None and s.t < 1.0
    np.testing.assert_allclose(engine.trial.goal_positions["B"], b0, atol=1e-3)  # items reset
