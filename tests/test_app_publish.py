"""The publish path of a served session: what one scene update puts on the wire, and the
threads that do it (issue 21: where the server's time goes with four sessions).

* ``app.web.viser_wire``'s pose messages serialise to exactly the dicts viser's own do (one
  direct dict instead of viser's walk over the dataclass's type hints), and coalesce with them.
* A scene update in which nothing moved sends no pose message (delta publishing); one in which
  the arm moved sends at most one position and one orientation per body.
* A session's threads and viser's event loop carry their names in the OS (``/proc``), which
  ``benchmarks/serve.py`` sums the server's CPU by.

Real viser server and websocket client on loopback, the real free-play engine and scene.
"""

from __future__ import annotations

import os
import threading
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient
from viser import _messages

from app.web import viser_wire
from app.session.priority import OS_THREAD_NAME_MAX, name_os_thread
from app.web.server import ServerSettings, create_app
from app.session.settings import SessionSettings
from app.web.viewer import VISER_THREAD_NAME, ViserHost
from benchmarks.publish import WireClient, _Session, snapshots


def _comm(native_id: int) -> str:
    with open(f"/proc/self/task/{native_id}/comm") as f:
        return f.read().strip()


@pytest.mark.parametrize("fast, slow, field", [
    (viser_wire.SetPositionMessage, _messages.SetPositionMessage, "position"),
    (viser_wire.SetOrientationMessage, _messages.SetOrientationMessage, "wxyz"),
])
def test_fast_pose_messages_serialise_and_coalesce_as_viser_s_own(fast, slow, field):
    n = 3 if field == "position" else 4
    for value in ((0.1, -0.2, 0.3, 0.9)[:n], tuple(np.float32([0.5, 0.25, -1.0, 0.0])[:n])):
        a, b = fast("/world/panda_link3", value), slow("/world/panda_link3", value)
        a.owner = b.owner = "owner-7"
        assert a.as_serializable_dict([]) == b.as_serializable_dict([])
        assert all(type(v) is float for v in a.as_serializable_dict()[field])  # msgpack-able
        assert a.redundancy_key() == b.redundancy_key()
        assert a.entity_state_key() == b.entity_state_key()
        assert isinstance(a, slow) and type(a).__name__ == slow.__name__


def test_a_fast_pose_message_supersedes_viser_s_own_in_the_message_buffer():
    import asyncio

    from viser.infra._async_message_buffer import AsyncMessageBuffer

    loop = asyncio.new_event_loop()
    try:
        buf = AsyncMessageBuffer(loop, persistent_messages=False)
        old = _messages.SetPositionMessage("/n", (0.0, 0.0, 0.0))
        new = viser_wire.SetPositionMessage("/n", (1.0, 0.0, 0.0))
        buf.push(old)
        buf.push(new)
        assert list(buf.message_from_id.values()) == [new]  # latest wins, one slot per node
    finally:
        loop.close()


@pytest.fixture(scope="module")
def scene():
    """A real SessionView of the free-play engine in a real viser server, one wire client."""
    import viser

    from app.view.session_view import SessionView
    from app.session.trial_engine import make_trial_engine

    snaps = snapshots(6)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    got: list = []
    ready = threading.Event()
    server.on_client_connect(lambda c: (got.append(c), ready.set()))
    client = WireClient(server.get_port())
    assert ready.wait(30), "viser never reported the client"
    view = SessionView(got[0], _Session(snaps[0], make_trial_engine("IAGF-SA").model))
    view.build()
    yield view, client, snaps
    client.stop()
    server.stop()


def _settle(client: WireClient, view, timeout: float = 60.0) -> None:
    """Wait until everything flushed to the client so far has arrived: a new marker node is
    sent after it, and viser delivers a client's messages in order."""
    _settle.k = getattr(_settle, "k", 0) + 1
    name = f"/marker{_settle.k}"
    view.client.scene.add_frame(name, show_axes=False)
    view.client.flush()
    deadline = time.monotonic() + timeout
    while name not in client.seen:
        assert time.monotonic() < deadline, "the client never received the marker"
        time.sleep(0.02)


def test_a_scene_update_sends_nothing_for_bodies_that_did_not_move(scene):
    view, client, snaps = scene
    moved, still = snaps[-1], snaps[-1]
    view.update(moved, plots=False)
    _settle(client, view)
    client.kinds.clear()
    client.counting = True
    view.update(still, plots=False)  # the same state again: nothing moved
    _settle(client, view)
    client.counting = False
    assert client.kinds["SetPositionMessage"] == 0
    assert client.kinds["SetOrientationMessage"] == 0


def test_a_scene_update_of_a_moving_arm_sends_at_most_one_pose_per_body(scene):
    view, client, snaps = scene
    view.update(snaps[0], plots=False)
    _settle(client, view)
    client.kinds.clear()
    client.counting = True
    view.update(snaps[-1], plots=False)  # 125 ms of a circling stick later: the arm moved
    _settle(client, view)
    client.counting = False
    bodies = len(snaps[-1].body_names)
    assert 1 <= client.kinds["SetOrientationMessage"] <= bodies
    # one position per body, plus the frames that follow the TCP (footprint, overlay)
    assert 1 <= client.kinds["SetPositionMessage"] <= bodies + 4


def test_name_os_thread_names_the_calling_thread_and_cuts_long_names():
    names: dict[str, str] = {}

    def run(name: str) -> None:
        assert name_os_thread(name)
        names[name] = _comm(threading.get_native_id())

    for name in ("pub-abcdef", "a-thread-name-longer-than-linux-keeps"):
        t = threading.Thread(target=run, args=(name,))
        t.start()
        t.join()
    assert names["pub-abcdef"] == "pub-abcdef"
    long = "a-thread-name-longer-than-linux-keeps"
    assert names[long] == long[:OS_THREAD_NAME_MAX]
    assert _comm(threading.get_native_id()) != "pub-abcdef"  # only the calling thread


def test_a_session_s_threads_and_viser_s_event_loop_carry_their_names_in_the_os():
    from tests.test_hardening_faults import Tab, _wait

    app = create_app(ServerSettings(session_wait_s=5.0, session=SessionSettings(
        isolation="process")))
    with TestClient(app, base_url="http://localhost") as client:
        tab = Tab(client, client.app.state.iagf.registry)
        try:
            s = tab.session
            short = s.tab[:6]
            for t, prefix in ((s.publisher.thread, "pub"), *zip(s.loop.threads, ("recv", "fwd"))):
                _wait(lambda t=t, prefix=prefix: _comm(t.native_id) == f"{prefix}-{short}",
                      what=f"the {prefix} thread named in the OS")
        finally:
            tab.close()
    host = ViserHost(on_claimed=lambda *a: None, on_released=lambda *a: None)
    try:
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            comms = {_comm(int(t)) for t in os.listdir("/proc/self/task")}
            if VISER_THREAD_NAME in comms:
                break
            time.sleep(0.05)
        assert VISER_THREAD_NAME in comms
    finally:
        host.stop()


def test_the_receiver_takes_each_lease_lapse_of_the_repeated_reports_once_in_order():
    from app.session.input import LeasedCommand
    from app.session.messages import LeaseEvent, LoopReport
    from app.session.session import Session

    s = Session(tab="t" * 22, client=None, make_engine=lambda m: None, make_view=None,
                settings=SessionSettings(isolation="thread"), method="IAGF-SA")
    lease = LeasedCommand((0.0, 0.0), False, False, "stale", 3, 0.0, 1.0)
    ev = [LeaseEvent("stale", 0.8, 0.95, 1.0 + k, k) for k in range(20)]

    def report(events):
        return LoopReport(None, lease, 100, 0, 0, 3, tuple(events))

    s._take_report(report(ev[:2]))
    s._take_report(report(ev[:3]))  # the loop repeats its last lapses in every report
    s._take_report(report(ev[1:3]))
    s._take_report(report(ev[4:20]))  # 16 newest of a burst of lapses
    assert s.lease_events() == ev[:3] + ev[4:20]


def _inset_every_pixel(aids, snap):
    """The inset as app.view.aids drew it before its windows: every shape tested on every pixel."""
    import math

    import mujoco

    from app.view.aids import (CAPTURE_RADIUS, COLOR_FOOTPRINT, COLOR_GRASPABLE, FINGER_HALF_SPAN,
                          INSET_PX, INSET_SPAN_M, _item_radius, item_under_gripper)

    n = INSET_PX
    s = (np.arange(n) + 0.5) / n * INSET_SPAN_M - INSET_SPAN_M / 2
    dx, dy = np.broadcast_to(-s[:, None], (n, n)), np.broadcast_to(-s[None, :], (n, n))
    x, y = float(snap.x[0]), float(snap.x[1])
    img = np.empty((n, n, 3), dtype=np.uint8)
    img[:] = (184, 148, 107)
    items = aids.item_xyz(snap)
    near = item_under_gripper((x, y), items)
    m = aids.model
    for name, p in items.items():
        g = aids._geom[f"item_{name}"]
        ex, ey = dx - (float(p[0]) - x), dy - (float(p[1]) - y)
        size = m.geom_size[g]
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
            bq = snap.body_quat[aids._item_index[aids.items.index(f"item_{name}")]]
            yaw = math.atan2(2 * (bq[0] * bq[3] + bq[1] * bq[2]), 1 - 2 * (bq[2] ** 2 + bq[3] ** 2))
            c, s_ = math.cos(yaw), math.sin(yaw)
            inside = (np.abs(c * ex + s_ * ey) <= size[0]) & (np.abs(-s_ * ex + c * ey) <= size[1])
        else:
            inside = ex * ex + ey * ey <= size[0] ** 2
        img[inside] = (np.asarray(m.geom_rgba[g][:3]) * 255).astype(np.uint8)
        if name == near:
            d = np.sqrt(ex * ex + ey * ey)
            img[np.abs(d - (_item_radius(m, g) + 0.006)) <= 0.0012] = COLOR_GRASPABLE
    px = INSET_SPAN_M / n
    d = np.sqrt(dx * dx + dy * dy)
    color = COLOR_GRASPABLE if near else COLOR_FOOTPRINT
    img[np.abs(d - CAPTURE_RADIUS) <= px * 0.7] = color
    img[(np.abs(dx) <= px * 0.6) & (np.abs(dy) <= FINGER_HALF_SPAN)] = color
    img[(np.abs(dy) <= px * 0.6) & (np.abs(dx) <= CAPTURE_RADIUS)] = color
    for i in aids._finger_index:
        f = snap.body_pos[i]
        fx, fy = dx - (float(f[0]) - x), dy - (float(f[1]) - y)
        img[(np.abs(fx) <= 0.00875) & (np.abs(fy) <= 0.0076)] = (60, 60, 60)
    return img


def test_the_inset_drawn_on_windows_is_the_inset_drawn_on_every_pixel(scene):
    import dataclasses

    from app.view.aids import GripperAids
    from iagf.sim.grasp import item_under_gripper

    view, _, snaps = scene
    aids = GripperAids(None, model=view._scene.model, body_names=snaps[0].body_names)
    s0 = snaps[-1]
    cases = list(snaps)
    for i in range(len(aids.items)):  # the TCP over and around each item: items in the inset
        p = s0.body_pos[aids._item_index[i]]
        for d in (0.0, 0.02, 0.05, 0.09):
            for a in np.linspace(0, 2 * np.pi, 5, endpoint=False):
                cases.append(dataclasses.replace(
                    s0, x=np.array([p[0] + d * np.cos(a), p[1] + d * np.sin(a)])))
    near = 0
    for c in cases:
        near += item_under_gripper((float(c.x[0]), float(c.x[1])), aids.item_xyz(c)) is not None
        np.testing.assert_array_equal(aids._draw_inset(c), _inset_every_pixel(aids, c))
    assert near >= 3  # the ringed item was drawn too
