"""The input path in 3-D (issue #19): a deflection of three components [u_x, u_y, u_z] through
the message parser, the input lease and the state message that tells the page the session's
mode (app.session.input, app.session.engine). Planar messages parse exactly as before."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from app.session.engine import Snapshot
from app.session.input import (LEASE_S, MAX_INPUT_DIMS, InputDevice, DeviceInput, InputLease, InputRejected,
                       parse_input_message)


def msg(**kw) -> str:
    base = {"type": "input", "seq": 1, "t": 1000.0, "v": [0.5, -0.25, 0.5], "grasp": False,
            "device": "gamepad"}
    base.update(kw)
    return json.dumps(base, allow_nan=True)


def test_a_three_component_deflection_parses_as_sent() -> None:
    m = parse_input_message(msg())
    assert isinstance(m, DeviceInput)
    assert m.u == (0.5, -0.25, 0.5) and m.device is InputDevice.GAMEPAD
    # the norm counts every component: (0.6, 0.6) alone is inside the disc, and so is
    # (0.6, 0.6, 0.5) (|v| = 0.985)
    assert parse_input_message(msg(v=[0.6, 0.6, 0.5])).u == (0.6, 0.6, 0.5)
    assert parse_input_message(msg(v=[0, 0, -1])).u == (0.0, 0.0, -1.0)


def test_a_planar_deflection_is_unchanged() -> None:
    m = parse_input_message(msg(v=[0.5, -0.25]))
    assert m.u == (0.5, -0.25) and len(m.u) == 2
    # a float's rounding past the unit circle is scaled back onto it, as before
    ux, uy = parse_input_message(msg(v=[0.6, 0.8000001])).u
    assert math.isclose(math.hypot(ux, uy), 1.0, rel_tol=0, abs_tol=1e-15)
    assert (ux, uy) == (0.6 / math.hypot(0.6, 0.8000001), 0.8000001 / math.hypot(0.6, 0.8000001))


def test_rounding_past_the_unit_sphere_is_scaled_back_onto_it() -> None:
    u = parse_input_message(msg(v=[0.6, 0.0, 0.8000001])).u
    assert len(u) == 3 and math.isclose(math.hypot(*u), 1.0, rel_tol=0, abs_tol=1e-15)


def test_the_dead_man_released_zeroes_all_three_components() -> None:
    m = parse_input_message(msg(v=[0.0, 0.0, 1.0], grasp=True, enable=False))
    assert m.u == (0.0, 0.0, 0.0) and not m.grasp


@pytest.mark.parametrize(
    ("v", "needle"),
    [
        ([0.1, 0.2, 0.3, 0.4], "list of two numbers [u_x, u_y] (or three"),
        ([], "list of two numbers"),
        ([0.1], "list of two numbers"),
        ([0.1, 0.2, float("nan")], "v[2] must be finite"),
        ([0.1, 0.2, float("inf")], "v[2] must be finite"),
        ([0.1, 0.2, -float("inf")], "v[2] must be finite"),
        ([0.1, 0.2, "up"], "v[2] must be a number, got str"),
        ([0.1, 0.2, True], "v[2] must be a number, got bool"),
        ([0.1, 0.2, None], "v[2] must be a number, got NoneType"),
        ([0.1, 0.2, 10**400], "v[2] must be finite"),
        ([0.6, 0.6, 0.6], "|v| must be <= 1 (a device deflection), got 1.039"),
        ([0.0, 0.0, 1.01], "|v| must be <= 1"),
    ],
)
def test_bad_three_component_input_is_refused_naming_it_and_changes_nothing(v, needle) -> None:
    lease = InputLease()
    assert lease.grant(parse_input_message(msg(seq=1, v=[0.0, 0.5, 0.5])), 10.0)
    before = lease.command(10.01)
    with pytest.raises(InputRejected) as err:
        lease.grant(parse_input_message(msg(seq=2, v=v)), 10.02)
    assert needle in str(err.value), str(err.value)
    # nothing changed: the earlier reading still holds, and seq 2 is still free
    assert lease.command(10.01) == before and before.u == (0.0, 0.5, 0.5) and before.seq == 1
    assert lease.grant(parse_input_message(msg(seq=2, v=[0.0, 0.0, -0.5])), 10.03)
    assert lease.command(10.04).u == (0.0, 0.0, -0.5)


def test_the_lease_carries_three_components_and_lapses_to_zero() -> None:
    lease = InputLease()
    lease.restrict(None)  # free play: 2 or 3 components
    assert lease.dims == MAX_INPUT_DIMS == 3
    assert lease.grant(parse_input_message(msg(seq=1, v=[0.0, 0.0, 1.0])), 10.0)
    live = lease.command(10.0 + LEASE_S - 1e-6)
    assert live.live and live.u == (0.0, 0.0, 1.0) and live.device is InputDevice.GAMEPAD
    stale = lease.command(10.0 + LEASE_S + 1e-6)
    assert not stale.live and stale.reason == "stale" and not any(stale.u)
    # a planar reading after a 3-D one: the lease hands out what came (the engine pads z)
    assert lease.grant(parse_input_message(msg(seq=2, v=[0.3, 0.0])), 11.0)
    assert lease.command(11.0).u == (0.3, 0.0)


def test_a_study_lease_is_planar_and_refuses_a_vertical_component() -> None:
    """A study trial is the paper's planar protocol: its restricted lease counts and refuses a
    3-component reading (the lease lapses, the arm holds) instead of handing its planar engine
    a command that engine cannot take."""
    lease = InputLease()
    lease.restrict(InputDevice.GAMEPAD, require_enable=True)
    assert lease.dims == 2
    assert lease.grant(parse_input_message(msg(seq=1, v=[0.5, 0.0], enable=True)), 10.0)
    before = lease.command(10.01)
    assert not lease.grant(parse_input_message(msg(seq=2, v=[0.5, 0.0, 0.5], enable=True)), 10.02)
    assert lease.wrong_dims == 1 and lease.wrong_device == 0
    assert lease.command(10.01) == before and before.u == (0.5, 0.0)
    assert lease.accepted[InputDevice.GAMEPAD] == 1
    # the study's dead-man rule still applies to planar readings
    assert lease.grant(parse_input_message(msg(seq=3, v=[0.5, 0.0])), 10.05)
    assert lease.deadman_released and lease.command(10.06).u == (0.0, 0.0)
    # a 3-D restricted lease (asked for explicitly) takes three, and its dead-man zeroes three
    lease.restrict(InputDevice.SPACEMOUSE, require_enable=True, dims=3)
    assert lease.grant(parse_input_message(msg(seq=4, v=[0.0, 0.0, 0.7], device="spacemouse")),
                       10.1)
    assert lease.command(10.11).u == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("dims", [1, 4, True, 2.5, "3"])
def test_restrict_refuses_a_bad_dims(dims) -> None:
    lease = InputLease()
    with pytest.raises(ValueError, match="takes 2 or 3"):
        lease.restrict(None, dims=dims)
    assert lease.dims == 3 and lease.only is None


# ------------------------------------------------------------------ the state message


def _snapshot(**kw) -> Snapshot:
    lease = InputLease()
    lease.grant(DeviceInput(seq=7, t_client=5.0, u=(0.0, 0.0, 0.8), grasp=False,
                            device=InputDevice.KEYBOARD), 1.0)
    base = dict(t=0.0, method="IAGF-SA", body_names=(), body_pos=np.zeros((0, 3)),
                body_quat=np.zeros((0, 4)), x=np.array([0.45, 0.0]), x_dot=np.zeros(2), z=0.2,
                v_h=np.zeros(2), goals=("A", "B", "C"), goal_pos=np.zeros((3, 2)),
                posterior=np.full(3, 1 / 3), g_star=None, C=0.0, beta=0.0, m=0.08,
                fields={"IntGF": None, "SinGF": None, "fused": None}, f_c=np.zeros(2),
                grasp=False, lease=lease.command(1.0))
    base.update(kw)
    return Snapshot(**base)


def test_the_state_message_tells_the_page_the_sessions_mode() -> None:
    planar = _snapshot()
    assert planar.dims == 2 and planar.input_feedback(t_echo=5.0)["dims"] == 2
    three = _snapshot(x=np.array([0.45, 0.0, 0.2]), x_dot=np.zeros(3), v_h=np.array([0, 0, 0.2]),
                      f_c=np.zeros(3), goal_pos=np.zeros((3, 3)), dims=3)
    fb = three.input_feedback(t_echo=5.0)
    assert fb["dims"] == 3 and fb["x"] == [0.45, 0.0, 0.2] and fb["v_h"] == [0.0, 0.0, 0.2]
    assert fb["resistance"] == 0.0  # no field yet: nothing to resist (and no error in 3-D)
    json.dumps(fb)  # what the socket sends


@pytest.mark.parametrize("dims", [1, 4, True, None])
def test_a_snapshot_refuses_a_bad_dims(dims) -> None:
    with pytest.raises(ValueError, match="Snapshot.dims must be 2 or 3"):
        _snapshot(dims=dims)


def test_the_resistance_reads_a_three_component_command() -> None:
    """Free play's rumble: d_h / (2·d1) of the passive fused field while v_h is non-zero —
    in 3-D the speed counts every component (a purely vertical command is a command)."""
    from iagf.field import FieldMode, intent_field

    # IntGF-D (C < C_th): the human lifts (v_h up), the robot intends down and away (v_r,I)
    field = intent_field([0.0, 0.0, 1.0], [0.6, 0.0, -0.8], C=0.3, C_th=0.6, d1=0.05)
    assert field.mode is FieldMode.PASSIVE and 0 < field.d_h < 2 * field.d1
    fields = {"IntGF": field, "SinGF": None, "fused": field}
    up = _snapshot(v_h=np.array([0.0, 0.0, 0.2]), fields=fields, dims=3)
    assert up.resistance == pytest.approx(field.d_h / (2 * field.d1))
    assert _snapshot(v_h=np.zeros(3), fields=fields, dims=3).resistance == 0.0
    # the same in the plane: a 2-component v_h
    flat = intent_field([0.0, 1.0], [0.6, -0.8], C=0.3, C_th=0.6, d1=0.05)
    planar = _snapshot(v_h=np.array([0.0, 0.1]), fields={"IntGF": flat, "SinGF": None, "fused": flat})
    assert planar.resistance == pytest.approx(flat.d_h / (2 * flat.d1))


# ------------------------------------------------------------------ through the real socket


def test_a_planar_session_takes_a_three_component_reading_as_its_plane_part() -> None:
    """What a 3-D page (or any client) sends to a planar free-play session over /ws/input: the
    lease grants it as sent, the planar engine uses (u_x, u_y) — the arm moves along x and its
    height holds — and a bad vertical component is refused with a message naming it, changing
    nothing (the session keeps the last good reading and stays alive)."""
    import secrets
    import time

    from fastapi.testclient import TestClient

    from app.web.server import ServerSettings, create_app
    from app.web.viser_wire import SUBPROTOCOL, camera_message_bytes
    from tests.conftest import input_auth

    app = create_app(ServerSettings(session_wait_s=5.0, researcher_token="r" * 24,
                                    default_method="NA"), with_view=False)
    with TestClient(app, base_url="http://localhost") as client:
        reg = client.app.state.iagf.registry
        tab = secrets.token_urlsafe(16)
        with client.websocket_connect(f"ws://localhost/session/{tab}",
                                      subprotocols=[SUBPROTOCOL]) as vws:
            vws.send_bytes(camera_message_bytes())
            deadline = time.monotonic() + 60
            while (s := reg.get(tab)) is None or s.snapshot() is None:
                assert time.monotonic() < deadline
                time.sleep(0.05)
            with client.websocket_connect(f"ws://localhost/ws/input?tab={tab}") as ws:
                ws.send_text(input_auth(client.app, tab))
                assert ws.receive_json()["type"] == "hello"
                snap0 = s.snapshot()
                assert snap0.dims == 2 and len(snap0.x) == 2
                x0, z0 = np.array(snap0.x), float(snap0.z)
                seq = 0
                for _ in range(40):  # 2/3 s of input at 60 Hz: along +x, and "up"
                    seq += 1
                    ws.send_text(msg(seq=seq, t=time.time() * 1e3, v=[0.6, 0.0, 0.8]))
                    time.sleep(1 / 60)
                # the lease as granted (read while the input is fresh: it lapses 150 ms after)
                deadline = time.monotonic() + 20
                while True:
                    st_ = s.status()
                    if st_["applied_seq"] == seq and st_["lease"]["live"]:
                        break
                    assert time.monotonic() < deadline, st_["lease"]
                    seq += 1
                    ws.send_text(msg(seq=seq, t=time.time() * 1e3, v=[0.6, 0.0, 0.8]))
                    time.sleep(1 / 60)
                assert st_["alive"] and st_["error"] is None
                assert st_["lease"]["u"] == [0.6, 0.0, 0.8]
                snap = s.snapshot()
                assert np.array(snap.x)[0] > x0[0] + 0.01  # moved along +x ...
                assert abs(float(snap.z) - z0) < 2e-3  # ... and its height held (planar)
                # bad vertical components: refused by name, nothing granted
                for v, needle in (([0.6, 0.0, float("nan")], "v[2] must be finite"),
                                  ([0.6, 0.6, 0.6], "|v| must be <= 1"),
                                  ([0.1, 0.0, 0.0, 0.0], "or three")):
                    ws.send_text(msg(seq=seq + 1, t=time.time() * 1e3, v=v))
                    while (reply := ws.receive_json())["type"] != "error":
                        pass
                    assert needle in reply["error"], reply
                st_ = s.status()
                assert st_["applied_seq"] == seq and st_["alive"] and st_["error"] is None
            vws.close(1000)
            deadline = time.monotonic() + 10
            while s.alive and time.monotonic() < deadline:
                time.sleep(0.05)
            time.sleep(0.2)
