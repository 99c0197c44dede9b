"""The loop echoes each newly applied input at once, not at the next publish.

Checked by counting, not by timing: with the scene published at 2 Hz, a page that sends at
60 Hz for a second hears of ~60 applied inputs only if the loop echoes them (the publisher
alone could name at most ~3). Real components: the trial engine (MuJoCo, the learned
policies), the loop in a thread and, through the server, in its own process.
"""

from __future__ import annotations

import json
import secrets
import threading
import time

import pytest
from fastapi.testclient import TestClient

from app.session.input import DeviceInput
from app.session.loop import ControlLoop
from app.session.messages import EchoInputs, InputConnected, InputReading, PageVisibility, StopLoop
from app.web.server import ServerSettings, create_app
from app.session.settings import SessionSettings
from app.session.trial_engine import make_trial_engine
from app.web.viser_wire import SUBPROTOCOL, camera_message_bytes
from tests.conftest import input_auth

CRED = "test-researcher-credential-" + secrets.token_hex(8)


def _inputs(n: int, every_ticks: int):
    """An inbox handing the loop input k (seq k+1) every ``every_ticks`` calls, then stop."""
    calls = [0]

    def inbox():
        calls[0] += 1
        c, now = calls[0], time.perf_counter()
        if c == 1:
            return [InputConnected(now)]
        if c % every_ticks == 0:
            k = c // every_ticks
            if k > n:
                return [StopLoop(now)]
            return [InputReading(DeviceInput(seq=k, t_client=1000.0 + k, u=(0.5, 0.0), grasp=False,
                                                 device="gamepad"), now)]
        return []

    return inbox


def test_the_loop_echoes_every_new_input_once_right_after_applying_it():
    loop = ControlLoop(make_trial_engine, "IAGF-SA", physics_hz=1000.0, publish_hz=2.0,
                       lease_s=0.15, max_speed=0.25)
    loop.handle(EchoInputs(True, 0.0))  # what the registry sends while few sessions are live
    echoes: list[tuple[int, dict]] = []
    reports: list[int] = []
    loop.run(inbox=_inputs(40, 16), publish=lambda r: reports.append(r.ticks),
             stopped=lambda: False, echo=lambda m: echoes.append((loop.clock.ticks, m)))
    seqs = [m["seq"] for _, m in echoes]
    assert seqs == list(range(1, 41))  # each input once, in order
    for k, (tick, m) in enumerate(echoes, start=1):
        assert tick == 16 * k  # on the tick that applied it (the inbox is drained per tick)
        assert m["type"] == "state" and m["live"] is True and m["t"] == 1000.0 + k
        assert m["method"] == "IAGF-SA" and 0.0 <= m["resistance"] <= 1.0
    assert len(reports) <= 2  # 2 Hz over ~0.65 s: the echoes are not publishes


def test_no_echo_without_a_live_lease():
    loop = ControlLoop(make_trial_engine, "IAGF-SA", physics_hz=1000.0, publish_hz=2.0,
                       lease_s=0.15, max_speed=0.25)
    loop.handle(EchoInputs(True, 0.0))
    echoes: list[dict] = []
    calls = [0]

    def inbox():  # the page is hidden: the lease is never live, whatever arrives
        calls[0] += 1
        now = time.perf_counter()
        if calls[0] == 1:
            return [InputConnected(now), PageVisibility(True, now)]
        if calls[0] > 200:
            return [StopLoop(now)]
        if calls[0] % 16 == 0:
            return [InputReading(DeviceInput(seq=calls[0], t_client=1.0, u=(0.5, 0.0), grasp=False,
                                                 device="gamepad"), now)]
        return []

    loop.run(inbox=inbox, publish=lambda r: None, stopped=lambda: False, echo=echoes.append)
    assert echoes == []


@pytest.fixture(scope="module")
def slow_publish_client():
    app = create_app(ServerSettings(session_wait_s=0.5, researcher_token=CRED,
                                    session=SessionSettings(publish_hz=2.0, echo_sessions=1)),
                     with_view=False)
    with TestClient(app, headers={"Authorization": f"Bearer {CRED}"}, base_url="http://localhost") as c:
        yield c


def _wait_session(client, tab: str) -> None:
    deadline = time.monotonic() + 30
    while client.get(f"/api/sessions/{tab}").json().get("state") is None:
        assert time.monotonic() < deadline, "session did not start"
        time.sleep(0.05)


def _seqs_heard(client, tab: str, first: int) -> set[int]:
    """Send 60 inputs at 60 Hz on ``tab``'s input websocket; the live seqs its states named."""
    with client.websocket_connect(f"ws://localhost/ws/input?tab={tab}") as ws:
        ws.send_text(input_auth(client.app, tab))
        assert ws.receive_json()["type"] == "hello"
        seen: set[int] = set()
        done = threading.Event()

        def read():
            while not done.is_set():
                try:
                    m = ws.receive_json()
                except Exception:  # closed below
                    return
                if m.get("type") == "state" and m.get("live"):
                    seen.add(m["seq"])

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        last = first + 59
        for seq in range(first, last + 1):  # one second at 60 Hz
            ws.send_text(json.dumps({"type": "input", "seq": seq, "t": 5000.0 + seq,
                                     "v": [0.3, 0.0], "grasp": False, "device": "gamepad"}))
            time.sleep(1 / 60)
        end = time.monotonic() + 3
        while last not in seen and time.monotonic() < end:
            time.sleep(0.02)
        done.set()
        ws.send_text(json.dumps({"type": "ping", "seq": last + 1, "t": 1.0}))  # wakes the reader
        reader.join(timeout=5)
        return set(seen)


def test_a_served_session_echoes_inputs_from_its_loop_process_while_few_are_live(slow_publish_client):
    client = slow_publish_client
    tab, other = secrets.token_urlsafe(16), secrets.token_urlsafe(16)
    with client.websocket_connect(f"ws://localhost/session/{tab}", subprotocols=[SUBPROTOCOL]) as viser_ws:
        viser_ws.send_bytes(camera_message_bytes())
        _wait_session(client, tab)
        assert client.get(f"/api/sessions/{tab}").json()["isolation"] == "process"
        seen = _seqs_heard(client, tab, 1)
        # inputs that arrive within one burst of ticks are applied together (the latest is
        # echoed): most, not all, of the 60 — but far more than the ≤ 3 publishes at 2 Hz
        assert len(seen) >= 30 and 60 in seen, sorted(seen)
        # a second live session (echo_sessions=1): the states ride with the 2 Hz scene again
        with client.websocket_connect(f"ws://localhost/session/{other}", subprotocols=[SUBPROTOCOL]) as second:
            second.send_bytes(camera_message_bytes())
            _wait_session(client, other)
            seen = _seqs_heard(client, tab, 1000)
            assert len(seen) <= 6, sorted(seen)
            _close(client, second, other)
        _close(client, viser_ws, tab)


def _close(client, viser_ws, tab: str) -> None:
    """Close a tab's viser websocket from inside its block and wait for its session to end (a
    TestClient leaving the block first cancels the proxy under it)."""
    viser_ws.close(1000)
    deadline = time.monotonic() + 10
    while client.get(f"/api/sessions/{tab}").status_code == 200 and time.monotonic() < deadline:
        if not client.get(f"/api/sessions/{tab}").json().get("alive", False):
            break
        time.sleep(0.05)


@pytest.mark.parametrize("name", ["echo_sessions", "realtime_sessions"])
@pytest.mark.parametrize("bad", [-1, True, 1.5, "2"])
def test_session_counts_must_be_integers_of_at_least_zero(name, bad):
    with pytest.raises(ValueError, match=name):
        SessionSettings(**{name: bad})
    assert SessionSettings(**{name: 0}) is not None


def test_echo_capacity_defaults_to_the_realtime_sessions():
    """Echoes flow while every live session is realtime (benchmarked: free for 4 tabs on 2
    cores), and stop once best-effort sessions join."""
    assert SessionSettings().echo_capacity == SessionSettings().realtime_capacity
    assert SessionSettings(realtime_sessions=3).echo_capacity == 3
    assert SessionSettings(realtime_sessions=3, echo_sessions=1).echo_capacity == 1
    assert SessionSettings(echo_sessions=0).echo_capacity == 0
