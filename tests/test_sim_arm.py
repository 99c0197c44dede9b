"""SimArm end to end: scripted operator grasps A, B, C; low-m route; 60 s without warnings; determinism."""

import numpy as np
import pytest

from iagf.config import IAGFConfig
from iagf.sim.arm import SimArm
from iagf.sim.grasp import GraspPhase

ZERO = np.zeros(2)


def drive_to(arm, target, *, v=0.2, tmax=6.0, every=50):
    """A scripted operator: straight line at speed v [m/s]; returns m(q) sampled along the way."""
    cfg = arm.config
    ms = []
    for i in range(int(tmax * 1000)):
        x = arm.x
        d = np.asarray(target) - x
        n = float(np.linalg.norm(d))
        if n < 0.002 and np.linalg.norm(arm.x_dot) < 0.01:
            break
        vel = d / n * min(v, 2 * n) if n > 1e-9 else ZERO
        arm.tick(x + cfg.horizon * vel, vel, ZERO)
        if i % every == 0:
            ms.append(arm.manipulability())
    return ms


def grasp(arm, tmax=8.0):
    arm.start_grasp()
    for _ in range(int(tmax * 1000)):
        arm.hold()
        if arm.grasp_status.phase.finished:
            break
    return arm.grasp_status


@pytest.mark.parametrize("name", ["A", "B", "C"])
def test_scripted_operator_drives_to_each_item_and_grasps_it(name):
    arm = SimArm(seed=7)
    item = arm.layout.item(name)
    z0 = arm.item_positions()[name][2]
    drive_to(arm, item.xy)
    status = grasp(arm)
    assert status.phase is GraspPhase.GRASPED and status.item == name and status.succeeded(name)
    assert arm.item_positions()[name][2] - z0 >= 0.05
    assert arm.warnings == 0


def test_grasping_nothing_is_recorded_as_missed():
    arm = SimArm(seed=None)
    drive_to(arm, (0.5, 0.1))
    status = grasp(arm)
    assert status.phase is GraspPhase.MISSED and status.item is None and not status.succeeded("A")


def test_a_wrong_item_is_recorded_as_that_item():
    arm = SimArm(seed=None)
    drive_to(arm, arm.layout.item("B").xy)
    status = grasp(arm)
    assert status.item == "B" and not status.succeeded("A")


def test_route_to_C_lowers_manipulability_below_the_warning_threshold():
    cfg = IAGFConfig()
    arm = SimArm(seed=None)
    m_start = arm.manipulability()
    ms = drive_to(arm, arm.layout.item("C").xy)
    assert m_start > cfg.m_th * 1.3
    assert min(ms) < cfg.m_th


def _run(seed, seconds):
    arm = SimArm(seed=seed)
    x0 = arm.x
    traj = []
    for i in range(int(seconds * 1000)):
        t = i * 1e-3
        w = 2 * np.pi / 8.0
        x_d = x0 + 0.12 * np.array([np.sin(w * t), 1 - np.cos(w * t)])
        v_d = 0.12 * w * np.array([np.cos(w * t), np.sin(w * t)])
        arm.tick(x_d, v_d, np.array([np.sin(3 * t), 0.0]))
        if i % 100 == 0:
            traj.append(np.concatenate([arm.data.qpos, arm.data.qvel]))
    return arm, np.array(traj)


def test_sixty_seconds_without_warnings_and_one_seed_reproduces_exactly():
    arm, a = _run(3, 60.0)
    assert arm.warnings == 0 and arm.time == pytest.approx(60.0)
    assert np.all(np.isfinite(a))
    _, b = _run(3, 5.0)
    np.testing.assert_array_equal(a[: len(b)], b)
    _, c = _run(4, 5.0)
    assert not np.array_equal(a[: len(c)], c)  # another seed, another layout


def test_reset_restores_the_start():
    arm = SimArm(seed=1)
    x0, q0 = arm.x, arm.q
    drive_to(arm, (0.6, 0.1), tmax=1.0)
    arm.reset(1)
    np.testing.assert_array_equal(arm.q, q0)
    np.testing.assert_allclose(arm.x, x0, atol=1e-9)
    assert arm.time == 0.0


def test_item_plane_reads_the_items_where_they_stand_now_in_the_order_asked():
    from iagf.errors import IAGFError

    arm = SimArm(seed=3)
    arm.hold(200)  # the items settle
    for names in (("A", "B", "C"), ("C", "A")):
        got = arm.item_plane(names)
        items = arm.item_positions()
        assert got.shape == (len(names), 2) and got.flags.c_contiguous
        assert np.array_equal(got, np.array([items[n][:2] for n in names]))
    b = arm.model.body("item_B").id  # an item moved: read where it is now, not where it was
    arm.data.qpos[arm.model.jnt_qposadr[arm.model.body_jntadr[b]]] += 0.05
    arm._synced = False
    assert arm.item_plane(("A", "B", "C"))[1, 0] == pytest.approx(arm.item_positions()["B"][0])
    with pytest.raises(IAGFError, match="no item named 'D'.*'A', 'B', 'C'"):
        arm.item_plane(("A", "D"))
