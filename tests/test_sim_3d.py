"""The simulated arm and scene in the 3-D mode: Eq. 1 on z, the 3-D refusals, the
3-D grasp (desk and shelf), the layout API, and the planar mode left exactly as it was."""

import hashlib
import math
import re

import mujoco
import numpy as np
import pytest

from iagf.config import IAGFConfig
from iagf.errors import CommandRefused, IAGFError
from iagf.sim.arm import SimArm
from iagf.sim.controller import PANDA_MAX_ACCEL, CommandLimits
from iagf.sim.grasp import CAPTURE_HEIGHT, CAPTURE_RADIUS, GraspPhase, capture_band, item_under_gripper
from iagf.sim.scene import (
    DEFAULT_LAYOUT,
    GRASP_APPROACH_Z,
    LAYOUTS,
    SHELF_LAYOUT,
    Layout,
    Shelf,
    build_mjcf,
    build_model,
    goal_point,
)

#: sha256 of build_mjcf(layout) with the mesh file paths cut to their names, computed with the
#: code of commit 345d412 (before shelves, base_z and the 3-D mode existed).
PLANAR_MJCF_SHA256 = {
    "default": "7ac9ca480a92f74342fcd01cc42b771cdd4438822313bca0ccb00e3a3ea7aa92",
    "default~7": "4816c3e333fea67e2927037251b8011a33f87501c85a22d09be2b7eafa315e80",
    "mirrored": "f8c2691f8792ed318d3abe2be3c541f9cf1e2c768321ad19c52af955ae032679",
    "mirrored~7": "24762a8896fbf01d0007fbcaeb10da6bc4ab1be997440b7b5fd2393e249c7e15",
    "singular": "1ed56197dcc9ed122e33ac757a907bf9482af67758e396c83b123bfac4019966",
    "singular~7": "b315165a1770a896026e152b63a20590e4d1f3c13f1e39a77142ee458f7b5400",
}

#: the hand's collision box around the TCP [m] (panda_hand mesh AABB, tool down): ±x, ±y, z from..to
HAND_HALF_X, HAND_HALF_Y, HAND_Z = 0.032, 0.106, (0.032, 0.131)


def drive3(arm, target, *, v=0.2, tmax=8.0, tol=0.002):
    """Straight line at speed v [m/s] (x_d = x + τ·v) until the TCP rests within tol of target."""
    target = np.asarray(target, dtype=float)
    for _ in range(int(tmax * 1000)):
        x = arm.position
        d = target - x
        n = float(np.linalg.norm(d))
        if n < tol and np.linalg.norm(arm.velocity) < 0.01:
            return
        vel = d / n * min(v, 2 * n) if n > 1e-9 else np.zeros(3)
        arm._tick_xyz(*(x + arm.config.horizon * vel).tolist(), *vel.tolist(), 0.0, 0.0, 0.0)
    raise AssertionError(f"TCP did not reach {target}: at {arm.position}")


def grasp3(arm, tmax=8.0):
    arm.start_grasp()
    for _ in range(int(tmax * 1000)):
        arm.hold()
        if arm.grasp_status.phase.finished:
            break
    return arm.grasp_status


# ------------------------------------------------------------------------ planar unchanged


@pytest.mark.parametrize("key", sorted(PLANAR_MJCF_SHA256))
def test_planar_layouts_build_the_mjcf_they_built_before_the_3d_mode(key):
    name, _, seed = key.partition("~")
    lay = LAYOUTS[name] if not seed else LAYOUTS[name].jittered(int(seed))
    text = re.sub(r'file="[^"]*/([^/"]+)"', r'file="\1"', build_mjcf(lay))
    assert hashlib.sha256(text.encode()).hexdigest() == PLANAR_MJCF_SHA256[key]


def _planar_run(**kw):
    arm = SimArm(seed=4, **kw)
    x0 = arm.x
    taus = []
    for i in range(300):
        ph = 2 * math.pi * i / 300
        arm._tick_xy(float(x0[0]) + 0.03 * (math.cos(ph) - 1), float(x0[1]) + 0.03 * math.sin(ph),
                    -0.1 * math.sin(ph), 0.1 * math.cos(ph), 2.0 * math.cos(3 * ph), -1.0)
        taus.append(arm.controller.tau)
    arm.start_grasp()
    for _ in range(300):
        arm.hold()
        taus.append(arm.controller.tau)
    return np.array(taus), arm.q


def test_planar_ticks_with_dims_2_are_the_default_arms_bit_for_bit():
    a, qa = _planar_run()
    b, qb = _planar_run(dims=2)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(qa, qb)


def test_3d_kernel_holding_z_gives_the_planar_kernels_torques_bit_for_bit():
    """While the grasp primitive runs, the 3-D arm uses the planar law (z held stiffly): the
    3-D kernel's hold_z path and the planar kernel share their arithmetic exactly."""
    arm = SimArm(seed=2)
    c, d, m = arm.controller, arm.data, arm.model
    x0 = arm.x
    for i in range(200):
        mujoco.mj_step1(m, d)
        cmd = (float(x0[0]) + 0.0005 * i, float(x0[1]) - 0.0002 * i, 0.1, -0.05, 1.5, -0.7)
        saved = (c._work.copy(), c._has_prev)
        c._compute_xy(d, *cmd)
        planar = c.tau
        c._work[:] = saved[0]
        c._has_prev = saved[1]
        c._compute_xyz(d, cmd[0], cmd[1], 0.3, cmd[2], cmd[3], 0.2, cmd[4], cmd[5], 9.0, hold_z=True)
        np.testing.assert_array_equal(c.tau, planar)
        mujoco.mj_step2(m, d)


# ------------------------------------------------------------------------ the 3-D arm


def _reference_torques3(c, data, J_prev, x_d, xd_dot, f_c):
    """The 3-D law the direct way (numpy, two solves): Eq. 1 on x, y, z, the caps on the
    3-vector, orientation hold, τ = Jᵀ Λ (a − J̇q̇) + h + Nᵀ τ_0, the joint limits."""
    from iagf.sim.controller import JOINT_TORQUE_LIMIT

    g, m = c.gains, c.model
    jac = np.zeros((6, m.nv))
    mujoco.mj_jacSite(m, data, jac[:3], jac[3:], c.site)
    J = jac[:, :7]
    q, qd = data.qpos[:7].copy(), data.qvel[:7].copy()
    v6 = J @ qd
    pos = data.site_xpos[c.site]
    a3 = c.law3.MinvK @ (x_d - pos) + c.law3.MinvD @ (xd_dot - v6[:3]) + c.law3.Minv @ f_c
    n = v6[:3] + a3 * c.dt
    if np.linalg.norm(n) > c.max_speed:
        a3 = (n * (c.max_speed / np.linalg.norm(n)) - v6[:3]) / c.dt
    if np.linalg.norm(a3) > PANDA_MAX_ACCEL:
        a3 = a3 * (PANDA_MAX_ACCEL / np.linalg.norm(a3))
    Re = c.R_d @ data.site_xmat[c.site].reshape(3, 3).T
    e_R = 0.5 * np.array([Re[2, 1] - Re[1, 2], Re[0, 2] - Re[2, 0], Re[1, 0] - Re[0, 1]])
    a = np.concatenate([a3, g.K_R * e_R - g.D_R * v6[3:]])
    if J_prev is not None:
        a -= (v6 - J_prev @ qd) / c.dt
    Minv = np.zeros((m.nv, m.nv))
    mujoco.mj_solveM(m, data, Minv, np.eye(m.nv))
    Minv = Minv[:7, :7]
    Lam = np.linalg.inv(J @ Minv @ J.T + g.reg * np.eye(6))
    tau0 = g.K_n * (c.q_posture - q) - g.D_n * qd
    tau = J.T @ Lam @ a + data.qfrc_bias[:7] + (np.eye(7) - J.T @ Lam @ J @ Minv) @ tau0
    lo, hi, mg = c.q_lo, c.q_hi, g.limit_margin
    tau += g.limit_k * (np.maximum(mg - (q - lo), 0.0) - np.maximum(mg - (hi - q), 0.0))
    tau -= 20.0 * np.sign(qd) * np.maximum(np.abs(qd) - c._v_soft, 0.0)
    return np.clip(tau, -JOINT_TORQUE_LIMIT, JOINT_TORQUE_LIMIT), J.copy()


def test_the_compiled_3d_law_equals_the_numpy_reference():
    """Along a helix with a guidance force, then a far diagonal step (speed and accel caps)."""
    arm = SimArm(seed=3, dims=3)
    c, d, m = arm.controller, arm.data, arm.model
    p0 = arm.position
    cmds = []
    for i in range(600):
        ph = 2 * math.pi * i / 600
        cmds.append((p0 + [0.04 * (math.cos(ph) - 1), 0.04 * math.sin(ph), 0.05 * i / 600],
                     np.array([-0.4 * math.sin(ph), 0.4 * math.cos(ph), 0.05]),
                     np.array([3.0 * math.cos(3 * ph), -2.0, 1.5 * math.sin(ph)])))
    cmds += [(p0 + [0.15, -0.1, 0.2], np.zeros(3), np.zeros(3))] * 300
    J_prev = None
    capped = 0
    for x_d, v_d, f_c in cmds:
        mujoco.mj_step1(m, d)
        expected, J_prev_next = _reference_torques3(c, d, J_prev, x_d, v_d, f_c)
        c.compute(d, x_d, v_d, f_c)
        np.testing.assert_allclose(c.tau, expected, rtol=0, atol=1e-9)
        capped += np.linalg.norm(c.acceleration) >= PANDA_MAX_ACCEL - 1e-9
        J_prev = J_prev_next
        mujoco.mj_step2(m, d)
    assert capped > 10  # the acceleration cap was exercised


def _msd_step(M, K, D, A, t):
    wn, z = np.sqrt(K / M), D / (2 * np.sqrt(K * M))
    wd = wn * np.sqrt(1 - z**2)
    return A * (1 - np.exp(-z * wn * t) * (np.cos(wd * t) + z / np.sqrt(1 - z**2) * np.sin(wd * t)))


def _rise_and_overshoot(t, y, A):
    rise = t[np.argmax(y >= 0.9 * A)] - t[np.argmax(y >= 0.1 * A)]
    return rise, (y.max() - A) / A


@pytest.mark.parametrize("A", [0.02, -0.02])
def test_a_step_in_z_follows_the_mass_spring_damper_of_M_K_D(A):
    cfg = IAGFConfig(D=9.0)  # ζ = 0.3: underdamped, so rise and overshoot both tell M, K, D apart
    arm = SimArm(config=cfg, seed=None, dims=3)
    p0 = arm.position
    ys, xy = [], []
    for _ in range(1500):
        arm._tick_xyz(p0[0], p0[1], p0[2] + A, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        p = arm.position
        ys.append((p[2] - p0[2]) * np.sign(A))
        xy.append(np.hypot(p[0] - p0[0], p[1] - p0[1]))
    t = np.arange(1, 1501) * 1e-3
    y = np.array(ys)
    rise, over = _rise_and_overshoot(t, y, abs(A))
    rise_ref, over_ref = _rise_and_overshoot(t, _msd_step(cfg.M, cfg.K, cfg.D, abs(A), t), abs(A))
    assert over_ref > 0.3
    assert rise == pytest.approx(rise_ref, rel=0.05)
    assert over == pytest.approx(over_ref, rel=0.05)
    assert max(xy) < 1e-3  # x, y stay where they were


def test_a_constant_vertical_force_gives_the_offset_K_inverse_f_c():
    cfg = IAGFConfig()
    arm = SimArm(config=cfg, seed=None, dims=3)
    p0 = arm.position
    f = np.array([1.5, -1.0, 3.0])
    for _ in range(1500):
        arm._tick_xyz(*p0.tolist(), 0.0, 0.0, 0.0, *f.tolist())
    np.testing.assert_allclose(arm.position - p0, f / cfg.K, atol=3e-4)  # (10, −6.7, 20) mm


def test_speed_and_acceleration_caps_act_on_the_3d_vector():
    cfg = IAGFConfig()
    arm = SimArm(config=cfg, seed=None, dims=3)
    p0 = arm.position
    peak_v, peak_a = 0.0, 0.0
    for _ in range(700):
        arm._tick_xyz(p0[0] + 0.15, p0[1], p0[2] + 0.15, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        v = arm.velocity
        peak_v = max(peak_v, float(np.linalg.norm(v)))
        peak_a = max(peak_a, float(np.linalg.norm(arm.controller.acceleration)))
        assert abs(v[0] - v[2]) < 0.02  # straight along the diagonal
    assert cfg.max_speed * 0.9 < peak_v <= cfg.max_speed * 1.02
    assert PANDA_MAX_ACCEL * 0.99 < peak_a <= PANDA_MAX_ACCEL + 1e-9


def test_measured_xyz_is_the_step_start_state_and_position_velocity_are_3d():
    arm = SimArm(seed=None, dims=3)
    p, v = arm.position, arm.velocity
    assert p.shape == (3,) and v.shape == (3,)
    assert arm._measured_xyz() == (*p.tolist(), *v.tolist())
    np.testing.assert_allclose(p, arm.layout.start, atol=1e-9)
    arm._tick_xyz(*(p + [0.0, 0.0, 0.01]).tolist(), 0.0, 0.0, 0.05, 0.0, 0.0, 0.0)
    before_p, before_v = arm.position, arm.velocity
    arm._tick_xyz(*(p + [0.0, 0.0, 0.01]).tolist(), 0.0, 0.0, 0.05, 0.0, 0.0, 0.0)
    meas = arm._measured_xyz()
    np.testing.assert_allclose(meas[:3], before_p, rtol=0, atol=1e-12)
    np.testing.assert_allclose(meas[3:], before_v, rtol=0, atol=1e-12)
    assert before_v[2] > 0.0 and arm.position[2] > before_p[2]


def test_hold_in_3d_holds_x_y_and_z():
    arm = SimArm(seed=None, dims=3)
    p0 = arm.position
    for _ in range(300):  # moving up and sideways
        arm._tick_xyz(p0[0], p0[1] + 0.03, p0[2] + 0.03, 0.0, 0.1, 0.1, 0.0, 0.0, 0.0)
    arm.hold()
    h = arm.position
    arm.hold(1500)
    assert np.linalg.norm(arm.position - h) < 0.02
    arm.hold(500)
    assert np.linalg.norm(arm.velocity) < 1e-2
    assert abs(arm.position[2] - h[2]) < 0.02 and arm.position[2] > p0[2] + 0.01


@pytest.mark.parametrize("z", [0.01, 0.65, -0.2])
def test_a_3d_target_outside_z_range_is_refused_naming_z_and_changes_nothing(z):
    arm = SimArm(seed=None, dims=3)
    p = arm.position
    for _ in range(100):
        arm._tick_xyz(p[0] + 0.02, p[1], p[2], 0.1, 0.0, 0.0, 0.0, 0.0, 0.0)
    d = arm.data
    before = (d.qpos.copy(), d.qvel.copy(), d.time, d.ctrl.copy(), arm._measured_xyz())
    with pytest.raises(CommandRefused, match=r"x_d's z=.* outside z_range \[0.02, 0.6\]"):
        arm._tick_xyz(p[0], p[1], z, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    np.testing.assert_array_equal(d.qpos, before[0])
    np.testing.assert_array_equal(d.qvel, before[1])
    assert d.time == before[2]
    np.testing.assert_array_equal(d.ctrl, before[3])
    assert arm._measured_xyz() == before[4]
    x_hold = arm.position
    arm.hold(800)  # then it holds where the refusal found it
    assert np.linalg.norm(arm.position - x_hold) < 5e-3


def test_z_range_is_a_command_limit():
    arm = SimArm(seed=None, dims=3, limits=CommandLimits(z_range=(0.25, 0.3)))
    p = arm.position
    with pytest.raises(CommandRefused, match="z=0.200 m lies outside z_range"):
        arm._tick_xyz(p[0], p[1], 0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    arm._tick_xyz(p[0], p[1], 0.26, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for bad in [(0.3, 0.2), (0.1, float("nan")), (0.2,)]:
        with pytest.raises(IAGFError, match="z_range"):
            CommandLimits(z_range=bad)


def _bad3(p):
    x, y, z = (float(v) for v in p)
    return [
        ((x, y, float("nan")), (0, 0, 0), (0, 0, 0), "x_d must be finite"),
        ((x, y, z), (0, 0, float("inf")), (0, 0, 0), "xd_dot must be finite"),
        ((x, y, z), (0, 0, 0), (0, float("nan"), 0), "f_c must be finite"),
        ((0.9, 0.0, z), (0, 0, 0), (0, 0, 0), "reach"),
        ((x, y, z), (0.0, 1.0, 1.5), (0, 0, 0), r"\|xd_dot\|=1.803"),  # each axis < 1.7, the norm not
        ((x, y, z), (0, 0, 0), (0.0, 60.0, 90.0), r"\|f_c\|=108.2"),
        ((x, y, z + 0.31), (0, 0, 0), (0, 0, 0), "0.310 m from the TCP"),  # the offset counts z
    ]


@pytest.mark.parametrize("k", range(7))
def test_3d_refusals_use_3d_norms_and_step_nothing(k):
    arm = SimArm(seed=1, dims=3)
    p = arm.position
    x_d, v, f, msg = _bad3(p)[k]
    t = arm.time
    with pytest.raises(CommandRefused, match=msg):
        arm._tick_xyz(*x_d, *v, *f)
    with pytest.raises(CommandRefused, match=msg):
        arm.tick(x_d, v, f)
    assert arm.time == t


def test_tick_of_a_3d_arm_validates_shapes_and_steps_like_tick_xyz():
    a, b = SimArm(seed=3, dims=3), SimArm(seed=3, dims=3)
    p = a.position
    for i in range(50):
        cmd = (p + [0.001 * i, 0.0, -0.001 * i], [0.05, 0.0, -0.05], [0.5, 0.0, 1.0])
        a.tick(*cmd)
        b._tick_xyz(*(float(v) for c in cmd for v in c))
    np.testing.assert_array_equal(a.q, b.q)
    with pytest.raises(CommandRefused, match=r"shape \(3,\)"):
        a.tick(p[:2], np.zeros(3), np.zeros(3))
    with pytest.raises(CommandRefused, match="numeric"):
        a.tick(p, "fast", np.zeros(3))


def test_planar_and_3d_entry_points_refuse_the_other_mode():
    arm3 = SimArm(seed=None, dims=3)
    p = arm3.position
    with pytest.raises(IAGFError, match="3-D"):
        arm3._tick_xy(float(p[0]), float(p[1]), 0.0, 0.0, 0.0, 0.0)
    with pytest.raises(CommandRefused, match=r"shape \(3,\)"):
        arm3.tick(p[:2], np.zeros(2), np.zeros(2))
    arm2 = SimArm(seed=None)
    with pytest.raises(IAGFError, match="_tick_xyz needs a 3-D arm"):
        arm2._tick_xyz(*p.tolist(), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    with pytest.raises(IAGFError, match="3-D arm"):
        arm2._measured_xyz()
    with pytest.raises(IAGFError, match="supports dims"):
        SimArm(SHELF_LAYOUT, seed=None)  # the shelf layout is 3-D only
    with pytest.raises(IAGFError, match="dims"):
        SimArm(seed=None, dims=4)


# ------------------------------------------------------------------------ 3-D grasp


@pytest.mark.parametrize("name", ["A", "B"])
def test_3d_grasp_of_a_desk_item_from_its_goal_point_lifts_it_back_to_that_height(name):
    arm = SimArm(DEFAULT_LAYOUT, seed=None, dims=3)
    before = arm.item_positions()[name].copy()
    goal = arm.goal_points()[name]
    drive3(arm, goal)
    z0 = arm.position[2]
    st = grasp3(arm)
    assert st.phase is GraspPhase.GRASPED and st.item == name
    lifted = arm.item_positions()[name]
    assert lifted[2] - before[2] >= arm.grasp_primitive.p.min_lift
    assert abs(arm.position[2] - z0) < 0.01  # lifted back to where the grasp began
    assert arm.warnings == 0


def test_3d_grasp_from_high_above_the_goal_point_captures_nothing_and_moves_nothing():
    arm = SimArm(DEFAULT_LAYOUT, seed=None, dims=3)
    before = {n: p.copy() for n, p in arm.item_positions().items()}
    goal = arm.goal_points()["A"]
    drive3(arm, goal + [0.0, 0.0, 0.2])
    z0 = arm.position[2]
    st = grasp3(arm)
    assert arm.grasp_primitive.target is None
    assert st.phase is GraspPhase.MISSED and st.item is None
    for n, p in arm.item_positions().items():
        np.testing.assert_allclose(p, before[n], atol=2e-3)
    assert arm.position[2] <= z0 + 0.005  # a miss never rises above where it began


def test_3d_grasp_just_above_the_capture_band_misses_and_just_inside_captures():
    lay = DEFAULT_LAYOUT
    for dz, captured in ((CAPTURE_HEIGHT - 0.004, True), (CAPTURE_HEIGHT + 0.006, False)):
        arm = SimArm(lay, seed=None, dims=3)
        drive3(arm, arm.goal_points()["C"] + [0.0, 0.0, dz], tol=0.0015)
        st = grasp3(arm)
        assert (arm.grasp_primitive.target == "C") is captured
        assert (st.phase is GraspPhase.GRASPED and st.item == "C") is captured


@pytest.mark.parametrize("name", ["A", "B", "C"])
def test_shelf_layout_every_item_is_grasped_from_its_goal_point(name):
    """The shelf layout's goal points are reachable by the real controller and each item is
    taken from there — B from the tray; m(q) at the goals as documented: A and B well
    conditioned, C's below m_th (SinGF-D), as in the default layout."""
    cfg = IAGFConfig()
    arm = SimArm(SHELF_LAYOUT, config=cfg, seed=1, dims=3)
    before = arm.item_positions()[name].copy()
    drive3(arm, arm.goal_points()[name])
    m = arm.manipulability()
    if name == "C":
        assert cfg.m_crit < m < cfg.m_th
    else:
        assert m > 0.07
    z0 = arm.position[2]
    st = grasp3(arm)
    assert st.phase is GraspPhase.GRASPED and st.item == name
    assert arm.item_positions()[name][2] - before[2] >= arm.grasp_primitive.p.min_lift
    assert abs(arm.position[2] - z0) < 0.01  # back at the height where the grasp began
    assert arm.warnings == 0


def test_the_cached_shelf_model_equals_a_fresh_compile():
    from iagf.sim.scene import compile_model

    lay = SHELF_LAYOUT.jittered(4)
    a, b = build_model(lay), compile_model(lay)
    arrays = [f for f in dir(b) if not f.startswith("_") and isinstance(getattr(b, f), np.ndarray)]
    assert [f for f in arrays if not np.array_equal(getattr(a, f), getattr(b, f))] == []


def test_while_the_grasp_runs_a_bad_3d_command_is_still_refused_and_steps_nothing():
    arm = SimArm(DEFAULT_LAYOUT, seed=None, dims=3)
    drive3(arm, arm.goal_points()["B"])
    arm.start_grasp()
    arm.hold(50)
    assert arm.grasp_primitive.active
    p, t = arm.position, arm.time
    with pytest.raises(CommandRefused, match="z_range"):
        arm._tick_xyz(p[0], p[1], 0.7, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert arm.time == t
    for _ in range(6000):  # a valid command is overridden by the primitive until it finishes
        arm._tick_xyz(*p.tolist(), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        if arm.grasp_status.phase.finished:
            break
    assert arm.grasp_status.succeeded("B")


def test_a_miss_over_the_tray_stays_above_it():
    arm = SimArm(SHELF_LAYOUT, seed=None, dims=3)
    tray = SHELF_LAYOUT.shelves[0]
    above = np.array([tray.centre_xy[0] - 0.03, tray.centre_xy[1] + 0.04, tray.top_z + 0.08])
    drive3(arm, above)
    arm.start_grasp()
    lowest = arm.position[2]
    for _ in range(5000):
        arm.hold()
        lowest = min(lowest, float(arm.position[2]))
        if arm.grasp_status.phase.finished:
            break
    assert arm.grasp_status.phase is GraspPhase.MISSED
    assert lowest - arm.grasp_primitive.p.fingertip_depth > tray.top_z  # fingertips never on the tray
    assert arm.item_positions()["B"][2] == pytest.approx(tray.top_z + 0.0125, abs=2e-3)


def test_a_miss_beside_the_tray_descends_to_the_desk_and_one_overlapping_it_stays_above():
    from iagf.sim.grasp import HAND_HALF_EXTENTS

    tray = SHELF_LAYOUT.shelves[0]
    assert HAND_HALF_EXTENTS[0] >= HAND_HALF_X and HAND_HALF_EXTENTS[1] >= HAND_HALF_Y
    edge = tray.centre_xy[0] - tray.size[0]
    lows = {}
    for gap in (HAND_HALF_EXTENTS[0] + 0.01, HAND_HALF_EXTENTS[0] - 0.01):  # hand clear of / over the edge
        arm = SimArm(SHELF_LAYOUT, seed=None, dims=3)
        drive3(arm, (edge - gap, -0.12, 0.33))  # beside the tray, above its top, away from the items
        arm.start_grasp()
        lowest = arm.position[2]
        for _ in range(5000):
            arm.hold()
            lowest = min(lowest, float(arm.position[2]))
            if arm.grasp_status.phase.finished:
                break
        assert arm.grasp_status.phase is GraspPhase.MISSED
        lows[gap > HAND_HALF_EXTENTS[0]] = lowest
    assert lows[True] < 0.05  # clear of the tray: down toward the desk (empty_z)
    assert lows[False] - arm.grasp_primitive.p.fingertip_depth > tray.top_z  # the hand overlaps it: stays above


def test_capture_band_and_the_3d_criterion_of_item_under_gripper():
    it = DEFAULT_LAYOUT.item("A")
    c = np.array([*it.xy, it.height / 2])
    lo, hi = capture_band(it, c[2])
    assert lo == pytest.approx(it.grasp_z) and hi == pytest.approx(goal_point(it)[2] + CAPTURE_HEIGHT)
    items = {"A": it}
    xy = c[:2] + [0.01, 0.0]
    assert item_under_gripper(xy, {"A": c}, tcp_z=hi - 1e-6, items=items) == "A"
    assert item_under_gripper(xy, {"A": c}, tcp_z=hi + 1e-6, items=items) is None
    assert item_under_gripper(xy, {"A": c}, tcp_z=lo - 1e-6, items=items) is None
    assert item_under_gripper(xy, {"A": c}) == "A"  # planar: height not asked
    assert item_under_gripper(c[:2] + [CAPTURE_RADIUS + 1e-4, 0], {"A": c}, tcp_z=lo, items=items) is None
    with pytest.raises(IAGFError, match="needs items"):
        item_under_gripper(xy, {"A": c}, tcp_z=0.1)


# ------------------------------------------------------------------------ layout API


def test_shelf_geoms_are_in_the_model_and_b_stands_on_the_tray():
    m = build_model(SHELF_LAYOUT)
    tray = SHELF_LAYOUT.shelves[0]
    g = m.geom(f"shelf_{tray.name}")
    assert g.type[0] == mujoco.mjtGeom.mjGEOM_BOX
    np.testing.assert_allclose(m.geom_size[g.id], tray.size)
    np.testing.assert_allclose(m.geom_pos[g.id], [*tray.centre_xy, tray.top_z - tray.size[2]])
    assert "shelf_" not in build_mjcf(DEFAULT_LAYOUT)
    arm = SimArm(SHELF_LAYOUT, seed=3, dims=3)
    arm.hold(600)
    b = arm.item_positions()["B"]
    assert b[2] == pytest.approx(tray.top_z + arm.layout.item("B").height / 2, abs=1e-3)
    assert tray.holds(b[:2])


def test_goal_points_are_pre_grasp_points_and_follow_the_items():
    for lay in (DEFAULT_LAYOUT, SHELF_LAYOUT):
        for it in lay.items:
            g = lay.goal_point(it.name)
            np.testing.assert_allclose(g, [*it.xy, it.base_z + it.height + GRASP_APPROACH_Z])
            lo, hi = lay.z_range
            assert lo <= g[2] <= hi
    arm = SimArm(SHELF_LAYOUT, seed=5, dims=3)
    pos = arm.item_positions()
    for n, g in arm.goal_points().items():
        np.testing.assert_allclose(g, goal_point(arm.layout.item(n), pos[n]))
        np.testing.assert_allclose(g[:2], pos[n][:2])
    with pytest.raises(IAGFError, match=r"\(3,\)"):
        goal_point(DEFAULT_LAYOUT.item("A"), (0.5, 0.1))


def test_shelf_layout_headings_to_a_and_b_nearly_coincide_and_the_tray_clears_a():
    lay = SHELF_LAYOUT
    s = lay.start
    head = {}
    for n in "AB":
        d = lay.goal_point(n) - s
        head[n] = math.degrees(math.atan2(d[1], d[0]))
    assert abs(head["A"] - head["B"]) < 20.0
    da, db = lay.goal_point("A") - s, lay.goal_point("B") - s
    assert da[2] < -0.05 and db[2] > 0.05  # A below the start, B above: height separates them
    assert lay.item("B").base_z == lay.shelves[0].top_z > 0.25
    tray = lay.shelves[0]
    a = lay.item("A")
    # the hand grasping A, A jittered toward the tray: no overlap with the tray's box
    ax = a.xy[0] + lay.jitter
    assert ax + HAND_HALF_X < tray.centre_xy[0] - tray.size[0]
    # B stays on the tray under any jitter
    b = lay.item("B")
    assert abs(b.xy[0] - tray.centre_xy[0]) + lay.jitter + b.size[0] <= tray.size[0]
    assert abs(b.xy[1] - tray.centre_xy[1]) + lay.jitter + b.size[1] <= tray.size[1]
    # the straight line start → B's goal passes the tray's near edge with the fingertips above it
    x_edge = tray.centre_xy[0] - tray.size[0] - 0.011  # the fingers' leading edge
    frac = (x_edge - s[0]) / db[0]
    assert s[2] + frac * db[2] - 0.0095 > tray.top_z + 0.03
    for seed in range(20):
        lay.jittered(seed)  # stays valid (B on the tray)


def test_switch_plane_in_3d():
    lay = SHELF_LAYOUT
    plane = lay.switch_line("B", dims=3)
    assert len(plane.point) == 3 and len(plane.normal) == 3
    s, g = lay.start, lay.goal_point("B")
    assert plane.signed_distance(s) < 0 < plane.signed_distance(g)
    assert plane.signed_distance(s + lay.switch_fraction * (g - s)) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(np.linalg.norm(plane.normal), 1.0)
    p2 = lay.switch_line(g, origin=s)  # 3-D points: a plane without dims
    assert p2 == plane
    with pytest.raises(IAGFError, match="shape"):
        lay.switch_line(g, origin=s[:2])
    with pytest.raises(IAGFError, match="shape"):
        plane.signed_distance(s[:2])
    line = DEFAULT_LAYOUT.switch_line("A")  # planar as before
    assert len(line.normal) == 2


def test_workspace_volume_and_layout_validation():
    assert DEFAULT_LAYOUT.workspace_volume == (*DEFAULT_LAYOUT.workspace, *DEFAULT_LAYOUT.z_range)
    assert DEFAULT_LAYOUT.dims == (2, 3) and SHELF_LAYOUT.dims == (3,)
    from dataclasses import replace

    with pytest.raises(IAGFError, match="dims"):
        replace(DEFAULT_LAYOUT, dims=(4,))
    with pytest.raises(IAGFError, match="z_range"):
        replace(DEFAULT_LAYOUT, z_range=(0.3, 0.1))
    with pytest.raises(IAGFError, match="outside z_range"):
        replace(DEFAULT_LAYOUT, z_range=(0.1, 0.15))  # B's goal point (0.075 m) below it
    b_floating = replace(SHELF_LAYOUT.item("B"), xy=(0.60, -0.2))
    with pytest.raises(IAGFError, match="stands on no shelf"):
        replace(SHELF_LAYOUT, items=(SHELF_LAYOUT.items[0], b_floating, SHELF_LAYOUT.items[2]))
    with pytest.raises(IAGFError, match="top_z"):
        Shelf("t", (0.5, 0.0), (0.05, 0.05, 0.2), top_z=0.2)  # would reach below the desk
    lay = replace(DEFAULT_LAYOUT, dims=[3], z_range=[0.05, 0.4])  # sequences stored as tuples
    assert lay.dims == (3,) and lay.z_range == (0.05, 0.4) and isinstance(lay, Layout)
    with pytest.raises(IAGFError, match="z_range"):
        replace(DEFAULT_LAYOUT, z_range=(0.05, 0.2, 0.4))
    with pytest.raises(IAGFError, match="Shelf"):
        replace(DEFAULT_LAYOUT, shelves=((0.5, 0.0),))
