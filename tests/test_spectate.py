"""Live spectating (issue 18) on a real server: a researcher watches a running session, read-only.

One study-mode uvicorn server on loopback (real SQLite, free play opened beside the study),
real viser, and real viser websocket clients speaking viser's wire protocol
(:mod:`app.web.viser_wire`) as the participant and as the spectator. What is checked: the
spectator's scene follows the arm as the participant's input moves it; the session counts no
input from the spectator and starts no second session; GUI messages the spectator sends (to its
own widgets, and forged with the participant's widget ids) change nothing of the participant's;
the researcher credential guards the routes (participant token, none, a wrong one); unknown
and ended sessions get a clear 404; a spectator of a session that ends is told so; a study
trial's method is hidden by default.
"""

from __future__ import annotations

import asyncio
import json
import threading
import time

import httpx
import msgspec
import numpy as np
import pytest
import websockets
from viser import _messages

from app.web.server import ServerSettings
from app.session.settings import SessionSettings
from app.study.settings import StudySettings
from app.web.viser_wire import SUBPROTOCOL, auth_message, camera_message_bytes, decode_frame, free_play_tab
from app.watch.spectate import MAX_SPECTATORS
from participants.study import CONSENT, StudyConfig
from tests.conftest import LiveServer, scaled
from tests.study_live_driver import Participant

CRED = "spectate-researcher-credential-01"
R = {"Authorization": f"Bearer {CRED}"}
WATCH = "/world/panda_link7"
METHOD_NAMES = ("IAGF-SA", '"NA"', '"SA"')


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    d = tmp_path_factory.mktemp("spectate")
    config = StudyConfig.shortened(seed=3, scenario_ids=("S2",), trial_timeout_s=60.0)
    settings = ServerSettings(
        session=SessionSettings(),
        study=StudySettings(db=str(d / "study.sqlite"), researcher_token=CRED,
                            output_dir=str(d / "out"), config=config, policy="analytic",
                            free_play=True))
    s = LiveServer(settings=settings).start()
    yield s
    s.stop()


#: app.web.viser_wire.decode_frame shares one zstd decompressor, which is not thread-safe: the
#: clients below decode on their own threads, one at a time.
_DECODE = threading.Lock()


class WireClient:
    """A viser websocket client on its own thread: collects every message the server sends,
    sends what :meth:`send` is given (msgpack-encoded viser messages)."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.messages: list[dict] = []
        self.closed: tuple[int, str] | None = None
        self._out: list[bytes] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=lambda: asyncio.run(self._go()), daemon=True)
        self._thread.start()

    async def _go(self) -> None:
        try:
            async with websockets.connect(self.url, subprotocols=[SUBPROTOCOL], max_size=None,
                                          compression=None) as ws:
                await ws.send(camera_message_bytes())
                while not self._stop.is_set():
                    while self._out:
                        await ws.send(self._out.pop(0))
                    try:
                        frame = await asyncio.wait_for(ws.recv(), 0.05)
                    except TimeoutError:
                        continue
                    if isinstance(frame, bytes):
                        with _DECODE:
                            msgs = decode_frame(frame)
                        self.messages.extend(msgs)
        except websockets.ConnectionClosed as e:
            self.closed = (e.rcvd.code if e.rcvd else 1006, e.rcvd.reason if e.rcvd else "")
        except Exception as e:  # a refused handshake
            self.closed = (0, repr(e))

    def send(self, msg) -> None:
        self._out.append(msgspec.msgpack.encode(msg.as_serializable_dict()))

    def has(self, name: str) -> bool:
        """Whether the scene node ``name`` reached this client (added or moved)."""
        return any(m.get("name") == name for m in list(self.messages))

    def positions(self, name: str) -> list[tuple]:
        return [tuple(m["position"]) for m in list(self.messages)
                if m.get("name") == name and "position" in m]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)


def wait_until(pred, timeout: float, what: str):
    deadline = time.monotonic() + scaled(timeout)
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


class FreePlayTab:
    """A participant's free-play tab: its viser client and its input websocket."""

    def __init__(self, server: LiveServer) -> None:
        self.tab, self.key = free_play_tab(server.url)
        ws = server.url.replace("http", "ws")
        self.viser = WireClient(f"{ws}/session/{self.tab}")
        self.session = wait_until(lambda: server.registry.get(self.tab), 30, "the session")
        self._ws = ws
        self.sent = 0

    def drive(self, v: tuple[float, float], seconds: float) -> None:
        async def go() -> None:
            async with websockets.connect(f"{self._ws}/ws/input?tab={self.tab}") as iws:
                await iws.send(auth_message(self.key))
                t_end = time.monotonic() + seconds
                while time.monotonic() < t_end:
                    self.sent += 1
                    await iws.send(json.dumps({"type": "input", "seq": self.sent, "t": time.time() * 1e3,
                                               "v": list(v), "grasp": False, "device": "gamepad"}))
                    await asyncio.sleep(1 / 60)
        asyncio.run(go())


def spectate(server: LiveServer, tab: str) -> tuple[str, WireClient]:
    r = httpx.post(f"{server.url}/study/api/researcher/live/{tab}/spectate", headers=R)
    assert r.status_code == 200, r.text
    url = r.json()["url"]
    return url, WireClient(server.url.replace("http", "ws") + url)


def test_the_routes_need_the_researcher_credential_and_name_unknown_sessions(server):
    base = server.url + "/study/api/researcher"
    created = httpx.post(base + "/participants", headers=R).json()
    as_participant = {"X-Participant-Token": created["token"]}
    tab = FreePlayTab(server)
    for headers in ({}, as_participant, {"Authorization": "Bearer " + "x" * 32},
                    {"Authorization": f"Bearer {created['token']}"}):
        assert httpx.get(base + "/live", headers=headers).status_code == 401
        r = httpx.post(f"{base}/live/{tab.tab}/spectate", headers=headers)
        assert r.status_code == 401, r.text
    assert tab.session.spectators == 0
    listed = httpx.get(base + "/live", headers=R).json()["sessions"]
    mine = [s for s in listed if s["id"] == tab.tab]
    assert mine and mine[0]["kind"] == "free play" and mine[0]["method"] == "IAGF-SA"
    r = httpx.post(f"{base}/live/{'u' * 22}/spectate", headers=R)
    assert r.status_code == 404 and "no running session" in r.json()["detail"]
    # an unknown, malformed or guessed live-view id: 404 page, websocket refused
    for sid in ("x" * 22, "../../etc", "short"):
        assert httpx.get(f"{server.url}/study/spectate/{sid}").status_code == 404
    probe = WireClient(server.url.replace("http", "ws") + "/study/spectate/" + "x" * 22)
    wait_until(lambda: probe.closed, 10, "the refusal")
    assert probe.closed[0] in (0, 1008)
    tab.viser.close()
    wait_until(lambda: not tab.session.alive, 20, "the session to end")
    r = httpx.post(f"{base}/live/{tab.tab}/spectate", headers=R)
    assert r.status_code == 404 and "has ended" in r.json()["detail"], r.text


def test_the_spectator_sees_the_arm_move_and_changes_nothing_of_the_participant(server):
    tab = FreePlayTab(server)
    session = tab.session
    wait_until(lambda: tab.viser.has(WATCH), 30, "the participant's scene")
    url, spec = spectate(server, tab.tab)
    sid = url.rsplit("/", 1)[-1]
    try:
        wait_until(lambda: spec.has(WATCH), 90, "the spectator's scene (its thread runs best-effort)")
        assert session.spectators == 1
        assert len([s for s in server.registry.live() if s.alive]) >= 1
        assert server.registry.get(tab.tab) is session  # the spectator started no session
        before = wait_until(lambda: httpx.get(f"{server.url}/study/spectate/{sid}/state").json()
                            ["spectators"][0].get("poses", {}).get("panda_link7"), 60, "its pose")
        tab.drive((0.0, 0.8), 1.5)  # the participant pushes the stick left
        moved = wait_until(lambda: [p for p in spec.positions(WATCH)
                                    if np.linalg.norm(np.subtract(p, before)) > 0.02],
                           60, "the spectator's arm to follow the participant's input")
        assert moved
        page = httpx.get(server.url + url)  # viser's bare client: no input script at all
        assert page.status_code == 200 and "iagf_input.js" not in page.text
        state = httpx.get(f"{server.url}/study/spectate/{sid}/state").json()
        assert state["alive"] and state["spectators"][0]["built"]
        assert "method **IAGF-SA**" in state["spectators"][0]["header"]  # free play shows it
        accepted = session.input_accepted
        assert accepted > 0

        # the spectator sends GUI changes: to each of its own widgets, and forged with the
        # participant panel's widget ids (method -> NA, overlay off, layout, restart)
        own = [m["uuid"] for m in list(spec.messages)
               if m.get("type") == "GuiCheckboxMessage" and "uuid" in m]
        assert own, "the spectator has its own overlay toggles"
        panel = session.view._panel
        forged = [(panel.method._impl.uuid, "NA")]
        forged += [(box._impl.uuid, False) for box in panel.toggles.values()]
        for uuid in own:
            spec.send(_messages.GuiUpdateMessage(uuid, {"value": False}))
        for uuid, value in forged:
            spec.send(_messages.GuiUpdateMessage(uuid, {"value": value}))
        spec.send(_messages.GuiUpdateMessage(forged[0][0], {"value": "SA"}))
        def own_flags() -> dict:
            return httpx.get(f"{server.url}/study/spectate/{sid}/state").json()["spectators"][0]["flags"]

        wait_until(lambda: not any(own_flags().values()), 60,
                   "the spectator's own toggles to take its messages")  # they arrived
        time.sleep(0.3)
        assert session.method == "IAGF-SA"
        assert all(session.view.flags.__dict__.values()), session.view.flags
        assert session.input_accepted == accepted  # no input from the spectator
        assert server.registry.get(tab.tab) is session and session.alive
        status = httpx.get(f"{server.url}/api/sessions/{tab.tab}", headers=R).json()
        assert status["spectators"] == 1 and status["method"] == "IAGF-SA"
    finally:
        spec.close()
        tab.viser.close()
    wait_until(lambda: not session.alive, 20, "the session to end")
    wait_until(lambda: session.spectators == 0, 30, "the spectator to leave")


def test_a_spectator_of_a_session_that_ends_is_told_so(server):
    tab = FreePlayTab(server)
    url, spec = spectate(server, tab.tab)
    sid = url.rsplit("/", 1)[-1]
    try:
        wait_until(lambda: spec.has(WATCH), 90, "the spectator's scene (its thread runs best-effort)")
        tab.viser.close()  # the participant closes the tab
        wait_until(lambda: any("has ended" in json.dumps(m, default=str) for m in list(spec.messages)), 60,
                   "the spectator to be told")
        state = httpx.get(f"{server.url}/study/spectate/{sid}/state").json()
        assert not state["alive"] and state["spectators"][0]["ended"] == "disconnected"
        page = httpx.get(server.url + url)
        assert page.status_code == 404 and "ended" in page.text
        late = WireClient(server.url.replace("http", "ws") + url)
        wait_until(lambda: late.closed, 10, "the late spectator's refusal")
    finally:
        spec.close()


def test_at_most_max_spectators_watch_one_session(server):
    tab = FreePlayTab(server)
    specs: list[WireClient] = []
    try:
        for i in range(MAX_SPECTATORS):
            _, spec = spectate(server, tab.tab)
            specs.append(spec)
            wait_until(lambda: tab.session.spectators == i + 1 and spec.has(WATCH), 90,
                       f"spectator {i + 1}")
        r = httpx.post(f"{server.url}/study/api/researcher/live/{tab.tab}/spectate", headers=R)
        extra = WireClient(server.url.replace("http", "ws") + r.json()["url"])
        closed = wait_until(lambda: extra.closed, 30, "the extra spectator's refusal")
        assert closed[0] in (0, 1013), closed
        assert tab.session.spectators == MAX_SPECTATORS
    finally:
        for spec in specs:
            spec.close()
        tab.viser.close()


def first_trial(server: LiveServer) -> tuple[dict, Participant, dict, dict]:
    """A new participant at their first trial, bound to a live session: (created, p, step, binding)."""
    created = httpx.post(server.url + "/study/api/researcher/participants", headers=R).json()
    p = Participant(server.url, created["token"])
    step = p.next()
    assert step["version"] == CONSENT.version
    p.call("POST", "/consent", json={"version": step["version"]})
    p.call("POST", "/phase/tutorial/done")
    step = p.call("POST", "/phase/practice/done").json()
    assert step["kind"] == "trial"
    return created, p, step, p.bind(step["index"])


def test_a_study_trial_is_watched_blind_by_default(server):
    base = server.url + "/study/api/researcher"
    created, p, step, b = first_trial(server)
    ws = server.url.replace("http", "ws")
    participant = WireClient(f"{ws}/study/session/{b['tab']}")
    spec = None
    try:
        session = wait_until(lambda: server.registry.get(b["tab"]), 30, "the trial's session")
        wait_until(lambda: participant.has(WATCH), 30, "the participant's scene")
        listed = {s["id"]: s for s in httpx.get(base + "/live", headers=R).json()["sessions"]}
        entry = listed[b["tab"]]
        assert entry["kind"] == "study" and entry["participant"] == created["code"]
        assert entry["method"] is None and entry["mode_label"] == step["mode_label"]
        url, spec = spectate(server, b["tab"])
        wait_until(lambda: spec.has(WATCH), 90, "the spectator's scene (its thread runs best-effort)")
        sid = url.rsplit("/", 1)[-1]
        view = httpx.get(f"{server.url}/study/spectate/{sid}/state").json()["spectators"][0]
        assert "hidden" in view["header"] and not view["method_visible"]
        assert view["overlay"]["fused"]["segments"] > 0  # the researcher's overlay is drawn
        texts = json.dumps([m for m in list(spec.messages) if m.get("type", "").startswith("Gui")], default=str)
        assert not any(n in texts for n in METHOD_NAMES), "the method name reached the spectator"
        assert session.spectators == 1
        # the participant's browser received nothing of the spectator's
        assert not any("Watching" in json.dumps(m, default=str) for m in list(participant.messages))
    finally:
        if spec is not None:
            spec.close()
        participant.close()
        p.close()


@pytest.fixture(scope="module")
def server_shows_method(tmp_path_factory):
    d = tmp_path_factory.mktemp("spectate-method")
    config = StudyConfig.shortened(seed=3, scenario_ids=("S2",), trial_timeout_s=60.0,
                                   spectator_sees_method=True)
    settings = ServerSettings(study=StudySettings(
        db=str(d / "study.sqlite"), researcher_token=CRED, output_dir=str(d / "out"),
        config=config, policy="analytic"))
    s = LiveServer(settings=settings).start()
    yield s
    s.stop()


def test_a_study_that_allows_it_shows_the_spectator_the_method(server_shows_method):
    server = server_shows_method
    created, p, step, b = first_trial(server)
    participant = WireClient(server.url.replace("http", "ws") + f"/study/session/{b['tab']}")
    spec = None
    try:
        wait_until(lambda: server.registry.get(b["tab"]), 30, "the trial's session")
        method = server.registry.get(b["tab"]).plan.method  # the session reports its mode label
        assert method == step["mode_label"]
        entry = next(s for s in httpx.get(server.url + "/study/api/researcher/live",
                                          headers=R).json()["sessions"] if s["id"] == b["tab"])
        assert entry["method"] in ("NA", "SA", "IAGF-SA")
        url, spec = spectate(server, b["tab"])
        sid = url.rsplit("/", 1)[-1]
        view = wait_until(lambda: [v for v in httpx.get(f"{server.url}/study/spectate/{sid}/state")
                                   .json()["spectators"] if v["built"]], 90, "the spectator's view")[0]
        assert view["method_visible"] and f"method **{entry['method']}**" in view["header"]
        # the participant's page still never learns it
        assert not any(f"**{entry['method']}**" in json.dumps(m, default=str)
                       for m in list(participant.messages))
    finally:
        if spec is not None:
            spec.close()
        participant.close()
        p.close()


def test_the_config_flag_is_a_boolean_kept_by_the_store_and_the_consent_says_so():
    from iagf.errors import IAGFError

    assert StudyConfig().spectator_sees_method is False
    shown = StudyConfig(spectator_sees_method=True)
    assert StudyConfig.from_json(shown.to_json()).spectator_sees_method is True
    old = json.loads(StudyConfig().to_json())
    del old["spectator_sees_method"]  # a study stored before the flag existed: hidden
    assert StudyConfig.from_json(json.dumps(old)).spectator_sees_method is False
    for bad in ("yes", 1, None):
        with pytest.raises(IAGFError, match="spectator_sees_method"):
            StudyConfig(spectator_sees_method=bad)
    assert "researcher may watch your session live" in CONSENT.text
