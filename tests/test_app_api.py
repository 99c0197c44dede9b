"""The app's HTTP and websocket API through FastAPI's TestClient (real viser, real MuJoCo)."""

from __future__ import annotations

import json
import secrets
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from app.web.server import ServerSettings, create_app
from app.web.viser_wire import SUBPROTOCOL, camera_message_bytes
from tests.conftest import input_auth


CRED = "test-researcher-credential-" + secrets.token_hex(8)
R = {"Authorization": f"Bearer {CRED}"}


@pytest.fixture(scope="module")
def client():
    app = create_app(ServerSettings(session_wait_s=0.5, researcher_token=CRED), with_view=False)
    with TestClient(app, headers=R, base_url="http://localhost") as c:
        yield c


def tab_id() -> str:
    return secrets.token_urlsafe(16)


def wait_session(client: TestClient, tab: str, timeout: float = 20.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        r = client.get(f"/api/sessions/{tab}")
        if r.status_code == 200 and r.json().get("state"):
            return r.json()
        time.sleep(0.05)
    raise AssertionError(f"session {tab} did not appear")


def state(client: TestClient, tab: str) -> dict:
    return client.get(f"/api/sessions/{tab}").json()


def test_healthz(client: TestClient) -> None:
    r = client.get("/healthz")
    assert r.status_code == 200 and r.json()["status"] == "ok"


def test_page_is_the_viser_client_with_our_script(client: TestClient) -> None:
    for path in ("/", "/session/" + tab_id()):
        r = client.get(path)
        assert r.status_code == 200
        html = r.text
        assert '<div id="root"></div>' in html  # viser's built client
        head = html.split("<head>", 1)[1]
        assert head.startswith('<link rel="stylesheet" href="/static/iagf_page.css">'
                               '<script src="/static/iagf_input.js"')
        assert "<title>IAGF-SA · free play</title>" in html


def test_static_files_and_nothing_else(client: TestClient) -> None:
    js = client.get("/static/iagf_input.js")
    assert js.status_code == 200 and "javascript" in js.headers["content-type"]
    assert "getGamepads" in js.text and "requestDevice" in js.text
    assert client.get("/static/iagf_page.css").headers["content-type"].startswith("text/css")
    assert client.get("/static/server.py").status_code == 404
    assert client.get("/static/..%2Fapp%2Fserver.py").status_code == 404


def test_websockets_refuse_a_foreign_origin(client: TestClient) -> None:
    evil = {"origin": "http://evil.example"}
    with pytest.raises(WebSocketDisconnect) as e:
        with client.websocket_connect(f"ws://localhost/ws/input?tab={tab_id()}", headers=evil) as ws:
            ws.receive_text()
    assert e.value.code == 1008
    with pytest.raises(WebSocketDisconnect) as e:
        with client.websocket_connect(f"ws://localhost/session/{tab_id()}", subprotocols=[SUBPROTOCOL],
                                      headers=evil) as ws:
            ws.receive_bytes()
    assert e.value.code == 1008


def test_bad_tab_wrong_viewer_version_and_missing_session(client: TestClient) -> None:
    with pytest.raises(WebSocketDisconnect) as e:
        with client.websocket_connect("ws://localhost/ws/input?tab=short") as ws:
            ws.receive_text()
    assert e.value.code == 1008
    with pytest.raises(WebSocketDisconnect) as e:
        with client.websocket_connect(f"ws://localhost/session/{tab_id()}", subprotocols=["viser-v0.0.1"]) as ws:
            ws.receive_bytes()
    assert e.value.code == 1002
    tab = tab_id()
    with client.websocket_connect(f"ws://localhost/ws/input?tab={tab}") as ws:
        ws.send_text(input_auth(client.app, tab))
        m = ws.receive_json()
        assert m["type"] == "error" and m["fatal"] and "no session" in m["error"]


def send_for(ws, seconds: float, v, seq0: int, hz: float = 60.0) -> int:
    seq = seq0
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        seq += 1
        ws.send_text(json.dumps({"type": "input", "seq": seq, "t": time.time() * 1e3, "v": v,
                                 "grasp": False, "device": "gamepad"}))
        time.sleep(1.0 / hz)
    return seq


def test_session_input_moves_the_arm_validates_and_leases(client: TestClient) -> None:
    tab = tab_id()
    with client.websocket_connect(f"ws://localhost/session/{tab}", subprotocols=[SUBPROTOCOL]) as viser_ws:
        viser_ws.send_bytes(camera_message_bytes())
        s0 = wait_session(client, tab)
        assert s0["alive"] and s0["method"] == "IAGF-SA"
        x0 = np.array(s0["state"]["x"])
        with client.websocket_connect(f"ws://localhost/ws/input?tab={tab}") as ws:
            ws.send_text(input_auth(client.app, tab))
            hello = ws.receive_json()
            assert hello["type"] == "hello" and hello["lease_ms"] == 150
            # +x: away from the base
            seq = send_for(ws, 0.8, [1.0, 0.0], 0)
            x1 = np.array(state(client, tab)["state"]["x"])
            d = x1 - x0
            assert d[0] > 0.02 and abs(d[1]) < 0.3 * d[0], d
            # bad input: each gets a clear error, nothing changes, the session keeps working
            bad = ['{"type":"input","seq":99999,"t":1,"v":[NaN,0],"grasp":false,"device":"gamepad"}',
                   json.dumps({"type": "input", "seq": 99999, "t": 1, "v": [1, 1], "grasp": False,
                               "device": "gamepad"}),
                   "x" * 5000, "{{{"]
            for raw in bad:
                ws.send_text(raw)
            errors = []
            deadline = time.monotonic() + 5
            while len(errors) < len(bad) and time.monotonic() < deadline:
                m = ws.receive_json()
                if m["type"] == "error":
                    errors.append(m["error"])
            assert any("finite" in e for e in errors) and any("|v| must be <= 1" in e for e in errors)
            assert any("4096-byte cap" in e for e in errors) and any("JSON" in e for e in errors)
            # -y still works, with sequence numbers continuing from the last valid one
            seq = send_for(ws, 0.8, [0.0, -1.0], seq)
            x2 = np.array(state(client, tab)["state"]["x"])
            assert x2[1] < x1[1] - 0.02
            deadline = time.monotonic() + 2
            while state(client, tab)["applied_seq"] != seq and time.monotonic() < deadline:
                time.sleep(0.01)
            st = state(client, tab)
            assert st["alive"] and st["error"] is None and st["applied_seq"] == seq
            # the lease: stop sending; the command lapses 150 ms after the last input
            t_stop = time.perf_counter()
            time.sleep(0.8)
            st = state(client, tab)
            ev = st["lease_events"][-1]
            assert ev["reason"] == "stale" and ev["seq"] == seq
            assert ev["expired_at"] - ev["last_input_at"] == pytest.approx(0.150, abs=1e-9)
            assert ev["last_input_at"] <= t_stop
            # the loop executed the zero command within the lease (+ generous slack for a
            # loaded 2-core machine: this is a rule check, not a speed benchmark)
            assert ev["observed_at"] - ev["last_input_at"] <= 0.150 + 0.05
            assert st["lease"]["live"] is False and st["state"]["v_h"] == [0.0, 0.0]
            assert np.hypot(*st["state"]["x_dot"]) < 0.01  # the arm holds
            # a flood is capped, and the session survives it
            for i in range(1500):  # far beyond the cap's one-second burst
                ws.send_text(json.dumps({"type": "ping", "seq": seq + 1 + i, "t": 1.0}))
            capped = False
            deadline = time.monotonic() + 5
            while not capped and time.monotonic() < deadline:
                m = ws.receive_json()
                capped = m["type"] == "error" and "rate cap" in m["error"]
            assert capped and state(client, tab)["alive"]
        # input websocket closed: the lease is revoked
        time.sleep(0.2)
        assert state(client, tab)["lease"]["reason"] == "disconnected"
        # viser websocket closed: the session ends cleanly (waited for inside the block, so the
        # test client does not cancel the server's handler while it is still closing)
        viser_ws.close(1000)
        deadline = time.monotonic() + 10
        while state(client, tab)["alive"] and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.2)
    ended = state(client, tab)
    assert ended["alive"] is False and ended["end_reason"] == "disconnected"
    assert all(s["id"] != tab for s in client.get("/api/sessions").json()["live"])
