"""The loop's typed messages (app.session.messages) and the two LoopHandle implementations
(app.session.handle): anything but a message is refused with a clear error and changes nothing."""

from __future__ import annotations

import pickle
import queue

import pytest

from app.session.clock import TickStats
from app.session.handle import LoopHandle, LoopOutputs, ProcessLoop, ThreadLoop
from app.session.input import DeviceInput, InputDevice
from app.session.loop import ControlLoop
from app.session.messages import (FROM_LOOP, TO_LOOP, EchoInputs, InputEcho, InputReading,
                                  LoopCrashed, LoopReady, StopLoop, SwitchMethod, UnknownMessage)
from app.session.session import Session
from app.session.settings import Isolation, SessionSettings
from app.session.trial_engine import make_trial_engine


def _outputs(calls: list) -> LoopOutputs:
    return LoopOutputs(ready=lambda m: calls.append(("ready", m)),
                       report=lambda r: calls.append(("report", r)),
                       echo=lambda s: calls.append(("echo", s)),
                       crashed=lambda e, d: calls.append(("crashed", e)))


@pytest.mark.parametrize("cls", [ThreadLoop, ProcessLoop])
def test_both_loop_handles_satisfy_the_protocol_and_refuse_what_is_no_message(cls):
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    handle = cls(make_trial_engine, inbox, _outputs([]), name="abcdef")
    assert isinstance(handle, LoopHandle)
    assert handle.pid is None and handle.tick_stats() == TickStats(0, 0, 0, 0.0, 0.0, 0.0)
    for bad in (("input", None, 0.0), "stop", InputEcho({})):
        with pytest.raises(UnknownMessage, match="unknown loop message"):
            handle.send(bad)
    assert inbox.empty()  # nothing was queued
    handle.send(EchoInputs(True, 1.0))
    assert inbox.get_nowait() == EchoInputs(True, 1.0)
    handle.stop()  # before start: nothing to join
    assert isinstance(inbox.get_nowait(), StopLoop)


def test_the_loop_refuses_an_unknown_message_and_changes_nothing():
    loop = ControlLoop(make_trial_engine, "SA", physics_hz=1000.0, publish_hz=40.0,
                       lease_s=0.15, max_speed=0.25)
    engine, lease = loop.engine, (loop.lease._seq, loop.lease._connected, loop.lease._hidden)
    for bad in (("method", "NA", 0.0), ("stop", None, 0.0), object()):
        with pytest.raises(UnknownMessage, match="takes InputReading"):
            loop.handle(bad)
    assert loop.engine is engine and loop.method == "SA" and loop.echo_inputs is False
    assert (loop.lease._seq, loop.lease._connected, loop.lease._hidden) == lease
    assert loop.input_accepted == 0
    loop.handle(SwitchMethod("NA", 0.0))  # a message of its own is applied
    assert loop.method == "NA" and loop.engine is not engine


def test_the_receiver_refuses_an_unknown_message_from_the_loop_process_and_changes_nothing():
    calls: list = []
    handle = ProcessLoop(make_trial_engine, queue.SimpleQueue(), _outputs(calls), name="abcdef")
    assert handle._take(("report", None)) is True  # the old tuple protocol: refused, logged
    assert handle._take(object()) is True
    assert calls == [] and handle.tick_stats() == TickStats(0, 0, 0, 0.0, 0.0, 0.0)
    st = TickStats(10, 1, 0, 1e-4, 2e-4, 3e-4)
    assert handle._take(st) is True  # percentiles from the stats, counts from the reports
    assert handle.tick_stats() == TickStats(0, 0, 0, 1e-4, 2e-4, 3e-4)
    assert handle._take(LoopReady("model")) is True and calls == [("ready", "model")]
    assert handle._take(LoopCrashed("boom", "tb")) is False and calls[-1] == ("crashed", "boom")


def test_a_session_refuses_an_unknown_input_message_and_queues_nothing():
    s = Session(tab="m" * 22, client=None, make_engine=make_trial_engine, make_view=None,
                settings=SessionSettings(isolation="thread"), method="SA")
    assert s.isolation is Isolation.THREAD and isinstance(s.loop, ThreadLoop)
    with pytest.raises(UnknownMessage):
        s.submit({"type": "input"}, 0.0)  # type: ignore[arg-type]
    assert s._inbox.empty()
    reading = DeviceInput(seq=1, t_client=5.0, u=(0.1, 0.0), grasp=False,
                          device=InputDevice.GAMEPAD)
    assert s.submit(reading, 2.0) is True
    assert s._inbox.get_nowait() == InputReading(reading, 2.0)


def test_every_message_pickles_small_and_equal():
    reading = DeviceInput(seq=1, t_client=5.0, u=(0.1, 0.0), grasp=False,
                          device=InputDevice.GAMEPAD)
    for msg in (InputReading(reading, 1.0), EchoInputs(True, 1.0), StopLoop(2.0),
                InputEcho({"type": "state"}), LoopCrashed("e", "tb"),
                TickStats(1, 0, 0, 0.0, 0.0, 0.0)):
        assert type(msg) in TO_LOOP + FROM_LOOP
        assert not hasattr(msg, "__dict__")  # slotted
        assert pickle.loads(pickle.dumps(msg)) == msg


def test_a_loop_process_refuses_what_is_no_message_on_its_pipe_and_keeps_running():
    import time

    s = Session(tab="p" * 22, client=None, make_engine=make_trial_engine, make_view=None,
                settings=SessionSettings(isolation="process"), method="SA")
    assert isinstance(s.loop, ProcessLoop) and isinstance(s.loop, LoopHandle)
    s.start()
    try:
        assert s.engine_model(timeout=60.0) is not None and s.pid is not None
        s.loop._conn.send(("input", None, 0.0))  # the old tuple protocol, past the handle's check
        s.loop._conn.send("stop")
        deadline = time.monotonic() + 30.0
        seq = 0
        while s.input_accepted < 3 and time.monotonic() < deadline:
            seq += 1
            s.submit(DeviceInput(seq=seq, t_client=float(seq), u=(0.2, 0.0), grasp=False,
                                 device=InputDevice.GAMEPAD), time.perf_counter())
            time.sleep(0.02)
        assert s.input_accepted >= 3  # still ticking, applying inputs
        assert s.status()["error"] is None and s.alive
    finally:
        s.close("test over")
    assert s.end_reason == "test over"
