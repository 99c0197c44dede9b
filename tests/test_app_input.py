"""Input messages, the input lease and the rate cap (app.session.input)."""

from __future__ import annotations

import json
import math

import pytest

from app.session.input import (LEASE_S, MAX_MESSAGE_BYTES, InputDevice, DeviceInput, InputLease, InputRejected,
                       Ping, Visibility, parse_input_message)
from app.session.rate_cap import RateCap


def msg(**kw) -> str:
    base = {"type": "input", "seq": 1, "t": 1000.0, "v": [0.5, -0.25], "grasp": False,
            "device": "gamepad"}
    base.update(kw)
    return json.dumps(base)


def test_valid_input_parses() -> None:
    m = parse_input_message(msg())
    assert isinstance(m, DeviceInput)
    assert m.u == (0.5, -0.25) and m.device is InputDevice.GAMEPAD and m.seq == 1
    assert isinstance(parse_input_message('{"type":"ping","seq":3,"t":1.5}'), Ping)
    v = parse_input_message('{"type":"visibility","seq":4,"t":2,"hidden":true}')
    assert isinstance(v, Visibility) and v.hidden


def test_enable_released_zeroes_the_command() -> None:
    m = parse_input_message(msg(v=[1.0, 0.0], grasp=True, enable=False))
    assert m.u == (0.0, 0.0) and not m.grasp


@pytest.mark.parametrize(
    ("raw", "needle"),
    [
        ("not json", "not valid JSON"),
        ("[1, 2]", "JSON object"),
        (msg(type="jump"), "type must be one of"),
        (msg(seq=-1), "seq"),
        (msg(seq=True), "seq"),
        (msg(seq=1.5), "seq"),
        (msg(v=[1.0]), "list of two numbers"),
        (msg(v="up"), "list of two numbers"),
        (msg(v=[0.9, 0.9]), "|v| must be <= 1"),
        (msg(v=["a", 0]), "v[0] must be a number"),
        (msg(grasp="yes"), "grasp must be true or false"),
        (msg(device="joystick9"), "device must be one of"),
        (msg(extra=1), "unknown field"),
        (msg(t=None), "t must be a number"),
        (msg().replace('"t": 1000.0', '"t": NaN'), "t must be finite"),
        (msg().replace("0.5, -0.25", "Infinity, 0"), "v[0] must be finite"),
        (json.dumps({"type": "visibility", "seq": 1, "t": 0}), "hidden is missing"),
        (json.dumps({"type": "input", "seq": 1, "v": [0, 0], "grasp": False,
                     "device": "keyboard"}), "t (client timestamp"),
    ],
)
def test_bad_messages_are_rejected_with_a_reason(raw: str, needle: str) -> None:
    with pytest.raises(InputRejected) as err:
        parse_input_message(raw)
    assert needle in str(err.value)


def test_oversized_message_is_rejected() -> None:
    raw = msg(device="x" * MAX_MESSAGE_BYTES)
    with pytest.raises(InputRejected, match="exceeds the 4096-byte cap"):
        parse_input_message(raw)


def test_lease_lapses_after_150_ms() -> None:
    lease = InputLease()
    assert lease.command(0.0).reason == "no input yet"
    assert lease.grant(parse_input_message(msg(seq=1)), 10.0)
    live = lease.command(10.0 + LEASE_S - 1e-6)
    assert live.live and live.u == (0.5, -0.25)
    stale = lease.command(10.0 + LEASE_S + 1e-6)
    assert not stale.live and stale.u == (0.0, 0.0) and stale.reason == "stale"
    assert math.isclose(stale.expired_at, 10.0 + LEASE_S)


def test_lease_ignores_out_of_order_and_revokes_on_hidden_and_disconnect() -> None:
    lease = InputLease()
    lease.grant(parse_input_message(msg(seq=5)), 1.0)
    assert not lease.grant(parse_input_message(msg(seq=4, v=[-1, 0])), 1.01)
    assert lease.command(1.02).u == (0.5, -0.25)
    lease.set_hidden(True, 1.03)
    c = lease.command(1.04)
    assert not c.live and c.reason == "hidden" and c.u == (0.0, 0.0)
    lease.set_hidden(False, 1.05)
    assert lease.command(1.06).live
    lease.disconnect(1.07)
    assert lease.command(1.08).reason == "disconnected"
    lease.connect()
    assert lease.command(1.09).reason == "no input yet"  # a new connection must send fresh input


def test_rate_cap_drops_a_flood_and_recovers() -> None:
    cap = RateCap(rate=100.0, burst=10.0)
    allowed = sum(cap.allow(0.0) for _ in range(50))
    assert allowed == 10 and cap.dropped == 40
    assert cap.allow(0.5)  # tokens refill with time
