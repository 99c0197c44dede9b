"""Attacks that once broke the server (issue 16), each replayed against a real uvicorn on a
loopback port or the real app through TestClient: a connect/reset storm of viser sockets,
input sockets for tabs without a session, a hijack with a tab id read from a log, a sequence
number that locks a tab out, huge integers and deep JSON, a rebinding ``Host``, and the log
redaction that broke uvicorn's access formatter.

Every wait here is for something the server does (a session ending, a waiter leaving); the
deadlines are generous bounds that only a hang reaches, never a speed requirement.
"""

from __future__ import annotations

import json
import logging
import logging.config
import multiprocessing
import random
import secrets
import socket
import struct
import threading
import time

import httpx
import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from app.session.input import MAX_SEQ
from app.web.server import ServerSettings, create_app
from app.web.viser_wire import SUBPROTOCOL, auth_message, camera_message_bytes, free_play_tab
from tests.conftest import LiveServer, input_auth

CRED = "attack-researcher-credential-" + secrets.token_hex(6)
R = {"Authorization": f"Bearer {CRED}"}


def wait_until(pred, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def reset(ws) -> None:
    """Drop a websocket's TCP connection with a reset (SO_LINGER 0), no closing handshake."""
    ws.socket.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    ws.socket.close()


def loop_processes(tabs: set[str]) -> list:
    """Live loop processes of these tabs (named iagf-loop-<first 6 characters>)."""
    prefixes = {f"iagf-loop-{t[:6]}" for t in tabs}
    return [p for p in multiprocessing.active_children() if p.name in prefixes]


# ---------------------------------------------------------------------------------- 1. storm
def test_a_connect_reset_storm_leaves_no_ghost_session() -> None:
    settings = ServerSettings(max_sessions=3, session_wait_s=60.0, researcher_token=CRED)
    server = LiveServer(settings=settings, with_view=False).start()
    ws_base = server.url.replace("http", "ws")
    storm_tabs: set[str] = set()
    lock = threading.Lock()

    def attacker(seed: int) -> None:
        rng = random.Random(seed)
        for _ in range(15):
            tab = secrets.token_urlsafe(16)
            with lock:
                storm_tabs.add(tab)
            ws = connect(f"{ws_base}/session/{tab}", subprotocols=[SUBPROTOCOL], max_size=None,
                         open_timeout=60)
            ws.send(camera_message_bytes())
            time.sleep(rng.uniform(0.0, 0.3))
            reset(ws)

    try:
        workers = [threading.Thread(target=attacker, args=(i,)) for i in range(4)]
        for w in workers:
            w.start()
        for w in workers:
            w.join(timeout=300)
        assert len(storm_tabs) == 60
        reg = server.registry
        # every storm session ends: none live, no loop process left behind
        wait_until(lambda: reg.settled() and not reg.live() and not loop_processes(storm_tabs),
                   180, "every storm session to end")
        assert len({s["id"] for s in reg.ended} & storm_tabs) > 0  # sessions did start
        # and a real tab still gets its session under --max-sessions 3
        tab, key = free_play_tab(server.url)
        with connect(f"{ws_base}/session/{tab}", subprotocols=[SUBPROTOCOL],
                     max_size=None) as vws:
            vws.send(camera_message_bytes())
            with connect(f"{ws_base}/ws/input?tab={tab}") as iws:
                iws.send(auth_message(key))
                assert json.loads(iws.recv(timeout=120))["type"] == "hello"
    finally:
        server.stop()


def test_a_release_right_after_its_claim_ends_the_session_the_claim_started() -> None:
    """The storm's race made deterministic: the planner takes 0.3 s (a study trial's engine
    is built there), and the disconnect is reported meanwhile. With a thread per claim and
    per release the release found nothing to end and the claim then started a session no
    client would ever end (5 of 5 left running); in order, each ends."""
    from app.session.registry import SessionRegistry
    from app.session.settings import SessionSettings
    from app.session.trial_engine import make_trial_engine

    def slow_plan(tab: str):
        time.sleep(0.3)
        return None  # free play

    reg = SessionRegistry(make_engine=make_trial_engine, make_view=None,
                          settings=SessionSettings(isolation="thread"), plan_for=slow_plan)
    tabs = [secrets.token_urlsafe(16) for _ in range(5)]
    try:
        for tab in tabs:
            client = object()
            reg.claim(tab, client)
            reg.release(tab, client)
        # a release of an older client never ends the newer session of the same tab
        old, new = object(), object()
        reg.claim(tabs[0] + "x", old)
        reg.claim(tabs[0] + "x", new)  # a reconnect: replaces the old one
        reg.release(tabs[0] + "x", old)  # the old client's late disconnect
        wait_until(reg.settled, 60, "the lifecycles to run")
        assert [s.tab for s in reg.live()] == [tabs[0] + "x"]
        assert reg.get(tabs[0] + "x").client is new
        ended = {s["id"]: s["end_reason"] for s in reg.ended}
        assert all(ended.get(t) == "disconnected" for t in tabs), ended
    finally:
        reg.close_all()


# ------------------------------------------------------------------------------ 2. starvation
def test_input_sockets_waiting_for_sessions_hold_no_thread_and_leave_with_their_client() -> None:
    wait_s = 60.0
    settings = ServerSettings(session_wait_s=wait_s, researcher_token=CRED)
    server = LiveServer(settings=settings, with_view=False).start()
    ws_base = server.url.replace("http", "ws")
    try:
        pairs = [free_play_tab(server.url) for _ in range(40)]  # valid keys, no session
        reg = server.registry
        for tab, key in pairs:
            with connect(f"{ws_base}/ws/input?tab={tab}") as ws:
                ws.send(auth_message(key))
                wait_until(lambda: reg.waiting >= 1, 30, "the socket to wait for its session")
        # each wait ended with its client (no executor worker parked for session_wait_s)
        wait_until(lambda: reg.waiting == 0, 30, "the waits of departed clients to end")
        # a real tab: its hello does not queue behind any of them
        tab, key = free_play_tab(server.url)
        t0 = time.monotonic()
        with connect(f"{ws_base}/session/{tab}", subprotocols=[SUBPROTOCOL],
                     max_size=None) as vws:
            vws.send(camera_message_bytes())
            with connect(f"{ws_base}/ws/input?tab={tab}") as iws:
                iws.send(auth_message(key))
                hello = json.loads(iws.recv(timeout=wait_s))
        took = time.monotonic() - t0
        assert hello["type"] == "hello"
        print(f"hello {took * 1e3:.0f} ms after 40 waiting sockets came and went")
        # a socket that waits in vain is told so after session_wait_s, not silently dropped
    finally:
        server.stop()


def test_too_many_waiting_sockets_are_refused_clearly(monkeypatch) -> None:
    import app.session.registry as sessions

    monkeypatch.setattr(sessions, "MAX_WAITERS", 2)
    app = create_app(ServerSettings(session_wait_s=30.0, researcher_token=CRED), with_view=False)
    with TestClient(app, base_url="http://localhost") as client:
        tabs = [secrets.token_urlsafe(16) for _ in range(3)]
        cms = [client.websocket_connect(f"ws://localhost/ws/input?tab={t}") for t in tabs]
        opened = []
        try:
            for cm, t in zip(cms[:2], tabs[:2]):
                ws = cm.__enter__()
                opened.append((cm, ws))
                ws.send_text(input_auth(app, t))
            wait_until(lambda: app.state.iagf.registry.waiting == 2, 30, "two waiters")
            with pytest.raises(WebSocketDisconnect) as e:
                with cms[2] as ws:
                    ws.send_text(input_auth(app, tabs[2]))
                    m = ws.receive_json()
                    assert m["type"] == "error" and "too many" in m["error"]
                    ws.receive_json()
            assert e.value.code == 1013
        finally:
            for _, ws in opened:  # the clients leave first: their waits end with them
                ws.close(1000)
            wait_until(lambda: app.state.iagf.registry.waiting == 0, 30, "the waits to end")
            for cm, _ in opened:
                cm.__exit__(None, None, None)


# -------------------------------------------------------------------------------- 5. hijack
@pytest.fixture(scope="module")
def client():
    app = create_app(ServerSettings(session_wait_s=5.0, researcher_token=CRED), with_view=False)
    with TestClient(app, headers=R, base_url="http://localhost") as c:
        yield c


def open_tab(client):
    tab = secrets.token_urlsafe(16)
    cm = client.websocket_connect(f"ws://localhost/session/{tab}", subprotocols=[SUBPROTOCOL])
    vws = cm.__enter__()
    vws.send_bytes(camera_message_bytes())
    reg = client.app.state.iagf.registry
    session = wait_until(lambda: (s := reg.get(tab)) and s.snapshot() and s, 60, "the session")
    return tab, cm, vws, session


def close_tab(cm, vws, session) -> None:
    vws.close(1000)
    wait_until(lambda: not session.alive, 20, "the session to end")
    cm.__exit__(None, None, None)


def inp(seq: int, v=(0.5, 0.0)) -> str:
    return json.dumps({"type": "input", "seq": seq, "t": time.time() * 1e3, "v": list(v),
                       "grasp": False, "device": "gamepad"})


def test_a_tab_id_alone_does_not_open_its_input(client) -> None:
    tab, cm, vws, session = open_tab(client)
    try:
        for first in (None, json.dumps({"type": "auth", "key": "x" * 43}),
                      input_auth(client.app, secrets.token_urlsafe(16)),  # another tab's key
                      inp(1), json.dumps({"type": "auth"}), "[" * 2000):
            with pytest.raises(WebSocketDisconnect) as e:
                with client.websocket_connect(f"ws://localhost/ws/input?tab={tab}") as ws:
                    if first is None:
                        ws.close(1000)  # says nothing: never gets the state stream
                        raise WebSocketDisconnect(4401)
                    ws.send_text(first)
                    m = ws.receive_json()
                    assert m["type"] == "error" and m["fatal"], m
                    ws.receive_json()
            assert e.value.code == 4401, first
        assert session.status()["input_accepted"] == 0 and session.alive
    finally:
        close_tab(cm, vws, session)


def test_sequence_numbers_start_afresh_per_connection_and_huge_ones_are_refused(client) -> None:
    tab, cm, vws, session = open_tab(client)
    try:
        with client.websocket_connect(f"ws://localhost/ws/input?tab={tab}") as ws:
            ws.send_text(input_auth(client.app, tab))
            assert ws.receive_json()["type"] == "hello"
            ws.send_text(inp(2**53 - 1))
            m = ws.receive_json()
            while m["type"] != "error":
                m = ws.receive_json()
            assert "seq must be an integer in [0, 2^31)" in m["error"]
            ws.send_text(inp(MAX_SEQ))  # the largest: accepted
            wait_until(lambda: session.status()["applied_seq"] == MAX_SEQ, 20, "seq applied")
        # a new connection (a reload, a reconnect) starts its own sequence: seq 1 is applied
        with client.websocket_connect(f"ws://localhost/ws/input?tab={tab}") as ws:
            ws.send_text(input_auth(client.app, tab))
            assert ws.receive_json()["type"] == "hello"
            for seq in range(1, 30):
                ws.send_text(inp(seq))
                time.sleep(1 / 60)
            wait_until(lambda: session.status()["applied_seq"] == 29, 20, "new seqs applied")
            # a second connection takes over; the first one is closed, its input refused
            with client.websocket_connect(f"ws://localhost/ws/input?tab={tab}") as ws2:
                ws2.send_text(input_auth(client.app, tab))
                assert ws2.receive_json()["type"] == "hello"
                with pytest.raises(WebSocketDisconnect) as e:
                    ws.send_text(inp(500))
                    while True:
                        ws.receive_json()
                assert e.value.code == 4409
                ws2.send_text(inp(1))
                wait_until(lambda: session.status()["applied_seq"] == 1, 20, "takeover applied")
                assert session.status()["applied_seq"] != 500
    finally:
        close_tab(cm, vws, session)


# --------------------------------------------------------------------------- 7. number sizes
def test_huge_integers_and_deep_json_on_the_input_socket_change_nothing(client) -> None:
    tab, cm, vws, session = open_tab(client)
    try:
        with client.websocket_connect(f"ws://localhost/ws/input?tab={tab}") as ws:
            ws.send_text(input_auth(client.app, tab))
            assert ws.receive_json()["type"] == "hello"
            ws.send_text(inp(5))
            wait_until(lambda: session.status()["applied_seq"] == 5, 20, "seq 5 applied")
            accepted = session.status()["input_accepted"]
            bad = ['{"type":"input","seq":6,"t":' + "9" * 400 + ',"v":[1,0],"grasp":false,'
                   '"device":"gamepad"}',
                   '{"type":"ping","seq":' + "9" * 400 + ',"t":1}',
                   "[" * 2000 + "]" * 2000,
                   '{"type":"input","seq":7,"t":1,"v":[1e400,0],"grasp":false,"device":"gamepad"}']
            errors = []
            for raw in bad:
                ws.send_text(raw)
                m = ws.receive_json()
                while m["type"] != "error":
                    m = ws.receive_json()
                errors.append(m["error"])
            assert "t must be finite, got an integer of 400 digits" in errors[0]
            assert "seq must be an integer" in errors[1] and "400 digits" in errors[1]
            assert "nests 2000 levels deep" in errors[2]
            assert "v[0] must be finite" in errors[3]
            st = session.status()
            assert st["alive"] and st["error"] is None
            assert st["applied_seq"] == 5 and st["input_accepted"] == accepted
            ws.send_text(inp(8))  # the connection still works
            wait_until(lambda: session.status()["applied_seq"] == 8, 20, "seq 8 applied")
    finally:
        close_tab(cm, vws, session)


# ----------------------------------------------------------------------- 8. DNS rebinding
def test_a_rebinding_host_is_refused_on_http_and_websockets() -> None:
    server = LiveServer(settings=ServerSettings(researcher_token=CRED, session_wait_s=2.0,
                                                allowed_hosts=("localhost", "127.0.0.1", "::1",
                                                               "lab.example.org")),
                        with_view=False).start()
    port = server.port
    try:
        evil = {"host": f"evil.example:{port}", "origin": f"http://evil.example:{port}"}
        for path in ("/", "/healthz", "/static/iagf_input.js", "/api/sessions"):
            r = httpx.get(server.url + path, headers={**evil, **R})
            assert r.status_code == 400, path
            assert "evil.example" in r.json()["detail"] and "--allow-host" in r.json()["detail"]
        tab = secrets.token_urlsafe(16)

        def via(name: str, path: str, **kw):
            """A websocket to this server's address under another host name (as a rebound
            DNS name gives the browser)."""
            sock = socket.create_connection(("127.0.0.1", port))
            return connect(f"ws://{name}:{port}{path}", sock=sock, **kw)

        for path, proto in ((f"/ws/input?tab={tab}", None), (f"/session/{tab}", [SUBPROTOCOL])):
            with pytest.raises(InvalidStatus) as e:
                with via("evil.example", path, subprotocols=proto,
                         origin=f"http://evil.example:{port}"):
                    pass
            assert e.value.response.status_code == 403, path
        # the allowed names pass, with or without a port, in any case
        for host in (f"localhost:{port}", f"127.0.0.1:{port}", "LAB.example.org", f"[::1]:{port}"):
            assert httpx.get(server.url + "/healthz", headers={"host": host}).status_code == 200
        with via("lab.example.org", f"/ws/input?tab={tab}",
                 origin=f"http://lab.example.org:{port}") as ws:
            ws.send(auth_message(server.app.state.tab_keys.key_for(tab)))
            assert json.loads(ws.recv(timeout=30))["error"] == "no session for this tab"
    finally:
        server.stop()


def test_allowed_hosts_from_the_command_line() -> None:
    import argparse

    from app.cli.serve import allowed_hosts

    ns = argparse.Namespace(host="127.0.0.1", allow_host=["study.example.org"])
    assert allowed_hosts(ns) == ("localhost", "127.0.0.1", "::1", "study.example.org")
    ns = argparse.Namespace(host="192.168.1.20", allow_host=[])
    assert "192.168.1.20" in allowed_hosts(ns)
    assert "0.0.0.0" not in allowed_hosts(argparse.Namespace(host="0.0.0.0", allow_host=[]))
    with pytest.raises(ValueError, match="allowed_hosts"):
        ServerSettings(allowed_hosts=())


# ------------------------------------------------------------- 5/6. access log, redacted
def test_uvicorns_access_formatter_prints_redacted_lines_without_tab_ids(capfd) -> None:
    from uvicorn.config import LOGGING_CONFIG

    uv = [logging.getLogger(n) for n in ("uvicorn", "uvicorn.error", "uvicorn.access")]
    saved = [(lg.handlers[:], lg.propagate, lg.level, lg.disabled, lg.filters[:]) for lg in uv]
    server = LiveServer(settings=ServerSettings(researcher_token=CRED), with_view=False,
                        uvicorn_options=dict(log_config=LOGGING_CONFIG, log_level="info",
                                             access_log=True))
    tab = secrets.token_urlsafe(16)
    try:
        server.start()
        capfd.readouterr()
        for path in (f"/session/{tab}", f"/api/sessions/{tab}", f"/study/session/{tab}",
                     f"/study/api/me/live/{tab}/go"):
            httpx.get(server.url + path)
        with pytest.raises(Exception):
            with connect(f"ws://127.0.0.1:{server.port}/ws/input?tab={tab}") as ws:
                ws.send(json.dumps({"type": "auth", "key": "nope"}))
                ws.recv(timeout=10)
                ws.recv(timeout=10)
        time.sleep(0.3)
        out, err = capfd.readouterr()
    finally:
        server.stop()
        for lg, (handlers, prop, level, disabled, filters) in zip(uv, saved):
            lg.handlers[:] = handlers
            lg.propagate, lg.disabled, lg.filters[:] = prop, disabled, filters
            lg.setLevel(level)
    text = out + err
    assert "Logging error" not in text, text[-2000:]
    assert '"GET /session/<tab> HTTP/1.1" 200' in text, text[-2000:]
    assert '"GET /api/sessions/<tab> HTTP/1.1" 401' in text
    assert "/study/api/me/live/<tab>/go" in text
    assert tab not in text and tab[:12] not in text


def test_the_auth_messages_software_gl_must_be_a_boolean(client) -> None:
    """``software_gl`` (the page draws WebGL in software) is optional in the auth message; a
    value that is not true/false closes the socket naming the field, and the session is
    unchanged; true marks the session for the lighter scene
    (app.view.scene.SceneView.use_software_lighting)."""
    tab, cm, vws, session = open_tab(client)
    try:
        key = client.app.state.tab_keys.key_for(tab)
        for bad in ("yes", 1, None, {"x": 1}):
            with pytest.raises(WebSocketDisconnect) as e:
                with client.websocket_connect(f"ws://localhost/ws/input?tab={tab}") as ws:
                    ws.send_text(json.dumps({"type": "auth", "key": key, "software_gl": bad}))
                    m = ws.receive_json()
                    assert m["type"] == "error" and "software_gl" in m["error"], m
                    ws.receive_json()
            assert e.value.code == 4401, bad
        assert session.software_gl is False
        with client.websocket_connect(f"ws://localhost/ws/input?tab={tab}") as ws:
            ws.send_text(json.dumps({"type": "auth", "key": key, "software_gl": True}))
            assert ws.receive_json()["type"] == "hello"
            assert session.software_gl is True
    finally:
        close_tab(cm, vws, session)
