"""``iagf-sa serve --layout NAME``: free play on a named desk layout; unknown names are refused."""

import pickle

import pytest

from app.cli.main import main
from tests.test_app_scene_pose import viser_client  # noqa: F401  (fixture: real server + client)
from app.session.messages import Restart, SwitchLayout
from app.session.trial_engine import free_play_engines
from iagf.errors import IAGFError


def test_an_unknown_layout_is_refused_listing_the_valid_ones(capsys):
    assert main(["serve", "--layout", "nope", "--port", "1"]) == 2
    err = capsys.readouterr().err
    assert "--layout" in err and "'nope'" in err and "singular" in err and "default" in err
    with pytest.raises(IAGFError, match="valid"):
        free_play_engines("nope")


def test_free_play_engines_build_trials_on_the_layout_and_survive_pickling():
    make = pickle.loads(pickle.dumps(free_play_engines("singular")))  # process-isolated loops
    engine = make("IAGF-SA")
    assert engine.trial.spec.layout == "singular" and engine.trial.spec.free_play
    assert engine.arm.layout.name.startswith("singular")


def _session(make_engine):
    from app.session.session import Session
    from app.session.settings import SessionSettings

    return Session(tab="t" * 22, client=None, make_engine=make_engine, make_view=None,
                   settings=SessionSettings(), method="IAGF-SA", isolation="thread")


def test_the_loop_switches_layout_and_keeps_the_method():
    from app.session.loop import ControlLoop
    from app.session.trial_engine import make_trial_engine

    loop = ControlLoop(free_play_engines("default"), "IAGF-SA", physics_hz=1000.0, publish_hz=40.0,
                       lease_s=0.15, max_speed=0.25)
    assert loop.engine.trial.spec.layout == "default"
    loop.handle(SwitchLayout("singular", 0.0))
    assert loop.engine.trial.spec.layout == "singular" and loop.engine.trial.spec.method.value == "IAGF-SA"
    loop.handle(Restart(0.0))  # a restart stays on the new layout
    assert loop.engine.trial.spec.layout == "singular"
    fixed = ControlLoop(make_trial_engine, "NA", physics_hz=1000.0, publish_hz=40.0, lease_s=0.15,
                        max_speed=0.25)
    with pytest.raises(ValueError, match="no layouts"):
        fixed.handle(SwitchLayout("singular", 0.0))


def test_a_session_refuses_unknown_layouts_and_fixed_ones():
    from app.session.trial_engine import make_trial_engine

    s = _session(free_play_engines("default"))
    assert s.layout == "default"
    with pytest.raises(IAGFError, match="valid"):
        s.request_layout("nope")
    assert s._inbox.empty()  # nothing was asked of the loop
    s.request_layout("singular")
    msg = s._inbox.get_nowait()
    assert isinstance(msg, SwitchLayout) and msg.layout == "singular" and s.layout == "singular"
    study_like = _session(make_trial_engine)
    assert study_like.layout is None
    with pytest.raises(IAGFError, match="fixed"):
        study_like.request_layout("singular")


def test_the_researcher_panel_offers_the_layouts(viser_client):  # noqa: F811
    from app.session.input import LeasedCommand
    from app.view.panel import ResearcherPanel
    from app.view.flags import OverlayFlags
    from iagf.sim.scene import LAYOUTS

    client, messages = viser_client
    session = _session(free_play_engines("default"))
    engine = free_play_engines("default")("IAGF-SA")
    lease = LeasedCommand(u=(0.0, 0.0), grasp=False, live=True, reason="live", seq=0, t_client=0.0,
                          expired_at=None)
    panel = ResearcherPanel(client, session, OverlayFlags())
    panel.build(engine.observe(method="IAGF-SA", lease=lease))
    assert panel.layout is not None and tuple(panel.layout.options) == tuple(LAYOUTS)
    panel.layout.value = "singular"  # what the page's menu does
    msg = session._inbox.get_nowait()
    assert isinstance(msg, SwitchLayout) and msg.layout == "singular"
