"""The researcher's views follow a free-play session's 3-D mode (issue #19) when it is switched by
other means (the API: ``Session.request_dims`` / ``request_layout``): the researcher panel's
"3-D field" box and layout menu, and a spectator's desk (the shelf drawn and removed), its field
mode and its stick picture, which shows the vertical component in 3-D.

A real session (thread isolation, the analytic policies) on a real viser server, its own view on
one websocket client and a spectator's view on a second one."""

from __future__ import annotations

import asyncio
import threading
import time

import numpy as np
import pytest
import viser
import websockets

from app.view.session_view import SessionView
from app.watch.spectator_view import STICK_BAR_PX, STICK_PX, SpectatorView, stick_image
from app.session.trial_engine import LAYOUT_3D, FreePlayEngines
from app.web.viser_wire import SUBPROTOCOL, camera_message_bytes, decode_frame
from tests.conftest import scaled

LIVE = (220, 38, 38)


def _marker_rows(img: np.ndarray) -> np.ndarray:
    """Rows of the bar's live marker (the red pixels right of the ring)."""
    bar = img[:, STICK_PX:]
    return np.nonzero((bar == LIVE).all(axis=-1).any(axis=1))[0]


def test_the_stick_picture_has_a_vertical_bar_in_3d_only():
    flat = stick_image((0.5, 0.0), True)
    assert flat.shape == (STICK_PX, STICK_PX, 3)
    assert np.array_equal(stick_image((0.5, 0.0), True, 2), flat)  # the planar picture as it was
    up, down = stick_image((0.0, 0.0, 0.8), True, 3), stick_image((0.0, 0.0, -0.8), True, 3)
    assert up.shape == down.shape == (STICK_PX, STICK_PX + STICK_BAR_PX, 3)
    mid = (STICK_PX - 1) / 2.0
    assert _marker_rows(up).mean() < mid - 20 and _marker_rows(down).mean() > mid + 20
    rest = _marker_rows(stick_image((0.3, 0.1), True, 3))  # a lapsed lease's 2-component zero
    assert abs(rest.mean() - mid) < 1.0
    assert _marker_rows(stick_image((0.0, 0.0, 1.0), False, 3)).size == 0  # grey when not live
    # the dot in the ring is the horizontal part, as in 2-D
    assert np.array_equal(stick_image((0.5, 0.2, 0.7), True, 3)[:, :STICK_PX],
                          stick_image((0.5, 0.2), True))


@pytest.fixture()
def two_clients():
    """A viser server on loopback and two real websocket clients reading its frames."""
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    port = server.get_port()
    clients: list[viser.ClientHandle] = []
    both = threading.Event()
    server.on_client_connect(lambda c: (clients.append(c), len(clients) == 2 and both.set()))
    stop = threading.Event()

    def read() -> None:
        async def go() -> None:
            async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL],
                                          max_size=None, compression=None) as ws:
                await ws.send(camera_message_bytes())
                while not stop.is_set():
                    try:
                        frame = await asyncio.wait_for(ws.recv(), 0.1)
                    except asyncio.TimeoutError:
                        continue
                    if isinstance(frame, bytes):
                        decode_frame(frame)

        asyncio.run(go())

    readers = [threading.Thread(target=read, daemon=True) for _ in range(2)]
    for r in readers:
        r.start()
        time.sleep(0.2)  # one at a time: decode_frame shares a decompressor
    assert both.wait(10), "viser never reported both clients"
    yield clients[0], clients[1]
    stop.set()
    for r in readers:
        r.join(5)
    server.stop()


def _wait(cond, timeout=90.0, what="condition"):
    deadline = time.monotonic() + scaled(timeout)
    while time.monotonic() < deadline:
        v = cond()
        if v:
            return v
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def test_panel_and_spectator_follow_a_mode_and_layout_switched_through_the_api(two_clients):
    from app.session.session import Session
    from app.session.settings import SessionSettings

    own, watcher = two_clients
    session = Session(tab="spectate3d-test-tab", client=own,
                      make_engine=FreePlayEngines("default", 2, policy="analytic"),
                      make_view=SessionView, settings=SessionSettings(isolation="thread"),
                      method="SA")
    session.start()
    spectator = None
    try:
        def view():
            v = session.view
            return v.describe() if v is not None and v.describe()["built"] else None

        _wait(view, what="the session's view built")
        panel = session.view._panel
        spectator = SpectatorView(watcher, session, method="SA", title="free play")
        spectator.start()
        _wait(lambda: spectator.describe()["built"], what="the spectator's view built")
        assert panel.dims_box.value is False and spectator.describe()["dims"] == 2
        assert "bar" not in spectator.panel.stick.label

        session.request_dims(3)  # through the API, not the panel
        _wait(lambda: panel.dims_box.value is True, what="the 3-D box checked")
        assert panel.layout.value == "default" and "3-D field" in view()["panel"]["header"]
        _wait(lambda: spectator.describe()["dims"] == 3, what="the spectator in 3-D")
        _wait(lambda: "bar" in spectator.panel.stick.label, what="the stick's 3-D label")
        assert spectator.panel.stick.image.shape[1] == STICK_PX + STICK_BAR_PX

        session.request_layout(LAYOUT_3D)
        _wait(lambda: panel.layout.value == LAYOUT_3D, what="the layout menu on the shelf")
        _wait(lambda: any(n.startswith("/static/shelf_") for n in spectator.describe()["static"]),
              what="the shelf drawn for the spectator")
        assert panel.dims_box.value is True

        session.request_dims(2)  # back: the planar layout the session had
        _wait(lambda: panel.dims_box.value is False and panel.layout.value == "default",
              what="the box unchecked and the layout back")
        _wait(lambda: spectator.describe()["dims"] == 2
              and not any(n.startswith("/static/shelf_") for n in spectator.describe()["static"]),
              what="the spectator planar, the shelf gone")
        _wait(lambda: "bar" not in spectator.panel.stick.label, what="the stick's planar label")
    finally:
        if spectator is not None:
            spectator.close()
        session.close("test over")


def test_a_spectator_joining_after_the_switch_draws_the_shelf(two_clients):
    from app.session.session import Session
    from app.session.settings import SessionSettings

    own, watcher = two_clients
    session = Session(tab="spectate3d-late-tab", client=own,
                      make_engine=FreePlayEngines("default", 2, policy="analytic"),
                      make_view=SessionView, settings=SessionSettings(isolation="thread"),
                      method="IAGF-SA")
    session.start()
    spectator = None
    try:
        _wait(lambda: session.view is not None and session.view.describe()["built"],
              what="the session's view built")
        session.request_dims(3)
        session.request_layout(LAYOUT_3D)
        _wait(lambda: (s := session.snapshot()) is not None and len(s.x) == 3, what="a 3-D trial")
        spectator = SpectatorView(watcher, session, method=None, title="participant 7")
        spectator.start()
        d = _wait(lambda: (d := spectator.describe())["built"] and d["dims"] == 3 and d,
                  what="the late spectator in 3-D")
        assert any(n.startswith("/static/shelf_") for n in d["static"])
    finally:
        if spectator is not None:
            spectator.close()
        session.close("test over")


# --- replaying a 3-D trial's recording ------------------------------------------------------------

def _record_3d(path, seconds=1.0):
    """A short 3-D shelf trial written the way a session records (participants.recording:
    frames every FRAME_PERIOD_S of trial time, events, outcome), TCP driven up toward B."""
    from iagf.command import HumanCommand
    from iagf.trial import Trial, TrialSpec
    from participants.recording import FRAME_PERIOD_S, TrialFrame, TrialRecorder

    spec = TrialSpec(method="IAGF-SA", task="B", layout="shelf", dims=3, policy="analytic", seed=4)
    trial = Trial(spec)
    v = np.array([0.10, 0.0, 0.06])
    trial.set_command(HumanCommand.from_velocity(v, max_speed=trial.config.max_speed))
    rec = TrialRecorder(path, spec={"method": "IAGF-SA", "task": "B", "layout": "shelf", "seed": 4,
                                    "dims": 3, "device": "joystick"})
    every = int(round(FRAME_PERIOD_S / trial.dt))
    k = 0
    while trial.t < seconds:
        if k % every == 0:
            rec.frame(TrialFrame.of_trial(trial, grasp=False))
        trial.tick()
        k += 1
    rec.event(0.5, "switch_prompt", goal="A")
    rec.close(status="timeout", t_grasp=None, duration_s=trial.t)
    return trial


def test_a_3d_recording_replays_in_3d_on_the_shelf(tmp_path, two_clients):
    from app.watch.replay import TrialReplay
    from app.view.flags import OverlayFlags
    from app.view.scene import SceneView

    path = tmp_path / "trial3d.mcap"
    trial = _record_3d(path)
    replay = TrialReplay.open(path)
    assert replay.dims == 3
    assert replay.summary()["dims"] == 3 and replay.summary()["layout"] == "shelf"
    first, last = replay.snapshot(0), replay.snapshot(len(replay.frames) - 1)
    assert first.dims == 3 and first.x.shape == (3,) and first.goal_pos.shape == (3, 3)
    assert last.x[2] > first.x[2] + 0.02  # the recorded climb
    assert last.x == pytest.approx(trial.arm.position, abs=0.01)
    goals = trial.goal_positions
    for i, g in enumerate(first.goals):
        assert first.goal_pos[i] == pytest.approx(goals[g], abs=1e-3)  # items stood still (settling)
    client, _ = two_clients
    scene = SceneView(client, model=replay.model, flags=OverlayFlags())
    scene.build(first)
    scene.update(last, labels=True)
    d = scene.describe()
    assert d["dims"] == 3 and any(n.startswith("/static/shelf_") for n in d["static"])
    assert d["surface"] is not None


def test_a_recording_whose_frames_disagree_with_its_dims_is_refused(tmp_path):
    from app.watch.replay import ReplayUnavailable, TrialReplay
    from participants.recording import read_trial

    path = tmp_path / "mixed.mcap"
    _record_3d(path, seconds=0.2)
    rec = read_trial(path, frames=True)
    rec.spec["dims"] = 2  # a planar spec over 3-D frames
    with pytest.raises(ReplayUnavailable, match="v_h has 3 components"):
        TrialReplay(rec, source="mixed.mcap")
    rec.spec["dims"] = 4
    with pytest.raises(ReplayUnavailable, match="dims must be 2 or 3"):
        TrialReplay(rec, source="mixed.mcap")
