"""The 3-D field mode's overlay (issue #19) on a real viser server over a real 3-D trial: the fused
field's radial surface d(u)·u about the TCP is iagf.field.field_outline in 3-D scaled by
FIELD_SCALE_M (vertex = TCP + scale·outline point, over one fixed closed triangulation), in the
mode's colour, greyed where it is not applied; the v_h / v_r arrows are 3-D (v_h's tip on the
surface); the shelf of the 3-D layout is drawn; the planar curves come back in 2-D; and a
session's "3-D field" toggle switches a served session's view."""

from __future__ import annotations

import time
from collections import Counter

import numpy as np
import pytest

from app.session.input import LeasedCommand
from app.view.field_geometry import sphere_directions, sphere_faces
from app.view.flags import OverlayFlags
from app.view.scene import SceneView
from app.view.session_view import SessionView
from app.view.style import (FIELD_SCALE_M, NOT_APPLIED_OPACITY, SURFACE_OPACITY, SURFACE_POINTS,
                            mode_color)
from app.session.trial_engine import LAYOUT_3D, FreePlayEngines, TrialEngine
from iagf.field import FieldMode, field_outline
from tests.conftest import scaled
from tests.test_app_scene_pose import viser_client  # noqa: F401  (fixture: real server + client)

LEASE = LeasedCommand(u=(0.0, 0.0, 0.0), grasp=False, live=True, reason="live", seq=0,
                      t_client=0.0, expired_at=None)


def snap(engine):
    return engine.observe(method=engine.method, lease=LEASE)


def run(engine, v, seconds):
    for _ in range(int(seconds * 1000)):
        engine.command(np.asarray(v, dtype=float), False)
        engine.tick()


def toward(method: str, goal: str = "B", seconds: float = 0.6, layout: str = LAYOUT_3D):
    """A 3-D free-play engine pushed toward ``goal``'s pre-grasp point (with a z component)."""
    engine = TrialEngine(method, policy="analytic", seed=0, layout=layout, dims=3)
    d = engine.trial.goal_positions[goal] - engine.arm.position
    assert abs(d[2]) > 0.01  # the push has a vertical part
    run(engine, 0.08 * d / np.linalg.norm(d), seconds)
    return engine


def test_the_lattice_triangulation_is_one_closed_outward_surface():
    for n in sorted(set(SURFACE_POINTS.values())):
        u = sphere_directions(n)
        np.testing.assert_allclose(u, field_outline((0.0, 0.0, 1.0), d1=1.0, d2=0.0,
                                                    mode=FieldMode.ACTIVE, n=n))
        f = sphere_faces(n).astype(int)
        assert set(np.unique(f)) == set(range(n))  # every direction is a vertex
        edges = Counter(tuple(sorted(e)) for t in f for e in ((t[0], t[1]), (t[1], t[2]),
                                                               (t[2], t[0])))
        assert set(edges.values()) == {2}  # closed: each edge between two triangles
        assert n - len(edges) + len(f) == 2  # Euler: a sphere
        a, b, c = u[f[:, 0]], u[f[:, 1]], u[f[:, 2]]
        assert np.all(np.einsum("ij,ij->i", np.cross(b - a, c - a), a + b + c) > 0)  # outward


def test_the_surface_is_field_outline_in_3d_about_the_tcp_at_the_stated_scale(viser_client):  # noqa: F811
    client, _ = viser_client
    engine = toward("IAGF-SA")
    s = snap(engine)
    assert s.dims == 3 and s.x.shape == (3,)
    fused = s.fields["fused"]
    assert fused is not None and fused.v_r.shape == (3,) and fused.d2 > 0.3
    scene = SceneView(client, model=engine.model, flags=OverlayFlags())
    scene.build(s)
    d = scene.describe()
    assert d["dims"] == 3
    np.testing.assert_allclose(d["overlay_xyz"], s.x, atol=1e-9)  # centred at the TCP itself
    n = SURFACE_POINTS["fused"]
    verts = scene.overlay.surface_vertices("fused")
    outline = fused.outline(n)  # a hybrid's parts fused pointwise
    if not fused.components:
        np.testing.assert_array_equal(outline, field_outline(fused.v_r, d1=fused.d1, d2=fused.d2,
                                                             mode=fused.mode, n=n))
    np.testing.assert_allclose(verts, s.x + FIELD_SCALE_M * outline, atol=2e-6)  # float32
    np.testing.assert_array_equal(scene.overlay.surfaces["fused"].faces, sphere_faces(n))
    r = np.linalg.norm(verts - s.x, axis=1)
    assert r.max() == pytest.approx((fused.d1 + fused.d2) * FIELD_SCALE_M, rel=0.02)
    far = (verts[int(np.argmax(r))] - s.x) / r.max()  # longest along v_r (active) or against it
    assert float(far @ fused.v_r) * (1.0 if fused.mode is FieldMode.ACTIVE else -1.0) > 0.97
    sf = d["surface"]["fused"]
    assert sf["visible"] and not sf["wireframe"] and sf["color"] == list(mode_color(fused.mode))
    assert sf["opacity"] == pytest.approx(SURFACE_OPACITY["fused"]) and sf["opacity"] < 1.0
    intent = s.fields["IntGF"]
    iv = scene.overlay.surface_vertices("IntGF")
    np.testing.assert_allclose(iv, s.x + FIELD_SCALE_M * intent.outline(SURFACE_POINTS["IntGF"]),
                               atol=2e-6)
    assert d["surface"]["IntGF"]["wireframe"] and d["surface"]["IntGF"]["visible"]
    # the planar curves are hidden; the arrows are 3-D, v_h's tip on the surface (length d_h)
    assert not any(o["visible"] for o in d["overlay"].values())
    assert d["arrows"] == {"v_h": True, "v_r": True}
    np.testing.assert_allclose(d["arrow_tips"]["v_h"], fused.d_h * FIELD_SCALE_M * fused.v_h,
                               atol=1e-6)
    np.testing.assert_allclose(d["arrow_tips"]["v_r"], fused.d1 * FIELD_SCALE_M * fused.v_r,
                               atol=1e-6)
    assert abs(d["arrow_tips"]["v_h"][2]) > 1e-3  # it points out of the desk plane
    assert any(name.startswith("/static/shelf_") for name in d["static"])  # the shelf is drawn
    # the field follows the TCP and the decision: vertices move with the next shape
    run(engine, 0.08 * fused.v_r, 0.3)
    s2 = snap(engine)
    scene.update(s2)
    f2 = s2.overlay_fields["fused"]
    np.testing.assert_allclose(scene.overlay.surface_vertices("fused"),
                               s2.x + FIELD_SCALE_M * f2.outline(n), atol=2e-6)


def test_sa_draws_the_surface_greyed_and_fainter_and_the_stick_released_keeps_it(viser_client):  # noqa: F811
    client, _ = viser_client
    engine = toward("SA")
    s = snap(engine)
    fused = s.overlay_fields["fused"]
    assert float(np.linalg.norm(s.f_c)) == 0.0
    scene = SceneView(client, model=engine.model, flags=OverlayFlags())
    scene.build(s)
    sf = scene.describe()["surface"]["fused"]
    assert sf["visible"] and sf["color"] == list(mode_color(fused.mode, applied=False))
    assert sf["opacity"] == pytest.approx(SURFACE_OPACITY["fused"] * NOT_APPLIED_OPACITY)
    assert scene.describe()["note"]["visible"]  # "would act — not applied in SA"
    run(engine, (0.0, 0.0, 0.0), 0.3)  # released: the standing shape, no v_h arrow
    s = snap(engine)
    assert s.fields["fused"] is None and s.standing["fused"] is not None
    scene.update(s)
    d = scene.describe()
    assert d["surface"]["fused"]["visible"] and d["arrows"] == {"v_h": False, "v_r": True}
    np.testing.assert_allclose(scene.overlay.surface_vertices("fused"), s.x + FIELD_SCALE_M
                               * s.standing["fused"].outline(SURFACE_POINTS["fused"]), atol=2e-6)
    # the toggles hide the surfaces as they hide the curves
    scene.flags.fused = False
    scene.update(s)
    assert not scene.describe()["surface"]["fused"]["visible"]


def test_a_planar_snapshot_brings_the_curves_back_and_hides_the_surfaces(viser_client):  # noqa: F811
    client, _ = viser_client
    engine = toward("IAGF-SA", goal="A", layout="default")
    scene = SceneView(client, model=engine.model, flags=OverlayFlags())
    scene.build(snap(engine))
    assert scene.describe()["surface"]["fused"]["visible"]
    flat = TrialEngine("IAGF-SA", policy="analytic", seed=0, dims=2)
    b = flat.trial.goal_positions["B"]
    run(flat, 0.08 * (b - flat.arm.x) / np.linalg.norm(b - flat.arm.x), 0.6)
    s = flat.observe(method="IAGF-SA", lease=LEASE)
    scene.update(s)
    d = scene.describe()
    assert d["dims"] == 2 and not any(v["visible"] for v in d["surface"].values())
    assert d["overlay"]["fused"]["visible"]
    assert d["overlay_xyz"][2] == pytest.approx(0.004)  # flat on the desk again
    assert d["arrow_tips"]["v_r"][2] == 0.0


def _wait(cond, timeout=90.0, what="condition"):
    deadline = time.monotonic() + scaled(timeout)
    while time.monotonic() < deadline:
        v = cond()
        if v:
            return v
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def test_the_panel_s_3d_toggle_switches_a_served_session_and_back(viser_client):  # noqa: F811
    from app.session.session import Session
    from app.session.settings import SessionSettings

    client, _ = viser_client
    session = Session(tab="overlay3d-test-tab", client=client,
                      make_engine=FreePlayEngines("default", 2, policy="analytic"),
                      make_view=SessionView, settings=SessionSettings(isolation="thread"),
                      method="SA")
    session.start()
    try:
        def view():
            v = session.view
            return v.describe() if v is not None and v.describe()["built"] else None

        _wait(view, what="the view built")
        panel = session.view._panel
        assert panel.dims_box is not None and panel.dims_box.value is False
        panel.dims_box.value = True  # what the page's checkbox does
        d = _wait(lambda: (d := view()) and d["dims"] == 3 and d, what="the 3-D view")
        assert session.snapshot().dims == 3 and session.method == "SA"
        assert "3-D field" in d["panel"]["header"] and "method **SA**" in d["panel"]["header"]
        assert panel.layout.value == "default"  # it supports 3-D: kept
        panel.layout.value = LAYOUT_3D
        _wait(lambda: (d := view()) and any(n.startswith("/static/shelf_") for n in d["static"]),
              what="the shelf drawn")
        panel.dims_box.value = False  # back to the planar protocol, on the layout it had
        d = _wait(lambda: (d := view()) and d["dims"] == 2 and d, what="the planar view")
        assert session.layout == "default" and panel.layout.value == "default"
        _wait(lambda: not any(n.startswith("/static/shelf_") for n in view()["static"]),
              what="the shelf gone")
        assert "3-D" not in view()["panel"]["header"]
    finally:
        session.close("test over")


def drive_to(engine, target, seconds, gain=2.0, top=0.1):
    """Steer the TCP toward ``target`` (3,) [m] with a saturated P law on the command."""
    for _ in range(int(seconds * 1000)):
        d = (np.asarray(target) - engine.arm.position) * gain
        n = float(np.linalg.norm(d))
        engine.command(d if n <= top else d * top / n, False)
        engine.tick()


def test_the_aids_stand_on_the_shelf_and_grasp_only_from_the_capture_band(viser_client):  # noqa: F811
    from app.view.aids import DESK_Z
    from iagf.sim.grasp import capture_band

    client, _ = viser_client
    engine = TrialEngine("NA", policy="analytic", seed=0, layout=LAYOUT_3D, dims=3)
    layout = engine.arm.layout
    shelf = layout.shelves[0]
    b = layout.item("B")
    assert b.base_z == pytest.approx(shelf.top_z)  # B stands on the shelf
    scene = SceneView(client, model=engine.model, flags=OverlayFlags())
    scene.build(snap(engine))
    goal = engine.trial.goal_positions["B"]
    drive_to(engine, goal + [0.0, 0.0, 0.08], 2.5)  # above B, out of its band
    s = snap(engine)
    scene.update(s)
    aids = scene.describe()["aids"]
    lo, hi = capture_band(b, float(engine.arm.item_positions()["B"][2]))
    assert s.x[2] > hi and aids["graspable"] is None and not aids["highlight"]
    assert "over **B**: lower the gripper" in scene.aids.status.content
    footprint_z = float(scene.aids.footprint.position[2])
    assert footprint_z == pytest.approx(shelf.top_z + DESK_Z)  # on the shelf's top, not the desk
    drive_to(engine, goal, 2.5)  # down to the pre-grasp point: in the band
    s = snap(engine)
    scene.update(s)
    aids = scene.describe()["aids"]
    assert lo <= s.x[2] <= hi and aids["graspable"] == "B" and aids["highlight"]
    assert float(scene.aids.highlight.position[2]) == pytest.approx(shelf.top_z + DESK_Z, abs=2e-3)
    assert aids["drop_z"] == pytest.approx(s.x[2] - footprint_z, abs=3e-3)
    # the goal marker lies on the shelf under B, its label above it
    i = s.goals.index("B")
    assert float(scene._markers[i].position[2]) == pytest.approx(shelf.top_z + 0.0015, abs=2e-3)
