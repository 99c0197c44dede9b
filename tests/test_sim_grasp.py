"""The grasp primitive on the real MuJoCo desk: the hand's geometry, centring within the capture
radius (items × offsets in every direction), misses that leave the items where they stand."""

import math

import mujoco
import numpy as np
import pytest

from iagf.errors import IAGFError
from iagf.metrics import ALIGNMENT_RADIUS
from iagf.sim.arm import SimArm
from iagf.sim.grasp import CAPTURE_RADIUS, GraspParams, GraspPhase, item_under_gripper

ZERO = np.zeros(2)
#: The eight planar directions of the offsets: ±x, ±y and the diagonals.
DIRECTIONS = {f"{a:+.0f}x{b:+.0f}y": np.array([a, b]) / math.hypot(a, b)
              for a, b in [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, -1), (1, -1), (-1, 1)]}


def drive_to(arm, target, *, v=0.2, tmax=6.0):
    """Straight line at speed v [m/s] until the TCP rests within 2 mm of ``target``."""
    for _ in range(int(tmax * 1000)):
        x = arm.x
        d = np.asarray(target) - x
        n = float(np.linalg.norm(d))
        if n < 0.002 and np.linalg.norm(arm.x_dot) < 0.01:
            return
        vel = d / n * min(v, 2 * n) if n > 1e-9 else ZERO
        arm.tick(x + arm.config.horizon * vel, vel, ZERO)
    raise AssertionError(f"TCP did not reach {target}")


def grasp(arm, tmax=8.0):
    arm.start_grasp()
    for _ in range(int(tmax * 1000)):
        arm.hold()
        if arm.grasp_status.phase.finished:
            break
    return arm.grasp_status


def grasp_at_offset(name, offset):
    arm = SimArm(seed=None)
    start = arm.item_positions()[name].copy()
    drive_to(arm, np.asarray(arm.layout.item(name).xy) + offset)
    return arm, start, grasp(arm)


def test_the_fingers_are_the_franka_hands():
    """Pads, stroke and grip force of the Franka Hand (URDF of example-robot-data; libfranka)."""
    arm = SimArm(seed=None)
    m = arm.model
    for body in ("panda_leftfinger", "panda_rightfinger"):
        b = m.body(body).id
        boxes = [g for g in range(m.ngeom) if m.geom_bodyid[g] == b and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX]
        sizes = {tuple(np.round(2 * m.geom_size[g] * 1000, 2)) for g in boxes}
        assert (17.5, 15.2, 18.5) in sizes  # the rubber fingertip pad [mm]
    for j in ("panda_finger_joint1", "panda_finger_joint2"):
        assert tuple(m.jnt_range[m.joint(j).id]) == (0.0, 0.04)  # 2 × 40 mm = 80 mm stroke
    assert arm.data.qpos[7] + arm.data.qpos[8] == pytest.approx(0.08)  # opens fully
    assert arm.warnings == 0


@pytest.mark.parametrize("direction", list(DIRECTIONS))
@pytest.mark.parametrize("name", ["A", "B", "C"])
def test_an_offset_of_1_5_cm_in_any_direction_is_grasped(name, direction):
    arm, _, status = grasp_at_offset(name, 0.015 * DIRECTIONS[direction])
    assert status.phase is GraspPhase.GRASPED and status.item == name
    assert arm.item_positions()[name][2] - arm.layout.item(name).height / 2 >= 0.05
    assert arm.warnings == 0


@pytest.mark.parametrize("direction", ["+1x+0y", "+0x+1y", "-1x-1y", "+1x-1y"])
@pytest.mark.parametrize("name", ["A", "B", "C"])
def test_a_miss_at_3_cm_moves_the_item_less_than_1_cm(name, direction):
    arm, start, status = grasp_at_offset(name, 0.03 * DIRECTIONS[direction])
    assert status.phase is GraspPhase.MISSED and status.item is None
    arm.hold(300)
    moved = np.linalg.norm(arm.item_positions()[name] - start)
    assert moved <= 0.01, f"item {name} moved {moved * 100:.1f} cm"
    assert arm.warnings == 0


def test_just_outside_the_capture_radius_nothing_is_centred_on():
    arm, start, status = grasp_at_offset("A", np.array([CAPTURE_RADIUS + 0.006, 0.0]))
    assert arm.grasp_primitive.target is None and status.phase is GraspPhase.MISSED
    assert np.linalg.norm(arm.item_positions()["A"] - start) <= 0.01


def test_the_capture_criterion_is_the_nearest_item_within_the_radius():
    items = {"A": np.array([0.5, 0.0, 0.04]), "B": np.array([0.53, 0.0, 0.01])}
    assert item_under_gripper((0.51, 0.0), items) == "A"
    assert item_under_gripper((0.52, 0.0), items) == "B"
    assert item_under_gripper((0.5, CAPTURE_RADIUS + 1e-4), items) is None
    assert item_under_gripper((0.5, 0.015), items, capture_radius=0.01) is None
    assert item_under_gripper((0.5, 0.0), {}) is None


def test_alignment_still_needs_fine_tuning():
    """The capture radius is well inside the paper's alignment radius (5 cm)."""
    assert GraspParams().capture_radius == CAPTURE_RADIUS <= 0.02 < ALIGNMENT_RADIUS


@pytest.mark.parametrize("field", ["capture_radius", "centre_speed", "align_tol", "close_time"])
def test_bad_grasp_params_are_refused_naming_the_field(field):
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(IAGFError, match=field):
            GraspParams(**{field: bad})
