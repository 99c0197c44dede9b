"""Free play's mode (issue #19): ``iagf-sa serve --dims 3``, ``ServerSettings.dims``, the engines'
``dims`` (v_h[:dims], a missing z padded with 0) and a session's switch between the planar
protocol and the 3-D field mode (the researcher panel's "3-D field" toggle): a new trial, the
method kept, the layout kept where it supports the mode, "shelf" where it does not, and back in
2-D the layout the session had."""

from __future__ import annotations

import dataclasses
import pickle

import numpy as np
import pytest

from app.cli.main import main
from app.session.messages import Restart, SwitchLayout
from app.session.trial_engine import (LAYOUT_2D, LAYOUT_3D, FreePlayEngines, TrialEngine, free_play_engines,
                              layout_dims)
from iagf.errors import IAGFError
from iagf.sim.scene import LAYOUTS
from tests.test_app_scene_pose import viser_client  # noqa: F401  (fixture: real server + client)


@pytest.fixture()
def planar_only(monkeypatch):
    """A layout that supports the planar protocol only (the default desk, dims (2,))."""
    monkeypatch.setitem(LAYOUTS, "flat", dataclasses.replace(LAYOUTS["default"], name="flat",
                                                            dims=(2,)))
    return "flat"


def _session(make_engine):
    from app.session.session import Session
    from app.session.settings import SessionSettings

    return Session(tab="d" * 22, client=None, make_engine=make_engine, make_view=None,
                   settings=SessionSettings(), method="SA", isolation="thread")


def test_the_3d_layout_exists_and_the_planar_ones_support_both_modes():
    assert layout_dims(LAYOUT_3D) == (3,)
    for name in ("default", "mirrored", "singular"):
        assert set(layout_dims(name)) == {2, 3}, name
    assert 2 in layout_dims(LAYOUT_2D)


def test_serve_dims_3_defaults_to_the_shelf_and_refuses_a_planar_only_layout(capsys, planar_only):
    assert free_play_engines(None, 3) == FreePlayEngines(LAYOUT_3D, 3)
    assert free_play_engines(None) == FreePlayEngines("default", 2)
    assert main(["serve", "--dims", "3", "--layout", planar_only, "--port", "1"]) == 2
    err = capsys.readouterr().err
    assert "--layout" in err and "'flat'" in err and "3-D" in err and LAYOUT_3D in err
    assert main(["serve", "--layout", LAYOUT_3D, "--port", "1"]) == 2  # the shelf in 2-D
    err = capsys.readouterr().err
    assert f"'{LAYOUT_3D}'" in err and "2-D" in err
    with pytest.raises(SystemExit):
        main(["serve", "--dims", "4"])
    assert "--dims" in capsys.readouterr().err
    with pytest.raises(IAGFError, match="dims must be 2"):
        FreePlayEngines("default", 4)
    with pytest.raises(IAGFError, match="dims must be 2"):
        FreePlayEngines("default", True)  # type: ignore[arg-type]


def test_server_settings_dims_and_engines_must_agree():
    from app.web.server import ServerSettings, create_app

    with pytest.raises(ValueError, match="dims"):
        ServerSettings(dims=1)
    with pytest.raises(ValueError, match="3-D engines"):
        create_app(ServerSettings(), make_engine=free_play_engines(None, 3))
    with pytest.raises(ValueError, match="2-D engines"):
        create_app(ServerSettings(dims=3), make_engine=free_play_engines("default"))
    create_app(ServerSettings(dims=3), make_engine=free_play_engines(None, 3), with_view=False)


def test_switching_mode_keeps_or_falls_back_and_returns_to_the_session_s_layout(planar_only):
    e = FreePlayEngines("singular", 2, policy="analytic")
    up = e.with_dims(3)
    assert (up.layout, up.dims, up.policy) == ("singular", 3, "analytic")  # supports 3-D: kept
    assert up.with_dims(2) == e
    flat = FreePlayEngines(planar_only, 2)
    up = flat.with_dims(3)
    assert (up.layout, up.dims) == (LAYOUT_3D, 3)  # planar-only: the shelf
    down = up.with_layout("default").with_dims(2)  # another 3-D layout chosen meanwhile
    assert (down.layout, down.dims) == (planar_only, 2)  # back: the layout the session had
    assert up.with_dims(2).layout == planar_only
    started_3d = free_play_engines(None, 3)  # serve --dims 3: nothing planar to go back to
    assert started_3d.with_dims(2) == FreePlayEngines(LAYOUT_2D, 2)
    with pytest.raises(IAGFError, match="does not support 2-D"):
        e.with_layout(LAYOUT_3D)
    with pytest.raises(IAGFError, match="does not support 3-D"):
        up.with_layout(planar_only)
    assert pickle.loads(pickle.dumps(up)) == up  # process-isolated loops rebuild it


def test_a_session_switches_mode_through_its_loop_message_and_study_sessions_cannot():
    from app.session.loop import ControlLoop
    from app.session.trial_engine import make_trial_engine

    base = FreePlayEngines("default", 2, policy="analytic")
    s = _session(base)
    assert s.dims == 2 and s.layout == "default"
    with pytest.raises(IAGFError, match="dims must be 2"):
        s.request_dims(5)
    s.request_dims(2)  # already: nothing to do
    assert s._inbox.empty()
    s.request_dims(3)
    msg = s._inbox.get_nowait()
    assert isinstance(msg, SwitchLayout) and msg.layout == base.with_dims(3)
    assert s.dims == 3 and s.layout == "default"
    s.request_layout(LAYOUT_3D)  # a 3-D layout in 3-D
    assert s._inbox.get_nowait().layout == LAYOUT_3D and s.layout == LAYOUT_3D
    s.request_dims(2)
    arg = s._inbox.get_nowait().layout
    assert arg == FreePlayEngines("default", 2, policy="analytic") and s.layout == "default"
    with pytest.raises(IAGFError, match="does not support 2-D"):
        s.request_layout(LAYOUT_3D)
    assert s._inbox.empty()
    study_like = _session(make_trial_engine)
    with pytest.raises(IAGFError, match="fixed"):
        study_like.request_dims(3)
    assert study_like.dims is None
    # the loop: the message's factory replaces its own; the method is kept
    loop = ControlLoop(base, "SA", physics_hz=1000.0, publish_hz=40.0, lease_s=0.15, max_speed=0.25)
    assert loop.engine.dims == 2
    loop.handle(SwitchLayout(base.with_dims(3), 0.0))
    assert loop.engine.dims == 3 and loop.engine.trial.spec.dims == 3
    assert loop.engine.trial.spec.method.value == "SA" and loop.engine.layout == "default"
    loop.handle(Restart(0.0))
    assert loop.engine.dims == 3


def test_engines_take_v_h_to_their_dims():
    flat = TrialEngine("NA", policy="analytic", dims=2)
    flat.command(np.array([0.05, 0.0, 0.2]), False)  # a z in a planar session: ignored
    for _ in range(50):
        flat.tick()
    snap = flat.observe(method="NA", lease=_lease())
    assert snap.dims == 2 and snap.x.shape == (2,)
    np.testing.assert_allclose(snap.v_h, [0.05, 0.0])
    space = TrialEngine("NA", policy="analytic", dims=3)
    z0 = space.arm.position[2]
    space.command(np.array([0.0, 0.0]), False)  # a 2-component input: z = 0
    for _ in range(300):
        space.tick()
    assert abs(space.arm.position[2] - z0) < 2e-3
    space.command(np.array([0.0, 0.0, 0.08]), False)  # up
    for _ in range(600):
        space.tick()
    snap = space.observe(method="NA", lease=_lease())
    assert snap.dims == 3 and snap.x.shape == (3,) and snap.v_h.shape == (3,)
    assert space.arm.position[2] > z0 + 0.02  # it rose
    assert snap.goal_pos.shape == (3, 3)


def _lease():
    from app.session.input import LeasedCommand

    return LeasedCommand(u=(0.0, 0.0), grasp=False, live=True, reason="live", seq=0, t_client=0.0,
                         expired_at=None)


def test_the_panel_refuses_a_layout_without_the_session_s_mode(viser_client):  # noqa: F811
    from app.view.panel import ResearcherPanel
    from app.view.flags import OverlayFlags

    client, _ = viser_client
    session = _session(FreePlayEngines("default", 2, policy="analytic"))
    panel = ResearcherPanel(client, session, OverlayFlags())
    panel.build(TrialEngine("SA", policy="analytic").observe(method="SA", lease=_lease()))
    assert panel.dims_box is not None and panel.dims_box.value is False
    panel.layout.value = LAYOUT_3D  # the shelf in a planar session
    assert panel.layout.value == "default" and session.layout == "default"
    assert session._inbox.empty()  # nothing asked of the loop
    panel.dims_box.value = True  # then the 3-D toggle: the layout kept (default supports 3-D)
    msg = session._inbox.get_nowait()
    assert isinstance(msg, SwitchLayout) and msg.layout.dims == 3 and msg.layout.layout == "default"
    assert "3-D field" in panel.header.content
    panel.layout.value = LAYOUT_3D  # now it is a layout of the mode
    assert session._inbox.get_nowait().layout == LAYOUT_3D
    study = _session(lambda method: None)  # engines without modes: no toggle
    p2 = ResearcherPanel(client, study, OverlayFlags())
    p2.build(TrialEngine("SA", policy="analytic").observe(method="SA", lease=_lease()))
    assert p2.dims_box is None
