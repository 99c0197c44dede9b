"""Pinocchio kinematics of the Panda TCP against MuJoCo and finite differences."""

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from iagf.errors import IAGFError
from iagf.robot.kinematics import Q_READY, PandaKinematics
from iagf.robot.model import panda_description_dir, panda_urdf_path
from iagf.sim.scene import build_model


@pytest.fixture(scope="module")
def kin():
    return PandaKinematics()


def _random_q(kin, rng, n):
    lo, hi = kin.q_lower, kin.q_upper
    return [rng.uniform(lo + 0.05, hi - 0.05) for _ in range(n)]


def test_description_found_from_installed_package():
    d = panda_description_dir()
    assert "site-packages" in str(d) and d.name == "panda_description"
    assert panda_urdf_path().is_file()
    assert (d / "meshes" / "collision" / "link3.stl").is_file()


def test_fk_matches_mujoco_tcp_site_on_100_random_configurations(kin):
    model = build_model()
    data = mujoco.MjData(model)
    site = model.site("tcp").id
    rng = np.random.default_rng(1)
    for q in _random_q(kin, rng, 100):
        data.qpos[:7] = q
        mujoco.mj_kinematics(model, data)
        pose = kin.fk(q)
        assert np.linalg.norm(pose.p - data.site_xpos[site]) < 1e-6
        assert np.abs(pose.R - data.site_xmat[site].reshape(3, 3)).max() < 1e-6


def test_jacobian_matches_finite_differences(kin):
    rng = np.random.default_rng(2)
    h = 1e-6
    for q in _random_q(kin, rng, 10):
        J = kin.jacobian(q)
        assert J.shape == (6, 7)
        P0 = kin.fk(q)
        for i in range(7):
            dq = np.zeros(7)
            dq[i] = h
            a, b = kin.fk(q + dq), kin.fk(q - dq)
            np.testing.assert_allclose((a.p - b.p) / (2 * h), J[:3, i], atol=1e-6)
            w = pin.log3(a.R @ b.R.T) / (2 * h)
            np.testing.assert_allclose(w, J[3:, i], atol=1e-6)
        del P0


def test_manipulability_is_yoshikawa_and_nearly_vanishes_with_the_arm_stretched(kin):
    J = kin.jacobian(Q_READY)
    assert kin.manipulability(Q_READY) == pytest.approx(np.sqrt(np.linalg.det(J @ J.T)))
    assert 0.07 < kin.manipulability(Q_READY) < 0.09
    q = Q_READY.copy()
    q[1], q[3] = 0.0, -0.0698  # shoulder upright (joints 1, 3 collinear), elbow at its straight limit
    assert kin.manipulability(q) < 0.005


def test_manipulability_gradients_match_finite_differences(kin):
    rng = np.random.default_rng(3)
    h = 1e-6
    for q in _random_q(kin, rng, 10):
        g_q = kin.manipulability_joint_gradient(q)
        fd = np.array([(kin.manipulability(q + h * e) - kin.manipulability(q - h * e)) / (2 * h) for e in np.eye(7)])
        np.testing.assert_allclose(g_q, fd, atol=1e-7)
        g_x = kin.manipulability_gradient(q)
        Jp_pinv = np.linalg.pinv(kin.jacobian(q)[:3])
        for k in range(3):
            dq = Jp_pinv @ (h * np.eye(3)[k])  # minimum-norm joint motion for δx = h e_k
            fd_x = (kin.manipulability(q + dq) - kin.manipulability(q - dq)) / (2 * h)
            assert g_x[k] == pytest.approx(fd_x, abs=1e-6)


def test_bad_joint_vectors_are_refused(kin):
    with pytest.raises(IAGFError, match="shape"):
        kin.fk(np.zeros(6))
    with pytest.raises(IAGFError, match="finite"):
        kin.manipulability(np.full(7, np.nan))
    with pytest.raises(IAGFError, match="not reachable"):
        kin.inverse_kinematics([2.0, 0.0, 0.2])


def test_instances_share_the_model_and_keep_their_own_data():
    from iagf.robot.kinematics import Q_READY

    a, b = PandaKinematics(), PandaKinematics()
    assert a.model is b.model and a.data is not b.data
    q2 = Q_READY + 0.3
    pa = a.fk(Q_READY).p
    b.fk(q2)  # b's computation does not touch a's results
    np.testing.assert_array_equal(a.data.oMf[a.frame_id].translation, pa)
    assert not np.allclose(b.fk(q2).p, pa)
