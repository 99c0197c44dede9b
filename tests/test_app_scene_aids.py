"""The view aids on a real viser server and a real trial: drop line and footprint under the TCP,
the graspable item highlighted by the grasp's own capture criterion, markers and labels at the
items' current MuJoCo poses, camera presets, the top-down inset — in free play and in study mode."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from app.view.aids import CAMERA_PRESETS, INSET_PX, apply_camera
from app.session.input import LeasedCommand
from app.view.flags import OverlayFlags
from app.view.scene import SceneView
from app.study.view import ParticipantScene
from app.session.trial_engine import TrialEngine
from iagf.sim.grasp import CAPTURE_RADIUS, item_under_gripper

from tests.test_app_scene_pose import viser_client  # noqa: F401  (fixture: real server + client)

LEASE = LeasedCommand(u=(0.0, 0.0), grasp=False, live=True, reason="live", seq=0, t_client=0.0,
                      expired_at=None)


def snap(engine):
    return engine.observe(method=engine.method, lease=LEASE)


def drive(engine, target, *, tol=0.003, max_s=8.0):
    """Steer the free-play trial (NA: the command is the motion) until the TCP is at ``target``."""
    for _ in range(int(max_s * 1000)):
        e = np.asarray(target) - engine.arm.x
        d = float(np.linalg.norm(e))
        if d < tol and np.linalg.norm(engine.arm.x_dot) < 0.01:
            break
        engine.command(e / d * min(0.15, 3 * d) if d > 1e-9 else np.zeros(2), False)
        engine.tick()
    engine.command(np.zeros(2), False)
    for _ in range(200):
        engine.tick()


@pytest.mark.parametrize("view", [SceneView, ParticipantScene], ids=["free-play", "study"])
def test_footprint_and_highlight_follow_the_tcp(viser_client, view):  # noqa: F811
    client, _ = viser_client
    engine = TrialEngine("NA", policy="analytic", seed=0)
    s = snap(engine)
    scene = view(client, model=engine.model) if view is ParticipantScene else \
        view(client, model=engine.model, flags=OverlayFlags())
    scene.build(s)
    aids = scene.describe()["aids"]
    np.testing.assert_allclose(aids["footprint_xy"], s.x, atol=1e-9)
    assert aids["drop_z"] == pytest.approx(s.z - 0.002, abs=1e-6)
    assert aids["graspable"] is None and not aids["highlight"]

    a = engine.trial.arm.item_positions()["A"][:2]
    drive(engine, a + [0.01, -0.008])  # within the capture radius
    s = snap(engine)
    scene.update(s)
    aids = scene.describe()["aids"]
    np.testing.assert_allclose(aids["footprint_xy"], s.x, atol=1e-9)
    assert item_under_gripper(s.x, {"A": a}) == "A"
    assert aids["graspable"] == "A" and aids["highlight"]
    # the ring drawn around A is the item's size + 8 mm (a few cm), not the unit ring it is built from
    assert 0.01 < aids["highlight_radius"] < 0.05, aids["highlight_radius"]

    drive(engine, a + [0.0, -(CAPTURE_RADIUS + 0.01)])  # just outside it
    s = snap(engine)
    scene.update(s)
    aids = scene.describe()["aids"]
    assert aids["graspable"] is None and not aids["highlight"]
    assert engine.arm.warnings == 0


def test_markers_and_labels_follow_a_pushed_item(viser_client):  # noqa: F811
    client, _ = viser_client
    engine = TrialEngine("IAGF-SA", policy="analytic", seed=0)
    scene = SceneView(client, model=engine.model, flags=OverlayFlags())
    scene.build(snap(engine))
    m, d = engine.arm.model, engine.arm.data
    adr = m.jnt_qposadr[m.joint("item_B_free").id]
    d.qpos[adr:adr + 2] += (0.05, -0.04)  # the item is pushed 6.4 cm
    mujoco.mj_forward(m, d)
    s = snap(engine)
    scene.update(s)
    now = engine.arm.item_positions()["B"][:2]
    i = s.goals.index("B")
    np.testing.assert_allclose(scene.describe()["goal_xy"][i], now, atol=1e-9)
    np.testing.assert_allclose(scene._labels[i].position[:2], now, atol=1e-9)


def test_camera_presets_and_the_inset(viser_client):  # noqa: F811
    client, _ = viser_client
    engine = TrialEngine("SA", policy="analytic", seed=0)
    scene = SceneView(client, model=engine.model, flags=OverlayFlags())
    scene.build(snap(engine))
    assert set(CAMERA_PRESETS) == {"Operator (behind the base)", "Top-down", "Side"}
    apply_camera(client, "Top-down")
    np.testing.assert_allclose(client.camera.position, CAMERA_PRESETS["Top-down"].position)
    with pytest.raises(ValueError, match="valid"):
        apply_camera(client, "fisheye")
    aids = scene.aids
    assert aids.inset.image.shape == (INSET_PX, INSET_PX, 3)
    before = aids.inset.image.copy()
    drive(engine, engine.arm.x + [0.05, 0.0], max_s=3.0)
    for _ in range(8):
        scene.update(snap(engine))
    assert not np.array_equal(before, aids.inset.image)  # redrawn as the desk moved under the TCP
