"""Participants on real networks: the input lease behind a delaying, jittering, stalling proxy.

A real uvicorn server on 127.0.0.1 (free play, the loop in its own process); one browser-like
tab (:func:`benchmarks.network.drive_tab`: 60 Hz input with its measured round trip) whose input
websocket goes through :class:`tests.netproxy.NetProxy`. Asserted are counts and causality —
never how fast anything ran: a delayed stream keeps the lease live (no stale lapse while the
tab sends), a stall longer than the lease holds the arm and counts one lapse, then input
resumes and the arm moves again. Also: :class:`app.session.netstats.NetStats` and
:func:`app.session.netstats.quality` on hand-made arrivals, the proxy's order and delay on raw bytes,
and the optional ``rtt`` field of an input message.
"""

from __future__ import annotations

import asyncio
import math
import socket
import threading
import time

import numpy as np
import pytest

from app.session.input import DeviceInput, InputRejected, parse_input_message
from app.session.netstats import NETWORK_FIELDS, NetStats, quality
from app.web.server import ServerSettings
from benchmarks.network import drive_tab
from tests.conftest import LiveServer, scaled
from tests.netproxy import NetProxy

CRED = "network-researcher-credential-0123"


# ---------------------------------------------------------------- the proxy itself, on bytes
def _echo_server() -> tuple[socket.socket, int]:
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)

    def serve():
        conn, _ = srv.accept()
        with conn:
            while data := conn.recv(65536):
                conn.sendall(data)

    threading.Thread(target=serve, daemon=True).start()
    return srv, srv.getsockname()[1]


def test_the_proxy_delays_each_direction_and_keeps_the_order():
    srv, port = _echo_server()
    with srv, NetProxy(port, delay_s=0.05, jitter_s=0.03, seed=3) as proxy, \
            socket.create_connection(("127.0.0.1", proxy.port)) as c:
        sent, got = [], b""
        for k in range(40):  # 40 small writes, each its own chunk
            msg = f"<{k}>".encode()
            sent.append(msg)
            t0 = time.perf_counter()
            c.sendall(msg)
            if k == 0:
                first = c.recv(100)
                rtt = time.perf_counter() - t0
                got += first
            time.sleep(0.005)
        c.settimeout(scaled(10.0))
        while len(got) < len(b"".join(sent)):
            got += c.recv(65536)
    assert got == b"".join(sent)  # every byte, in order, despite ±30 ms of jitter
    assert rtt >= 2 * (0.05 - 0.03)  # each direction held at least delay − jitter (a lower bound)
    assert proxy.connections == 1 and proxy.chunks >= 2


def test_the_proxy_refuses_bad_settings():
    for kw in ({"delay_s": 0.01, "jitter_s": 0.02}, {"delay_s": -1.0}, {"stall_every_s": 0.0},
               {"stall_s": 11.0}, {"delay_s": 6.0, "jitter_s": 0.0}):
        with pytest.raises(ValueError):
            NetProxy(1, **kw)


# ---------------------------------------------------------------- statistics and the grade
def test_netstats_reports_gaps_round_trips_and_lapses():
    n = NetStats()
    n.reset(100.0)
    t, tc = 100.0, 5_000.0
    for k in range(61):  # 60 gaps of 1/60 s, one-way delay 70 ms then one 30 ms later
        n.arrival(t + 0.070 + (0.030 if k == 30 else 0.0), tc, rtt_ms=150.0 + k)
        t, tc = t + 1 / 60, tc + 1e3 / 60
    n.lapse(102.0, "stale")
    n.lapse(102.1, "stale")  # already lapsed: not a second one
    n.resume(102.4)
    n.lapse(103.0, "hidden")
    s = n.summary(103.5)
    assert tuple(s) == NETWORK_FIELDS
    assert s["inputs"] == 61 and s["lapses"] == 2 and s["stale_lapses"] == 1
    assert math.isclose(s["held_s"], 0.4 + 0.5, abs_tol=1e-9)  # the open lapse counted to now
    assert math.isclose(s["inter_arrival_p50_ms"], 1e3 / 60, abs_tol=1e-3)
    assert math.isclose(s["inter_arrival_max_ms"], 1e3 / 60 + 30, abs_tol=1e-3)
    assert math.isclose(s["send_gap_max_ms"], 1e3 / 60, abs_tol=1e-3)
    assert 0.0 <= s["owd_var_p95_ms"] <= 30.0 + 1e-6
    assert s["rtt_p50_ms"] == 180.0 and s["rtt_p95_ms"] == pytest.approx(207.0)
    n.reset(200.0)  # a new window: nothing of the old one
    e = n.summary(200.0)
    assert e["inputs"] == 0 and e["lapses"] == 0 and e["rtt_p50_ms"] is None and e["held_s"] == 0.0


def test_a_lapse_in_progress_at_a_reset_is_held_time_of_the_new_window_not_a_new_lapse():
    n = NetStats()
    n.lapse(10.0, "stale")
    n.reset(11.0)
    n.resume(11.25)
    s = n.summary(12.0)
    assert s["lapses"] == 0 and s["held_s"] == pytest.approx(0.25)


@pytest.mark.parametrize(("rtt", "lapses", "grade"), [
    (None, 0.0, "good"), (40.0, 0.0, "good"), (200.0, 0.0, "good"), (200.1, 0.0, "fair"),
    (150.0, 0.5, "fair"), (399.0, 2.0, "fair"), (400.0, 0.0, "poor"), (100.0, 2.5, "poor"),
    (math.nan, 0.0, "good")])
def test_quality_grades_round_trip_and_lapses(rtt, lapses, grade):
    assert quality(rtt, lapses) == grade


def _input(**extra) -> str:
    import json

    return json.dumps({"type": "input", "seq": 1, "t": 1.0, "v": [0.1, 0.0], "grasp": False,
                       "device": "gamepad", **extra})


def test_an_input_may_carry_the_pages_round_trip_and_a_bad_one_is_refused():
    assert parse_input_message(_input()).rtt_ms is None
    assert parse_input_message(_input(rtt=153.5)).rtt_ms == 153.5
    assert parse_input_message(_input(rtt=0)).rtt_ms == 0.0
    for bad in (-1, 60_001, "150", True, None, [150]):
        with pytest.raises(InputRejected, match="rtt"):
            parse_input_message(_input(rtt=bad))
    with pytest.raises(InputRejected, match="rtt"):
        parse_input_message('{"type": "input", "seq": 1, "t": 1, "v": [0, 0], "grasp": false, '
                            '"device": "gamepad", "rtt": NaN}')
    assert isinstance(parse_input_message(_input(rtt=1.0)), DeviceInput)


# ---------------------------------------------------------------- the lease through the proxy
@pytest.fixture(scope="module")
def server():
    s = LiveServer(settings=ServerSettings(researcher_token=CRED)).start()
    yield s
    s.stop()


def _by_cause(run, proxy, delay_s, jitter_s) -> dict[str, list[dict]]:
    """The run's stale lapses by cause (:meth:`benchmarks.network.TabRun.cause`): the network's,
    or this busy host's (the test process not sending, the proxy writing late, the server not
    reading) — the suite shares 2 cores, and a host stall is not what these tests are about."""
    out: dict[str, list[dict]] = {"network": [], "client": [], "proxy": [], "server": []}
    for e in run.stale_lapses():
        out[run.cause(e, delay_s, jitter_s, proxy.delivered_up)].append(e)
    return out


def test_a_75ms_jittered_stream_keeps_the_lease_live(server):
    """75 ms one-way ± 15 ms (a 150 ms round trip): 300 inputs at 60 Hz, and the network causes
    no stale lapse (any lapse there is has the host as its cause: see :func:`_by_cause`)."""
    with NetProxy(server.port, delay_s=0.075, jitter_s=0.015, seed=11) as proxy:
        run = asyncio.run(drive_tab(f"127.0.0.1:{server.port}", f"127.0.0.1:{proxy.port}", CRED,
                                    inputs=300))
    assert run.sent == 300
    causes = _by_cause(run, proxy, 0.075, 0.015)
    assert causes["network"] == [], causes
    assert run.rtt_ms and min(run.rtt_ms) >= 2 * (0.075 - 0.015) * 1e3  # it went through the delay


def test_a_stall_longer_than_the_lease_holds_the_arm_then_input_resumes(server):
    """A 600 ms stall of both directions after 120 inputs: the lease lapses (stale), the arm's
    velocity goes to ~0 while held, exactly one lapse is counted, and the inputs after the
    stall make the lease live and the arm move again."""
    held: list[dict] = []

    def during(st: dict) -> bool:
        lease, state = st.get("lease") or {}, st.get("state") or {}
        if lease.get("reason") == "stale" and state:
            held.append(st)
            return float(np.hypot(*state["x_dot"][:2])) < 0.01  # held: stop watching
        return False

    with NetProxy(server.port, delay_s=0.075, jitter_s=0.015, seed=12) as proxy:
        run = asyncio.run(drive_tab(f"127.0.0.1:{server.port}", f"127.0.0.1:{proxy.port}", CRED,
                                    inputs=360, stall=lambda: proxy.stall(0.6), stall_after=120,
                                    during_stall=during))
    assert held, "no status showed the lease stale during the stall"
    assert float(np.hypot(*held[-1]["state"]["x_dot"][:2])) < 0.01  # the arm held
    causes = _by_cause(run, proxy, 0.075, 0.015)
    stale = causes["network"]
    assert len(stale) == 1, causes  # the stall's (host stalls, if any, are named apart)
    ev = stale[0]
    # causality: the lapse is the lease's own rule (last input + 150 ms), observed after it
    assert ev["expired_at"] == pytest.approx(ev["last_input_at"] + 0.150)
    assert ev["observed_at"] >= ev["expired_at"]
    # and input resumed: the inputs after the stall were accepted and applied under a live lease
    st = run.final
    assert st["input_accepted"] >= 300 and st["lease"]["live"] is True
    x_held = held[-1]["state"]["x"]
    assert st["applied_seq"] > 120 + 30 and st["state"]["x"] != x_held  # moved after the stall


def test_the_loop_feeds_its_netstats_every_input_and_each_lapse():
    """The real loop (trial engine, 1 kHz clock): 100 inputs every 16 ticks, then none for 400
    ticks (a stall longer than the 150 ms lease), then 50 more: its NetStats counts 150 inputs,
    the lapses the loop itself recorded (at least the stall's), and time held after them; an
    engine with attach_network is handed it."""
    from app.session.loop import ControlLoop
    from app.session.messages import InputConnected, InputReading, StopLoop
    from app.session.trial_engine import make_trial_engine

    attached = []

    def make(method):
        eng = make_trial_engine(method)
        eng.attach_network = attached.append  # what a study trial's engine offers
        return eng

    loop = ControlLoop(make, "NA", physics_hz=1000.0, publish_hz=10.0, lease_s=0.15, max_speed=0.25)
    assert attached == [loop.net]
    calls, seq = [0], [0]

    def inbox():
        calls[0] += 1
        c, now = calls[0], time.perf_counter()
        if c == 1:
            return [InputConnected(now)]
        if c > 100 * 16 + 400 + 50 * 16:
            return [StopLoop(now)]
        if c % 16 or 100 * 16 < c <= 100 * 16 + 400:
            return []
        seq[0] += 1
        return [InputReading(DeviceInput(seq=seq[0], t_client=1000.0 + 16.0 * c, u=(0.3, 0.0),
                                         grasp=False, device="gamepad", rtt_ms=120.0), now)]

    loop.run(inbox=inbox, publish=lambda r: None, stopped=lambda: False)
    s = loop.net.summary(time.perf_counter())
    assert s["inputs"] == seq[0] == 150
    # the stall's lapse (and any a busy host adds, which the loop's own events show alike)
    stale = [e for e in loop.lease_events if e.reason == "stale"]
    assert s["lapses"] == len(loop.lease_events) >= 1 and s["stale_lapses"] == len(stale) >= 1
    assert s["held_s"] > 0.0
    assert s["rtt_p50_ms"] == 120.0
    assert s["send_gap_max_ms"] == pytest.approx(16.0 * 416)  # the page's own gap, in its clock
