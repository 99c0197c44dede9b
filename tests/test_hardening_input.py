"""Bad input on the input websocket: hypothesis-generated messages (any JSON value, any text,
any bytes, near-valid messages with one field wrong) through :func:`app.session.input.parse_input_message`
— each is either a valid typed message or refused with :class:`InputRejected` naming what was
wrong, never another exception — and the same garbage through the real ``/ws/input`` of a live
session, which keeps working and stays error-free."""

from __future__ import annotations

import json
import math
import secrets
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.session.input import MAX_MESSAGE_BYTES, DeviceInput, InputRejected, parse_input_message
from app.web.server import ServerSettings, create_app
from app.web.viser_wire import SUBPROTOCOL, camera_message_bytes
from tests.conftest import input_auth

json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=20),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12)

VALID = {"type": "input", "seq": 1, "t": 1.0, "v": [0.1, -0.2], "grasp": False, "device": "gamepad"}


@st.composite
def near_valid(draw):
    """A valid input message with one field replaced, removed or added."""
    msg = dict(VALID)
    key = draw(st.sampled_from(sorted(VALID) + ["extra", "enable"]))
    action = draw(st.sampled_from(["replace", "remove"]))
    if action == "remove" and key in msg:
        del msg[key]
    else:
        msg[key] = draw(json_values)
    return json.dumps(msg, allow_nan=True)


messages = st.one_of(
    json_values.map(lambda v: json.dumps(v, allow_nan=True)),
    st.text(max_size=200), st.binary(max_size=200), near_valid(),
    st.integers(MAX_MESSAGE_BYTES - 10, MAX_MESSAGE_BYTES + 10).map(lambda n: '"' + "x" * n + '"'))


@settings(max_examples=600, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(raw=messages)
def test_the_parser_accepts_valid_or_refuses_clearly(raw):
    try:
        msg = parse_input_message(raw)
    except InputRejected as exc:
        assert str(exc)  # names what was wrong
        return
    if isinstance(msg, DeviceInput):
        assert all(math.isfinite(u) for u in msg.u) and math.hypot(*msg.u) <= 1.0 + 1e-12
    assert 0 <= msg.seq < 2**31 and math.isfinite(msg.t_client)


def _presses_grasp(raw) -> bool:
    """Whether ``raw`` is a valid input with the grasp button down: a grasp legitimately takes
    the arm from the operator for its duration (and a grasped item ends a free-play trial)."""
    try:
        msg = parse_input_message(raw)
    except InputRejected:
        return False
    return isinstance(msg, DeviceInput) and msg.grasp


@pytest.mark.filterwarnings("ignore::hypothesis.errors.NonInteractiveExampleWarning")
def test_garbage_on_a_live_input_websocket_changes_nothing() -> None:
    # near-valid garbage can be a valid grasp press; left out, so that "still steerable" below
    # tests the input path, not whether a random grasp happened to be running
    garbage = [raw for raw in (messages.example() for _ in range(150)) if not _presses_grasp(raw)]
    app = create_app(ServerSettings(session_wait_s=5.0, researcher_token="r" * 24),
                     with_view=False)
    with TestClient(app, base_url="http://localhost") as client:
        reg = client.app.state.iagf.registry
        tab = secrets.token_urlsafe(16)
        with client.websocket_connect(f"ws://localhost/session/{tab}", subprotocols=[SUBPROTOCOL]) as vws:
            vws.send_bytes(camera_message_bytes())
            deadline = time.monotonic() + 30
            while (s := reg.get(tab)) is None or s.snapshot() is None:
                assert time.monotonic() < deadline
                time.sleep(0.05)
            with client.websocket_connect(f"ws://localhost/ws/input?tab={tab}") as ws:
                ws.send_text(input_auth(client.app, tab))
                assert ws.receive_json()["type"] == "hello"
                for i, raw in enumerate(garbage):
                    (ws.send_bytes if isinstance(raw, bytes) else ws.send_text)(raw)
                    if i % 40 == 0:
                        time.sleep(0.25)  # stay under the rate cap: test validation, not the cap
                # garbage moved nothing that a valid message would not have moved
                accepted = s.input_accepted
                x0 = np.array(s.snapshot().x)  # where the garbage's valid commands left the arm
                seq = 2**31 - 100  # above any sequence number the garbage may have granted
                for _ in range(40):
                    seq += 1
                    ws.send_text(json.dumps(dict(VALID, seq=seq, t=time.time() * 1e3, v=[1.0, 0.0])))
                    time.sleep(1 / 60)
                deadline = time.monotonic() + 10
                while s.status()["applied_seq"] != seq and time.monotonic() < deadline:
                    time.sleep(0.02)
                st_ = s.status()
                assert st_["alive"] and st_["error"] is None and st_["applied_seq"] == seq
                assert s.input_accepted > accepted
                assert np.array(s.snapshot().x)[0] > x0[0]  # still steerable
            # close inside the block and wait for the end (the test client would otherwise
            # cancel the server's proxy handler while it is still closing)
            vws.close(1000)
            deadline = time.monotonic() + 10
            while s.alive and time.monotonic() < deadline:
                time.sleep(0.05)
            time.sleep(0.2)
