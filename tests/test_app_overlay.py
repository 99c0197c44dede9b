"""The field overlay on a real viser server over a real trial: the paper's d(φ) curve drawn flat
on the desk under the gripper at FIELD_SCALE_M metres per unit of d; kept (its standing shape)
with the stick released; greyed, thinner and labelled "not applied" in SA and NA (but alike in
every method where the method must not show); SinGF drawn near the singularity of the
"singular" layout; a method switch renames the header and empties the plots (a real session)."""

from __future__ import annotations

import functools
import time

import numpy as np
import pytest

from app.session.input import LeasedCommand
from app.view.field_geometry import outline_points, segments
from app.view.flags import OverlayFlags
from app.view.scene import SceneView
from app.view.session_view import SessionView
from app.view.style import FIELD_SCALE_M, FIELD_STYLE, NOT_APPLIED_THICKNESS, OVERLAY_Z, mode_color
from app.session.session import Session
from app.session.settings import SessionSettings
from app.study.view import ParticipantScene
from app.session.trial_engine import TrialEngine
from iagf.field import FieldMode, intent_d2

from tests.conftest import scaled
from tests.test_app_scene_pose import viser_client  # noqa: F401  (fixture: real server + client)

LEASE = LeasedCommand(u=(0.0, 0.0), grasp=False, live=True, reason="live", seq=0, t_client=0.0,
                      expired_at=None)


def snap(engine):
    return engine.observe(method=engine.method, lease=LEASE)


def run(engine, v, seconds):
    for _ in range(int(seconds * 1000)):
        engine.command(np.asarray(v, dtype=float), False)
        engine.tick()


def toward_b(method: str, seconds: float = 0.6) -> TrialEngine:
    engine = TrialEngine(method, policy="analytic", seed=0)
    b = engine.trial.goal_positions["B"]
    d = b - engine.arm.x
    run(engine, 0.08 * d / np.linalg.norm(d), seconds)
    return engine


def radii(points: np.ndarray) -> np.ndarray:
    """Planar distance [m] of each segment's start from the overlay frame's origin."""
    return np.hypot(points[:, 0, 0], points[:, 0, 1])


def test_the_overlay_is_the_fields_curve_on_the_desk_at_the_stated_scale(viser_client):  # noqa: F811
    client, _ = viser_client
    engine = toward_b("IAGF-SA")
    s = snap(engine)
    fused = s.fields["fused"]
    assert fused is not None and fused.d2 > 0.5  # an anisotropic field
    scene = SceneView(client, model=engine.model, flags=OverlayFlags())
    scene.build(s)
    d = scene.describe()
    np.testing.assert_allclose(d["overlay_xyz"], [s.x[0], s.x[1], OVERLAY_Z], atol=1e-9)
    line = scene.overlay.lines["fused"]
    np.testing.assert_allclose(line.points, segments(outline_points(fused), 1, 0), atol=1e-6)
    # the scale: the curve's longest and shortest radius are (d1 ± d2)·FIELD_SCALE_M
    r = radii(line.points)
    assert r.max() == pytest.approx((fused.d1 + fused.d2) * FIELD_SCALE_M, rel=2e-3)
    assert r.min() == pytest.approx((fused.d1 - fused.d2) * FIELD_SCALE_M, rel=2e-2, abs=1e-3)
    assert r.max() - r.min() > 0.1  # > 10 cm between the near and the far side: readable
    # longest along v_r (active) or against it (passive)
    tip = line.points[int(np.argmax(r)), 0, :2] / r.max()
    sign = 1.0 if fused.mode is FieldMode.ACTIVE else -1.0
    assert float(tip @ fused.v_r) * sign > 0.99
    o = d["overlay"]["fused"]
    assert o["visible"] and o["color"] == list(mode_color(fused.mode))
    assert o["thickness"] == pytest.approx(FIELD_STYLE["fused"][0])
    assert d["note"] == {"text": "", "visible": False}  # IAGF-SA: the field acts
    assert d["arrows"] == {"v_h": True, "v_r": True}
    # the dashes and dots: IntGF dashed (4 on, 3 off), SinGF dotted (1 on, 2 off)
    n = len(line.points)
    assert d["overlay"]["IntGF"]["segments"] == sum(1 for i in range(n) if i % 7 < 4)


def test_the_field_stays_drawn_when_the_stick_is_released(viser_client):  # noqa: F811
    client, _ = viser_client
    engine = toward_b("IAGF-SA")
    scene = SceneView(client, model=engine.model, flags=OverlayFlags())
    scene.build(snap(engine))
    run(engine, (0.0, 0.0), 0.3)
    s = snap(engine)
    assert s.fields["fused"] is None and s.fields["IntGF"] is None  # no force: no d_h
    standing = s.standing["fused"]
    assert standing is not None and standing.source.endswith("-standing")
    out = engine.trial.decision_output
    assert standing.d2 == pytest.approx(intent_d2(out.C, C_th=engine.config.C_th,
                                                  d1=engine.config.d1))
    np.testing.assert_allclose(standing.v_r, out.v_r_I, atol=1e-12)
    assert float(np.hypot(*s.f_c)) == 0.0
    scene.update(s)
    d = scene.describe()
    assert d["overlay"]["fused"]["visible"] and d["overlay"]["IntGF"]["visible"]
    np.testing.assert_allclose(scene.overlay.lines["fused"].points,
                               segments(outline_points(standing), 1, 0), atol=1e-6)
    assert d["arrows"] == {"v_h": False, "v_r": True}  # the robot's direction, no human one


@pytest.mark.parametrize("method", ["SA", "NA"])
def test_sa_and_na_draw_what_would_act_greyed_and_labelled(viser_client, method):  # noqa: F811
    client, _ = viser_client
    engine = toward_b(method)
    s = snap(engine)
    fused = s.overlay_fields["fused"]
    assert fused is not None and float(np.hypot(*s.f_c)) == 0.0
    scene = SceneView(client, model=engine.model, flags=OverlayFlags())
    scene.build(s)
    d = scene.describe()
    o = d["overlay"]["fused"]
    assert o["visible"]
    assert o["color"] == list(mode_color(fused.mode, applied=False))
    assert o["color"] != list(mode_color(fused.mode))
    assert o["thickness"] == pytest.approx(FIELD_STYLE["fused"][0] * NOT_APPLIED_THICKNESS)
    assert d["note"]["visible"] and f"not applied in {method}" in d["note"]["text"]
    # where the method must not show (a study spectator with it hidden): drawn as in IAGF-SA
    hidden = SceneView(client, model=engine.model, flags=OverlayFlags(), method_visible=False)
    hidden.build(s)
    h = hidden.describe()
    assert h["overlay"]["fused"]["color"] == list(mode_color(fused.mode))
    assert h["overlay"]["fused"]["thickness"] == pytest.approx(FIELD_STYLE["fused"][0])
    assert h["note"] == {"text": "", "visible": False}


def test_the_participants_scene_has_no_overlay_and_no_note(viser_client):  # noqa: F811
    client, _ = viser_client
    engine = toward_b("SA")
    scene = ParticipantScene(client, model=engine.model)
    scene.build(snap(engine))
    run(engine, (0.0, 0.0), 0.2)
    scene.update(snap(engine))
    d = scene.describe()
    assert not any(o["visible"] for o in d["overlay"].values())
    assert d["note"] == {"text": "", "visible": False}
    assert not scene.overlay.reference.visible


def test_singgf_is_drawn_near_the_singularity_of_the_singular_layout(viser_client):  # noqa: F811
    client, _ = viser_client
    engine = TrialEngine("IAGF-SA", policy="analytic", seed=0, layout="singular")
    scene = SceneView(client, model=engine.model, flags=OverlayFlags())
    scene.build(snap(engine))
    c = engine.trial.goal_positions["C"] + [-0.03, 0.0]  # by the base column, m < m_th
    for _ in range(8000):
        e = c - engine.arm.x
        if np.linalg.norm(e) < 0.01 or engine.arm.manipulability() < 0.8 * engine.config.m_th:
            break
        engine.command(0.1 * e / np.linalg.norm(e), False)
        engine.tick()
    s = snap(engine)
    assert s.m <= engine.config.m_th
    assert s.fields["SinGF"] is not None  # pushing: the acting SinGF
    scene.update(s)
    d = scene.describe()
    assert d["overlay"]["SinGF"]["visible"]
    np.testing.assert_allclose(scene.overlay.lines["SinGF"].points,
                               segments(outline_points(s.fields["SinGF"]), 1, 2), atol=1e-6)
    assert d["overlay"]["SinGF"]["color"] == list(mode_color(s.fields["SinGF"].mode))
    run(engine, (0.0, 0.0), 0.3)  # released: SinGF's standing shape, from ∇m
    s = snap(engine)
    assert s.fields["SinGF"] is None and s.standing["SinGF"] is not None
    scene.update(s)
    assert scene.describe()["overlay"]["SinGF"]["visible"]


def _wait(cond, timeout=60.0, what="condition"):
    deadline = time.monotonic() + scaled(timeout)
    while time.monotonic() < deadline:
        v = cond()
        if v:
            return v
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def test_a_method_switch_renames_the_header_and_empties_the_plots(viser_client):  # noqa: F811
    client, _ = viser_client
    session = Session(tab="overlay-test-tab", client=client,
                      make_engine=functools.partial(TrialEngine, policy="analytic"),
                      make_view=SessionView, settings=SessionSettings(isolation="thread"),
                      method="IAGF-SA")
    session.start()
    try:
        def panel():
            v = session.view
            return v.describe().get("panel") if v is not None and v.describe()["built"] else None

        _wait(lambda: (p := panel()) and len(p["plot_t"]) >= 8 and p["plot_t"][-1] > 1.0,
              what="the first trial's plots")
        assert "method **IAGF-SA**" in panel()["header"]
        t_before = panel()["plot_t"][-1]
        session.request_method("SA")
        p = _wait(lambda: (p := panel()) and "method **SA**" in p["header"] and p, what="header")
        _wait(lambda: session.snapshot().method == "SA" and panel()["plot_points"] >= 3,
              what="the new trial's plots")
        t = panel()["plot_t"]
        assert all(b > a for a, b in zip(t, t[1:])), t  # no line runs back in time
        assert t[0] < t_before and t[-1] <= session.snapshot().t + 1e-9
        assert t[0] < 1.0  # from the new trial's start
        assert session.view._panel.method.value == "SA"  # the menu follows a switch by the API
    finally:
        session.close("test over")


def test_the_outcome_banner_shows_what_the_simulation_decided(viser_client):  # noqa: F811
    from app.view.panel import ResearcherPanel
    from tests.test_outcome import grasp

    client, _ = viser_client
    session = Session(tab="banner-test-tab", client=client,
                      make_engine=functools.partial(TrialEngine, policy="analytic"),
                      make_view=None, settings=SessionSettings(isolation="thread"), method="NA")
    session.start()
    try:
        engine = TrialEngine("NA", policy="analytic", seed=0)
        panel = ResearcherPanel(client, session, OverlayFlags())
        panel.build(snap(engine))
        panel.update_outcome(snap(engine))
        assert panel.banner.content == "" and panel._scene_banner is None
        grasp(engine)  # on the empty desk at the start pose
        s = snap(engine)
        panel.update_outcome(s)
        assert "Missed — nothing between the fingers" in panel.banner.content
        assert panel._scene_banner.text == "Missed — nothing between the fingers"
        m, d = engine.arm.model, engine.arm.data
        d.qvel[m.jnt_dofadr[m.joint("item_C_free").id] + 3] = 12.0  # the marker falls over
        run(engine, (0.0, 0.0), 1.5)
        panel.update_outcome(snap(engine))
        assert "Item C knocked over — Restart" in panel.banner.content
        assert panel._scene_banner.text == "Item C knocked over — Restart"
        assert panel._scene_banner.visible
        fresh = TrialEngine("NA", policy="analytic", seed=0)  # what Restart builds
        panel.update_outcome(snap(fresh))
        assert panel.banner.content == "" and not panel._scene_banner.visible
    finally:
        session.close("test over")
