"""The compiled operational-space controller gives the torques of the textbook formulation.

:meth:`OperationalSpaceController.compute` runs the law in one numba-compiled call
(:mod:`iagf.sim.osc_kernel`). This test runs, on the same MuJoCo data every tick, a
straightforward numpy reference — τ = Jᵀ Λ (a − J̇q̇) + h + Nᵀ τ_0 with two solves — and requires
the same torques to 1e-9 N·m, along a trajectory that exercises the speed cap, the guidance
force, the joint-limit spring and the joint-speed damping. The command checks the kernel runs
refuse what the Python checks (:func:`validate_command`, :func:`check_offset`) refuse, with their
messages, and change nothing.
"""

import math

import mujoco
import numpy as np
import pytest

from iagf.sim.arm import SimArm
from iagf.sim.controller import JOINT_TORQUE_LIMIT, PANDA_MAX_ACCEL


class ReferenceOSC:
    """The module docstring's torque law, computed the direct way (own Jacobian history)."""

    def __init__(self, ctl):
        self.c = ctl
        self.J_prev = None

    def torques(self, data, x_d, xd_dot, f_c):
        c, g, m = self.c, self.c.gains, self.c.model
        jac = np.zeros((6, m.nv))
        mujoco.mj_jacSite(m, data, jac[:3], jac[3:], c.site)
        J = jac[:, :7]
        q, qd = data.qpos[:7].copy(), data.qvel[:7].copy()
        v6 = J @ qd
        pos = data.site_xpos[c.site]
        a_xy = c.law.MinvK @ (x_d - pos[:2]) + c.law.MinvD @ (xd_dot - v6[:2]) + c.law.Minv @ f_c
        n = v6[:2] + a_xy * c.dt
        if np.linalg.norm(n) > c.max_speed:
            a_xy = (n * (c.max_speed / np.linalg.norm(n)) - v6[:2]) / c.dt
        if np.linalg.norm(a_xy) > PANDA_MAX_ACCEL:
            a_xy = a_xy * (PANDA_MAX_ACCEL / np.linalg.norm(a_xy))
        Re = c.R_d @ data.site_xmat[c.site].reshape(3, 3).T
        e_R = 0.5 * np.array([Re[2, 1] - Re[1, 2], Re[0, 2] - Re[2, 0], Re[1, 0] - Re[0, 1]])
        a = np.concatenate([a_xy, [g.K_z * (c.z_d - pos[2])], g.K_R * e_R])
        a -= np.array([0, 0, g.D_z, g.D_R, g.D_R, g.D_R]) * v6
        if self.J_prev is not None:
            a -= (v6 - self.J_prev @ qd) / c.dt
        self.J_prev = J.copy()
        Minv = np.zeros((m.nv, m.nv))
        mujoco.mj_solveM(m, data, Minv, np.eye(m.nv))
        Minv = Minv[:7, :7]  # rows/cols of the arm (the full inverse restricted to the arm DOFs)
        Lam = np.linalg.inv(J @ Minv @ J.T + g.reg * np.eye(6))
        tau0 = g.K_n * (c.q_posture - q) - g.D_n * qd
        N_T = np.eye(7) - J.T @ Lam @ J @ Minv
        tau = J.T @ Lam @ a + data.qfrc_bias[:7] + N_T @ tau0
        lo, hi, mg = c.q_lo, c.q_hi, g.limit_margin
        tau += g.limit_k * (np.maximum(mg - (q - lo), 0.0) - np.maximum(mg - (hi - q), 0.0))
        v_soft = c._v_soft
        tau -= 20.0 * np.sign(qd) * np.maximum(np.abs(qd) - v_soft, 0.0)
        return np.clip(tau, -JOINT_TORQUE_LIMIT, JOINT_TORQUE_LIMIT)


def _drive(arm, ref, commands):
    d, m = arm.data, arm.model
    worst = 0.0
    for x_d, v_d, f_c in commands:
        mujoco.mj_step1(m, d)
        expected = ref.torques(d, x_d, v_d, f_c)
        got = arm.controller.compute(d, x_d, v_d, f_c)
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(d.ctrl[:7], got)
        worst = max(worst, float(np.max(np.abs(got - expected))))
        mujoco.mj_step2(m, d)
    return worst


def test_fast_osc_equals_reference_along_a_varied_trajectory():
    arm = SimArm(seed=3)
    ref = ReferenceOSC(arm.controller)
    x0 = arm.x
    cmds = []
    for i in range(600):  # circle with guidance force, then a far step (speed cap)
        ph = 2 * math.pi * i / 600
        cmds.append((x0 + 0.04 * np.array([math.cos(ph) - 1, math.sin(ph)]),
                     0.04 * 2 * math.pi / 0.6 * np.array([-math.sin(ph), math.cos(ph)]),
                     np.array([3.0 * math.cos(3 * ph), -2.0])))
    cmds += [(x0 + np.array([0.0, 0.25]), np.zeros(2), np.zeros(2))] * 300
    assert _drive(arm, ref, cmds) < 1e-9


def test_fast_osc_equals_reference_at_joint_position_and_speed_limits():
    arm = SimArm(seed=None)
    d = arm.data
    c = arm.controller
    d.qpos[6] = c.q_hi[6] - 0.02  # inside the joint-limit margin: the spring acts
    d.qvel[5] = 2.55  # above 95 % of 2.61 rad/s: the speed damping acts
    mujoco.mj_forward(arm.model, d)
    ref = ReferenceOSC(c)
    x = d.site_xpos[c.site][:2].copy()
    q_lo_spring = []
    for _ in range(3):
        mujoco.mj_step1(arm.model, d)
        expected = ref.torques(d, x, np.zeros(2), np.zeros(2))
        got = c.compute(d, x, np.zeros(2), np.zeros(2))
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
        q_lo_spring.append(d.qpos[6])
        mujoco.mj_step2(arm.model, d)
    # and the limit terms really were active (the test would not notice them otherwise)
    assert c.q_hi[6] - q_lo_spring[0] < c.gains.limit_margin


def test_measured_state_is_the_step_start_tcp_state():
    arm = SimArm(seed=None)
    x0, v0 = arm.measured_state()
    np.testing.assert_array_equal(x0, arm.x)
    arm.tick(arm.x + [0.01, 0.0], np.zeros(2), np.zeros(2))
    before = arm.x
    arm.tick(arm.x + [0.01, 0.0], np.zeros(2), np.zeros(2))
    x, v = arm.measured_state()
    np.testing.assert_array_equal(x, before)
    assert x.shape == (2,) and v.shape == (2,) and x.dtype == np.float64


def test_kernel_refuses_arrays_of_the_wrong_dtype_or_layout_instead_of_recompiling():
    from iagf.sim import osc_kernel

    arm = SimArm(seed=None)
    c = arm.controller
    mujoco.mj_step1(arm.model, arm.data)
    x = arm.x
    c.compute(arm.data, x, np.zeros(2), np.zeros(2))
    good = list(c._args)
    tail = (float(x[0]), float(x[1]), 0.0, 0.0, 0.0, 0.0, c.z_d, True, True)
    before = arm.data.ctrl.copy()
    for k, bad in ((0, np.asfortranarray(c._work)), (1, arm.data.qpos[:14:2]), (7, c._P.astype(np.float32))):
        args = good.copy()
        args[k] = bad
        with pytest.raises(TypeError):
            osc_kernel.osc_torques(*args, *tail)
    np.testing.assert_array_equal(arm.data.ctrl, before)  # nothing was written
    assert len(osc_kernel.osc_torques.signatures) == 1


def test_torques_are_bit_identical_between_two_runs_of_one_trajectory():
    runs = []
    for _ in range(2):
        arm = SimArm(seed=5)
        x0 = arm.x
        taus = []
        for i in range(200):
            arm.tick(x0 + [0.001 * i, 0.0], np.array([0.2, 0.0]), np.array([1.0, -0.5]))
            taus.append(arm.controller.tau.copy())
        runs.append(np.array(taus))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_kernels_compile_in_process_when_no_cache_location_is_writable():
    """A read-only install with no writable home: numba finds no cache locator. The torque and
    ACT kernels are then compiled in the process (with a warning) instead of the import failing."""
    import os
    import subprocess
    import sys

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    code = ("import logging, numba.core.caching as c\n"
            "logging.basicConfig()\n"
            "c.CacheImpl._locator_classes = []  # what a read-only tree and home leave\n"
            "from iagf.sim.arm import SimArm\n"
            "from iagf.policies.act import ACTPolicies\n"
            "import numpy as np\n"
            "arm = SimArm(seed=None); x = arm.x\n"
            "arm.tick(x, np.zeros(2), np.zeros(2))\n"
            "u = ACTPolicies.load().net(np.zeros((3, 8)))\n"
            "print('ticked', np.all(np.isfinite(arm.controller.tau)), np.all(np.isfinite(u)))\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True,
                       timeout=300, env=dict(os.environ, PYTHONPATH=root))
    assert r.returncode == 0, r.stderr
    assert "ticked True True" in r.stdout
    assert "no writable cache for osc_torques" in r.stderr
    assert "no writable cache for act_forward" in r.stderr


def _bad_commands(x):
    """(x_d, ẋ_d, f_c) each refused by one check, about the TCP at x (the last: |x_d − x|)."""
    x0, x1 = float(x[0]), float(x[1])
    return [((np.nan, x1), (0.0, 0.0), (0.0, 0.0)), ((x0, x1), (0.0, np.inf), (0.0, 0.0)),
            ((x0, x1), (0.0, 0.0), (-np.inf, 0.0)), ((0.05, 0.0), (0.0, 0.0), (0.0, 0.0)),
            ((0.9, 0.0), (0.0, 0.0), (0.0, 0.0)), ((x0, x1), (1.5, 1.5), (0.0, 0.0)),
            ((x0, x1), (0.0, 0.0), (90.0, 60.0)), ((x0 + 0.31, x1), (0.0, 0.0), (0.0, 0.0))]


@pytest.mark.parametrize("k", range(8))
def test_kernel_checks_refuse_what_the_python_checks_refuse_and_change_nothing(k):
    from iagf.errors import CommandRefused
    from iagf.sim.controller import check_offset, validate_command

    arm = SimArm(seed=2)
    for _ in range(5):
        arm.tick(arm.x + [0.002, 0.0], np.array([0.05, 0.0]), np.zeros(2))
    x = arm.x
    x_d, v, f = _bad_commands(x)[k]
    with pytest.raises(CommandRefused) as py:
        validate_command(x_d, v, f, arm.limits)
        check_offset(x_d, x, arm.limits)
    d, c = arm.data, arm.controller
    before = (d.qpos.copy(), d.qvel.copy(), d.time, d.ctrl.copy(), c._work.copy(), c.measured_state())
    with pytest.raises(CommandRefused) as fast:
        arm._tick_xy(*x_d, *v, *f)
    assert str(fast.value) == str(py.value)
    np.testing.assert_array_equal(d.qpos, before[0])
    np.testing.assert_array_equal(d.qvel, before[1])
    assert d.time == before[2]
    np.testing.assert_array_equal(d.ctrl, before[3])
    np.testing.assert_array_equal(c._work[6:12], before[4][6:12])  # the Jacobian history
    np.testing.assert_array_equal(np.array(c.measured_state()), np.array(before[5]))


def test_checked_and_unchecked_ticks_give_identical_torques():
    """The kernel's checks only refuse: an accepted command steps exactly as an unchecked one."""
    runs = []
    for check in (True, False):
        arm = SimArm(seed=5)
        x0 = arm.x
        taus = []
        for i in range(100):
            arm._step(float(x0[0]) + 0.001 * i, float(x0[1]), 0.2, 0.0, 1.0, -0.5, check=check)
            taus.append(arm.controller.tau)
        runs.append(np.array(taus))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_manipulability_from_mujoco_equals_pinocchio():
    """SimArm.manipulability (MuJoCo's TCP site Jacobian, after the tick's kinematics) is the
    6-D m(q) of PandaKinematics (pinocchio) to 1e-12, at the start, while moving and at postures
    far from the start (toward the base column and the edge of reach, where m is small)."""
    arm = SimArm(seed=3)
    qs, got = [], []
    x0 = arm.x
    for i in range(300):
        arm._tick_xy(float(x0[0]) + 1e-3 * i * 0.1, float(x0[1]), 0.1, 0.0, 0.0, 0.0)
        if i % 50 == 0:
            qs.append(arm.q)
            got.append(arm.manipulability())
    rng = np.random.default_rng(0)
    for _ in range(40):
        arm.data.qpos[:7] = arm.q_start + rng.normal(0.0, 0.6, 7)
        arm.data.qvel[:] = 0.0
        arm._synced = False  # the posture was set by hand: kinematics not yet computed
        qs.append(arm.q)
        got.append(arm.manipulability())
    expected = [arm.kinematics.manipulability(q) for q in qs]
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
    assert min(expected) < 0.03 < max(expected)  # small and large m both covered


def test_yoshikawa_is_sqrt_det_j_jt_and_zero_when_rank_deficient():
    from iagf.sim.arm import yoshikawa

    rng = np.random.default_rng(5)
    for _ in range(50):
        jac = np.ascontiguousarray(rng.normal(0.0, 0.5, (6, 9)))  # columns 7, 8: the fingers, ignored
        J = jac[:, :7]
        assert abs(yoshikawa(jac) - math.sqrt(np.linalg.det(J @ J.T))) <= 1e-12 * max(1.0, yoshikawa(jac))
    jac[5, :] = jac[4, :]  # two equal rows: rank 5, det(J Jᵀ) = 0
    assert yoshikawa(jac) <= 1e-6
    jac[:, :] = 0.0
    assert yoshikawa(jac) == 0.0


def test_decision_read_is_the_arm_state_read_piece_by_piece():
    """SimArm.decision_read gives, in one compiled call, the floats of x, manipulability(),
    _velocity_of_jacobian(), z and item_plane(), bit for bit, on a moving arm, fresh arrays
    each time, and again after a reset (a new MjData); unknown items are refused by name.
    ẋ = J q̇ is scipy's BLAS product there and numpy's in _velocity_of_jacobian: bit for bit
    where the two give the same bits for that 2×7 product (this machine), else to rounding."""
    import numba

    from iagf.errors import IAGFError
    from iagf.scenarios import GOALS

    dot = numba.njit(lambda j, q: np.dot(np.ascontiguousarray(j[:2, :7]), np.ascontiguousarray(q[:7])))
    rng = np.random.default_rng(2)
    probes = [(rng.normal(size=(6, 27)), rng.normal(size=27)) for _ in range(200)]
    exact = all(dot(j, q).tobytes() == (j[:2, :7] @ q[:7]).tobytes() for j, q in probes)

    arm = SimArm(seed=3)
    x0 = arm.x
    for i in range(3):
        for k in range(40):
            arm._tick_xy(float(x0[0]) + 0.0005 * k, float(x0[1]) - 0.0003 * k, 0.05, -0.03, 0.0, 0.0)
        x, m, v, z, items = arm.decision_read(GOALS)
        assert x.tobytes() == arm.x.tobytes() and z == arm.z
        assert m == arm.manipulability()
        if exact:
            assert v.tobytes() == arm._velocity_of_jacobian().tobytes()
        else:
            np.testing.assert_allclose(v, arm._velocity_of_jacobian(), rtol=1e-13, atol=1e-15)
        assert np.any(v != 0)
        assert items.tobytes() == np.ascontiguousarray(arm.item_plane(GOALS)).tobytes()
        x[0] = items[0, 0] = np.nan  # the caller's own arrays
        assert np.isfinite(arm.decision_read(GOALS)[0]).all()
        if i == 1:
            arm.reset(4)
    with pytest.raises(IAGFError, match="no item named 'Z'"):
        arm.decision_read(("A", "Z"))


def test_a_cached_kernel_is_compiled_afresh_when_a_kernel_it_calls_changes(tmp_path):
    """numba keys its cache on a function's own file only: a kernel calling a compiled function
    of another file would keep running the old callee from the cache after an edit of that
    file. Under :func:`iagf.jit.compiled` the key holds the package's kernel sources: a
    package of two kernel files, run, then its callee edited, runs the new callee; unedited, the
    next process loads the cache (no compilation)."""
    import os
    import subprocess
    import sys

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    pkg = tmp_path / "kpkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "callee.py").write_text("from iagf.jit import compiled\n\n\n"
                                   "@compiled()\ndef step(x):\n    return x + 1.0\n")
    (pkg / "caller.py").write_text("from iagf.jit import compiled\nfrom kpkg.callee import step\n\n\n"
                                   "@compiled()\ndef twice(x):\n    return 2.0 * step(x)\n")
    code = ("from kpkg.caller import twice\n"
            "print('value', twice(1.0), 'misses', sum(twice.stats.cache_misses.values()),\n"
            "      'hits', sum(twice.stats.cache_hits.values()))\n")

    def run() -> str:
        r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True,
                           timeout=300, env=dict(os.environ, PYTHONPATH=f"{tmp_path}{os.pathsep}{root}"))
        assert r.returncode == 0, r.stderr
        return r.stdout.strip()

    assert run() == "value 4.0 misses 1 hits 0"  # compiled, and cached
    assert run() == "value 4.0 misses 0 hits 1"  # loaded from the cache
    (pkg / "callee.py").write_text((pkg / "callee.py").read_text().replace("x + 1.0", "x + 2.0"))
    assert run() == "value 6.0 misses 1 hits 0"  # caller.py unchanged: compiled afresh all the same


def test_the_kernel_fingerprint_reads_the_kernel_files_of_a_package_and_only_them(tmp_path):
    """:func:`iagf.jit.kernel_sources_fingerprint` changes with an edit of a file that defines a
    compiled kernel, not with one of a file that does not; a module outside a package is
    fingerprinted alone; iagf's kernels are fingerprinted over the iagf package."""
    from pathlib import Path

    from iagf import jit
    from iagf.decision_kernel import act_decide

    fp = jit.kernel_sources_fingerprint.__wrapped__  # uncached: the files change below
    (tmp_path / "sub").mkdir()
    kernel, plain = tmp_path / "sub" / "k.py", tmp_path / "plain.py"
    kernel.write_text("@compiled()\ndef f(x):\n    return x\n")
    plain.write_text("def g(x):\n    return x\n")
    before = fp(tmp_path)
    plain.write_text("def g(x):\n    return 2 * x\n")
    assert fp(tmp_path) == before
    kernel.write_text("@compiled()\ndef f(x):\n    return 2 * x\n")
    assert fp(tmp_path) != before
    alone = tmp_path / "alone.py"
    alone.write_text("@compiled()\ndef h(x):\n    return x\n")
    one = fp(alone)
    kernel.write_text("@compiled()\ndef f(x):\n    return 3 * x\n")  # another file: no effect
    assert fp(alone) == one
    assert jit._kernel_sources(act_decide.py_func) == Path(jit.__file__).parent
