"""Security of the served app: the researcher credential on every researcher route, CORS as an
explicit list, websocket Origin checks, the HTTP body cap, participant tokens random and stored
hashed, no personal data in the storage schema, and no token or tab id in any server log line.

Real components: the app of ``create_app`` with the study router over a real SQLite file,
through FastAPI's TestClient, and (for the logs) real uvicorn on a loopback port.
"""

from __future__ import annotations

import hashlib
import json
import logging
import re
import secrets
import socket
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
import sqlalchemy as sa
from fastapi.routing import APIRoute, APIWebSocketRoute
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from app.study.compose import compose_study
from app.web.security import redact
from app.web.server import ServerSettings, create_app
from app.web.viser_wire import SUBPROTOCOL, camera_message_bytes
from tests.conftest import input_auth
from participants import storage
from participants.storage import StudyStore
from participants.study import StudyConfig

CRED = "researcher-" + secrets.token_hex(12)
R = {"Authorization": f"Bearer {CRED}"}

#: Routes anyone may call: the pages, static files, health; participant routes need their token.
PUBLIC = {"/", "/session/{tab}", "/static/{name}", "/healthz", "/study/", "/study/researcher",
          "/study/assets/{name}", "/openapi.json", "/docs", "/docs/oauth2-redirect", "/redoc"}
PARTICIPANT_PREFIX = "/study/api/me/"
#: Pages whose address is the capability (replay, spectating): an unguessable id that only a
#: credentialed route issues (these pages cannot send a Bearer header); an unknown id is a 404.
CAPABILITY = {"/study/replay/{rid}", "/study/replay/{rid}/state", "/study/spectate/{sid}",
              "/study/spectate/{sid}/state"}


def build_app(tmp_path: Path, *, token: str | None = CRED, **settings):
    store = StudyStore(tmp_path / "study.sqlite")
    api = create_app(ServerSettings(researcher_token=token, session_wait_s=0.5, **settings),
                     with_view=False)
    study = compose_study(store, researcher_token=CRED, output_dir=tmp_path / "out",
                          config=StudyConfig.shortened(seed=1), accept_client_trial_reports=True,
                          sessions=lambda: api.state.iagf.registry)
    api.include_router(study.router)
    return api, study, store


@pytest.fixture
def env(tmp_path):
    api, study, store = build_app(tmp_path)
    with TestClient(api, base_url="http://localhost") as c:
        yield c, api, study, store
    store.close()


def all_routes(routes) -> list:
    """Every route, also those inside included routers (FastAPI ≥ 0.16x nests them)."""
    out = []
    for r in routes:
        inner = getattr(r, "original_router", None)
        out.extend(all_routes(inner.routes) if inner is not None else [r])
    return out


def _concrete(path: str) -> str:
    return re.sub(r"\{[^}]+\}", lambda m: "0" if m.group(0) == "{index}" else "x" * 22, path)


def test_every_non_public_route_refuses_without_the_right_credential(env) -> None:
    client, api, *_ = env
    checked = []
    for route in all_routes(api.routes):
        if isinstance(route, APIWebSocketRoute) or not isinstance(route, APIRoute):
            continue
        if route.path in PUBLIC:
            continue
        if route.path in CAPABILITY:
            for headers in ({}, {"Authorization": "Bearer wrong-" + CRED}):
                assert client.get(_concrete(route.path), headers=headers).status_code == 404
            checked.append(route.path)
            continue
        for method in route.methods - {"HEAD"}:
            url = _concrete(route.path)
            for headers in ({}, {"Authorization": "Bearer wrong-" + CRED},
                            {"Authorization": CRED}, {"Authorization": "Basic " + CRED}):
                r = client.request(method, url, headers=headers, json={})
                if route.path.startswith(PARTICIPANT_PREFIX):
                    assert r.status_code == 401 and "participant token" in r.text, (method, url)
                else:
                    assert r.status_code == 401, (method, url, headers, r.status_code)
                    assert r.headers["www-authenticate"] == "Bearer"
            checked.append(route.path)
    assert {"/api/sessions", "/api/sessions/{tab}", "/study/api/researcher/participants",
            "/study/api/researcher/progress", "/study/api/researcher/export"} <= set(checked)
    # with the credential they answer
    assert client.get("/api/sessions", headers=R).status_code == 200
    assert client.get("/api/sessions/" + "x" * 22, headers=R).status_code == 404
    assert client.get("/study/api/researcher/progress", headers=R).status_code == 200


def test_no_credential_configured_means_researcher_session_routes_are_off(tmp_path) -> None:
    api, _, store = build_app(tmp_path, token=None)
    with TestClient(api, base_url="http://localhost") as c:
        r = c.get("/api/sessions", headers=R)
        assert r.status_code == 401 and "no researcher credential configured" in r.text
    store.close()
    with pytest.raises(ValueError, match="at least 16"):
        ServerSettings(researcher_token="short")


def test_cors_is_an_explicit_list_and_off_by_default(tmp_path) -> None:
    evil = {"Origin": "http://evil.example"}
    pre = {**evil, "Access-Control-Request-Method": "GET",
           "Access-Control-Request-Headers": "authorization"}
    api, _, store = build_app(tmp_path)
    with TestClient(api, base_url="http://localhost") as c:
        r = c.get("/healthz", headers=evil)
        assert r.status_code == 200 and "access-control-allow-origin" not in r.headers
        r = c.options("/api/sessions", headers=pre)
        assert "access-control-allow-origin" not in r.headers
    store.close()
    lab = "https://lab.example.org"
    api, _, store = build_app(tmp_path, cors_origins=(lab,))
    with TestClient(api, base_url="http://localhost") as c:
        r = c.get("/healthz", headers={"Origin": lab})
        assert r.headers["access-control-allow-origin"] == lab
        r = c.options("/api/sessions", headers={**pre, "Origin": lab})
        assert r.status_code == 200 and r.headers["access-control-allow-origin"] == lab
        assert "access-control-allow-origin" not in c.get("/healthz", headers=evil).headers
        assert "access-control-allow-origin" not in c.options("/api/sessions", headers=pre).headers
    store.close()
    with pytest.raises(ValueError, match="http"):
        ServerSettings(cors_origins=("*",))


@pytest.mark.parametrize("origin", ["http://evil.example", "null", "http://localhost:8081",
                                    "https://localhost.evil.example", "file://", "ws://localhost"])
def test_websockets_refuse_foreign_origins(env, origin: str) -> None:
    client, *_ = env
    tab = secrets.token_urlsafe(16)
    for path, proto in ((f"/ws/input?tab={tab}", None), (f"/session/{tab}", [SUBPROTOCOL])):
        with pytest.raises(WebSocketDisconnect) as e:
            with client.websocket_connect("ws://localhost" + path, subprotocols=proto,
                                          headers={"origin": origin}) as ws:
                ws.receive_text()
        assert e.value.code == 1008, (path, origin)


def test_websockets_accept_own_and_listed_origins(tmp_path) -> None:
    api, _, store = build_app(tmp_path, allowed_origins=("https://lab.example.org",))
    with TestClient(api, base_url="http://localhost") as c:
        for origin in ("http://localhost", "HTTP://LOCALHOST/", "https://lab.example.org"):
            tab = secrets.token_urlsafe(16)
            with c.websocket_connect(f"ws://localhost/ws/input?tab={tab}", headers={"origin": origin}) as ws:
                ws.send_text(input_auth(api, tab))
                m = ws.receive_json()  # accepted: the server answers (no session for this tab)
                assert m["type"] == "error" and "no session" in m["error"]
    store.close()


def test_http_bodies_over_the_cap_get_413_and_store_nothing(env) -> None:
    client, api, study, store = env
    tok = client.post("/study/api/researcher/participants", headers=R).json()["token"]
    h = {"X-Participant-Token": tok, "Content-Type": "application/json"}
    big = json.dumps({"version": "x" * 200_000})
    r = client.post("/study/api/me/consent", headers=h, content=big)
    assert r.status_code == 413 and "cap" in r.json()["detail"]

    def chunks():  # no Content-Length: the cap counts the body as it streams in
        for _ in range(100):
            yield b" " * 4096

    r = client.post("/study/api/me/consent", headers=h, content=chunks())
    assert r.status_code == 413
    r = client.post("/study/api/me/consent", headers={**h, "Content-Length": "abc"}, content=b"{}")
    assert r.status_code == 400
    assert client.get("/study/api/me/next", headers=h).json()["kind"] == "consent"


def test_participant_tokens_are_random_and_only_their_hash_is_stored(env, tmp_path) -> None:
    client, api, study, store = env
    made = [client.post("/study/api/researcher/participants", headers=R).json() for _ in range(5)]
    tokens = [m["token"] for m in made]
    assert len(set(tokens)) == 5
    for t in tokens:  # secrets.token_urlsafe(32): 43 url-safe characters, 256 bits
        assert re.fullmatch(r"[A-Za-z0-9_-]{43}", t)
    # distinct characters spread: not a counter or a timestamp
    assert len(set("".join(tokens))) > 40
    with store.engine.connect() as c:
        rows = c.execute(sa.select(storage.participants.c.token_sha256)).scalars().all()
    assert sorted(rows) == sorted(hashlib.sha256(t.encode()).hexdigest() for t in tokens)
    # the plain token is nowhere in the database files (main file and WAL)
    blob = b"".join(p.read_bytes() for p in tmp_path.glob("study.sqlite*"))
    assert blob and not any(t.encode() in blob for t in tokens)
    assert all(hashlib.sha256(t.encode()).hexdigest().encode() in blob for t in tokens)


PERSONAL = re.compile(r"name|mail|phone|address|birth|dob|gender|sex|age\b|^age|ip_?addr|"
                      r"user_?agent|location|city|country|nationality|ssn|passport", re.IGNORECASE)


def test_no_storage_field_holds_personal_data() -> None:
    columns = [(t.name, c.name) for t in storage.metadata.tables.values() for c in t.columns]
    assert len(columns) > 30
    personal = [tc for tc in columns if PERSONAL.search(tc[1])]
    assert personal == [], personal
    # the only identifiers: the pseudonymous code and the token's hash
    p = storage.metadata.tables["participants"]
    assert {"code", "token_sha256"} <= set(p.c.keys()) and "token" not in p.c.keys()


# ---------------------------------------------------------------------------------------------
# Logs: a real uvicorn server, a whole participant, a session with a tab id; every record the
# server side logged (access log included, at DEBUG) is checked for every secret.

class _Capture(logging.Handler):
    CLIENT_SIDE = ("httpx", "httpcore", "websockets.client", "hpack")

    def __init__(self) -> None:
        super().__init__(level=logging.DEBUG)
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        if record.name.startswith(self.CLIENT_SIDE):
            return
        text = record.getMessage()
        if record.exc_info:
            text += logging.Formatter().formatException(record.exc_info)
        self.lines.append(f"{record.name}: {text}")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_tokens_and_tab_ids_never_appear_in_server_logs(tmp_path) -> None:
    import uvicorn
    from websockets.sync.client import connect

    from tests.test_study_routes import run_participant

    cap = _Capture()
    root = logging.getLogger()
    old_level = root.level
    root.addHandler(cap)
    root.setLevel(logging.DEBUG)
    # An earlier uvicorn in this process (another test's server) may have applied uvicorn's
    # default logging config, which stops its loggers propagating: undo that for this test.
    uv = [logging.getLogger(n) for n in ("uvicorn", "uvicorn.error", "uvicorn.access")]
    uv_state = [(lg.propagate, lg.disabled, lg.level) for lg in uv]
    for lg in uv:
        lg.propagate, lg.disabled = True, False
        lg.setLevel(logging.DEBUG)
    api, study, store = build_app(tmp_path)
    port = _free_port()
    server = uvicorn.Server(uvicorn.Config(api, host="127.0.0.1", port=port, log_config=None,
                                           log_level="debug", access_log=True, lifespan="on"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    tab = secrets.token_urlsafe(16)
    tokens: list[str] = []
    try:
        deadline = time.monotonic() + 30
        while not server.started:
            assert time.monotonic() < deadline and thread.is_alive(), "server did not start"
            time.sleep(0.05)
        base = f"http://127.0.0.1:{port}"
        with httpx.Client(base_url=base, timeout=30) as http:
            made = http.post("/study/api/researcher/participants", headers=R).json()
            tokens.append(made["token"])
            assert http.get("/study/api/researcher/progress").status_code == 401
            assert http.get("/study/api/me/next",
                            headers={"X-Participant-Token": "guess-" + made["token"]}).status_code == 401
            # a participant's whole (shortened) protocol
            step = run_participant(http, study.service, made["token"], np.random.default_rng(2))
            assert step["kind"] == "done"
            # a browser-like session: viser through the proxy, input with the tab id
            with connect(f"ws://127.0.0.1:{port}/session/{tab}", subprotocols=[SUBPROTOCOL],
                         max_size=None) as vws:
                vws.send(camera_message_bytes())
                deadline = time.monotonic() + 30
                while http.get(f"/api/sessions/{tab}", headers=R).status_code != 200:
                    assert time.monotonic() < deadline
                    time.sleep(0.1)
                with connect(f"ws://127.0.0.1:{port}/ws/input?tab={tab}") as iws:
                    iws.send(input_auth(api, tab))
                    assert json.loads(iws.recv())["type"] == "hello"
                    iws.send(json.dumps({"type": "input", "seq": 1, "t": 1.0, "v": [0.5, 0],
                                         "grasp": False, "device": "gamepad"}))
                    iws.send("not json {")  # rejected: logged
                    iws.send(json.dumps({"type": "input", "seq": 2, "t": 1.0, "v": [9, 9],
                                         "grasp": False, "device": "gamepad"}))
                    time.sleep(0.5)
            deadline = time.monotonic() + 10
            while http.get(f"/api/sessions/{tab}", headers=R).json().get("ended_at") is None:
                assert time.monotonic() < deadline
                time.sleep(0.1)
    finally:
        server.should_exit = True
        thread.join(timeout=20)
        root.removeHandler(cap)
        root.setLevel(old_level)
        for lg, (prop, dis, lvl) in zip(uv, uv_state):
            lg.propagate, lg.disabled = prop, dis
            lg.setLevel(lvl)
        store.close()
    text = "\n".join(cap.lines)
    # the logs did record the traffic (else this test could not fail) ...
    assert "/study/api/me/next" in text and "/study/api/researcher/participants" in text
    assert "WebSocket /ws/input" in text and "session " in text and "ended" in text
    assert "input rejected" in text
    # ... and no secret
    for secret in (*tokens, CRED, tab, tab[:12]):
        assert secret not in text, f"{secret[:4]}… leaked into the logs"
    assert hashlib.sha256(tokens[0].encode()).hexdigest() not in text


def test_redact_covers_the_shapes_a_secret_takes() -> None:
    tab, tok = secrets.token_urlsafe(16), secrets.token_urlsafe(32)
    lines = [f'127.0.0.1:5 - "GET /session/{tab} HTTP/1.1" 200',
             f'"WebSocket /ws/input?tab={tab}" [accepted]',
             f"link /study/#t={tok}", f"Authorization: Bearer {CRED}",
             f"headers {{'X-Participant-Token': '{tok}'}}", f"/ws/input?x=1&tab={tab}&y=2"]
    for line in lines:
        clean = redact(line)
        assert tab not in clean and tok not in clean and CRED not in clean, clean
