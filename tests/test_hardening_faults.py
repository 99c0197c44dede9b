"""Faults: a crash inside one session's control loop ends that session cleanly, tells its page,
and leaves the other sessions running — for an exception in the engine and for the hard death
(SIGKILL, as a segfault in MuJoCo would be) of a session's loop process.

Real app (``create_app``), real viser behind the proxy, real MuJoCo arms, real loop processes.
The fault is injected through the real path a researcher uses: switching the method (the
panel's ``request_method``) to one whose engine fails after a few hundred ticks.
"""

from __future__ import annotations

import json
import os
import secrets
import signal
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.web.server import ServerSettings, create_app
from app.session.settings import SessionSettings
from app.session.trial_engine import TrialEngine
from app.web.viser_wire import SUBPROTOCOL, camera_message_bytes
from tests.conftest import input_auth

FAULT_AFTER_TICKS = 300


class FaultyEngine(TrialEngine):
    """The session's real engine, failing in its ``FAULT_AFTER_TICKS``-th tick (an injected fault)."""

    def __init__(self, method: str) -> None:
        super().__init__(method)
        self.ticks = 0

    def tick(self) -> None:
        self.ticks += 1
        if self.ticks == FAULT_AFTER_TICKS:
            raise FloatingPointError("injected fault: the simulation state became non-finite")
        super().tick()


def engine_with_a_faulty_method(method: str):
    """Module-level (picklable) factory: "SA" gets the faulty engine, the others the real one."""
    return FaultyEngine(method) if method == "SA" else TrialEngine(method)


def _app(isolation: str):
    return create_app(ServerSettings(session_wait_s=5.0,
                                     session=SessionSettings(isolation=isolation)),
                      make_engine=engine_with_a_faulty_method, with_view=False)


def _wait(pred, timeout=20.0, what="condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


class Tab:
    """One browser-like tab over TestClient: the viser websocket and the input websocket."""

    def __init__(self, client: TestClient, registry) -> None:
        self.id = secrets.token_urlsafe(16)
        self._viser_cm = client.websocket_connect(f"ws://localhost/session/{self.id}", subprotocols=[SUBPROTOCOL])
        self.viser = self._viser_cm.__enter__()
        self.viser.send_bytes(camera_message_bytes())
        self.session = _wait(lambda: (s := registry.get(self.id)) and s.snapshot() and s,
                             what="session")
        self._input_cm = client.websocket_connect(f"ws://localhost/ws/input?tab={self.id}")
        self.input = self._input_cm.__enter__()
        self.input.send_text(input_auth(client.app, self.id))
        assert self.input.receive_json()["type"] == "hello"
        self.seq = 0

    def push(self, v, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.seq += 1
            self.input.send_text(json.dumps({"type": "input", "seq": self.seq,
                                             "t": time.time() * 1e3, "v": v, "grasp": False,
                                             "device": "gamepad"}))
            time.sleep(1 / 60)

    def messages_until(self, kind: str, timeout: float = 20.0) -> list[dict]:
        got = []
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self.input.receive_json()
            got.append(m)
            if m.get("type") == kind:
                return got
        raise AssertionError(f"no {kind!r} message; last: {got[-3:]}")

    def close(self) -> None:
        try:
            self.viser.close(1000)  # inside the block: the client must not cancel the proxy
            _wait(lambda: not self.session.alive, timeout=10, what="the session to end")
        except Exception:
            pass
        for cm in (self._input_cm, self._viser_cm):
            try:
                cm.__exit__(None, None, None)
            except Exception:
                pass


def _other_keeps_running(other: Tab) -> None:
    s = other.session
    t0, ticks0 = time.monotonic(), s.tick_stats().ticks
    x0 = np.array(s.snapshot().x)
    other.push([1.0, 0.0], 0.6)  # +x
    assert s.alive and s.status()["error"] is None
    assert s.tick_stats().ticks - ticks0 > 100, "the other session's loop stopped ticking"
    assert time.monotonic() - t0 > 0.5
    _wait(lambda: np.array(s.snapshot().x)[0] - x0[0] > 0.01, what="the other arm to move")


@pytest.mark.parametrize("isolation", ["process", "thread"])
def test_an_engine_exception_ends_only_its_session_and_tells_its_page(isolation: str) -> None:
    with TestClient(_app(isolation), base_url="http://localhost") as client:
        registry = client.app.state.iagf.registry
        a, b = Tab(client, registry), Tab(client, registry)
        try:
            assert a.session.isolation == isolation
            a.session.request_method("SA")  # the panel's method switch: the faulty engine
            got = a.messages_until("ended")
            errors = [m for m in got if m.get("type") == "error"]
            assert errors and errors[0]["fatal"] and "injected fault" in errors[0]["error"]
            assert got[-1] == {"type": "ended", "reason": "crashed"}
            ended = _wait(lambda: registry.find_ended(a.id), what="the ended summary")
            assert ended["end_reason"] == "crashed" and "injected fault" in ended["error"]
            _wait(lambda: registry.get(a.id) is None, what="the crashed session to leave")
            _other_keeps_running(b)
            assert [s.tab for s in registry.live()] == [b.id]
        finally:
            a.close()
            b.close()


def test_a_killed_loop_process_ends_only_its_session() -> None:
    with TestClient(_app("process"), base_url="http://localhost") as client:
        registry = client.app.state.iagf.registry
        a, b = Tab(client, registry), Tab(client, registry)
        try:
            assert a.session.pid and b.session.pid and a.session.pid != b.session.pid
            assert a.session.pid != os.getpid()
            os.kill(a.session.pid, signal.SIGKILL)  # as a segfault inside MuJoCo would
            got = a.messages_until("ended")
            errors = [m for m in got if m.get("type") == "error"]
            assert errors and "exited (code -9)" in errors[0]["error"]
            assert got[-1]["reason"] == "crashed"
            _other_keeps_running(b)
        finally:
            a.close()
            b.close()


def _pipes() -> int:
    n = 0
    for fd in os.listdir("/proc/self/fd"):
        try:
            n += os.readlink(f"/proc/self/fd/{fd}").startswith("pipe:")
        except OSError:
            pass
    return n


def test_ended_sessions_leave_no_pipe_of_their_loop_process() -> None:
    """Each process-isolated session's loop process is closed when it ends: a server that served
    many tabs holds no open file per ended session (``make soak`` saw one pipe per session)."""
    with TestClient(_app("process"), base_url="http://localhost") as client:
        registry = client.app.state.iagf.registry
        first = Tab(client, registry)  # warm-up: the fork server and the app's own pipes
        first.close()
        before = _pipes()
        for _ in range(4):
            tab = Tab(client, registry)
            assert tab.session.pid
            tab.close()
            assert not tab.session.alive
        assert _pipes() <= before + 1, (before, _pipes())
