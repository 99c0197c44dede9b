"""Fair pauses: a hidden tab or a lost input connection pauses a running study trial — the
simulation is not stepped, so trial time, the timeout and the metrics exclude the pause — until
the participant continues; each pause is recorded with its duration in the trial's MCAP file
and in the store's events.

Real parts: a real SQLite store and StudyService, the real StudyLive binding and
StudyTrialEngine (MuJoCo, analytic policies), driven by the real ControlLoop at 1 kHz in a
thread, fed the messages the input websocket would queue."""

from __future__ import annotations

import json
import queue
import threading
import time

import pytest

from app.session.input import LeasedCommand, parse_input_message
from app.session.loop import ControlLoop
from app.session.messages import InputConnected, InputReading, PageVisibility
from app.study.bindings import BindingState
from app.study.live import StudyLive
from app.study.trial_engine import PAUSE_STALE_S
from participants.recording import read_trial
from participants.storage import Conflict, StudyStore
from participants.study import StudyConfig
from participants.study_service import StudyService

TIMEOUT_S = 1.0


@pytest.fixture
def bound(tmp_path):
    store = StudyStore(tmp_path / "study.sqlite")
    config = StudyConfig.shortened(seed=3, devices=("joystick",), scenario_ids=("S1",),
                                   trial_timeout_s=TIMEOUT_S)
    service = StudyService.open(store, config, recordings_dir=tmp_path / "rec")
    p, _ = service.create_participant()
    service.consent(p, config.consent.version)
    service.phase_done(p, "tutorial")
    service.phase_done(p, "practice")
    live = StudyLive(service, policy="analytic")
    b = live.bind(p, 0)
    plan = live.plan_for(b.tab)
    yield live, p, b, plan, store
    store.close()


def _reading(seq: int) -> object:
    return parse_input_message(json.dumps({"type": "input", "seq": seq, "t": 1000.0 + seq,
                                           "v": [0.0, 0.0], "grasp": False, "device": "gamepad"}))


def wait_for(cond, timeout=60.0, what="condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return
        time.sleep(0.01)
    raise AssertionError(f"timed out waiting for {what}")


def test_a_hidden_tab_pauses_the_trial_clock_until_the_participant_continues(bound):
    live, p, b, plan, store = bound
    loop = ControlLoop(plan.make_engine, plan.method, physics_hz=1000.0, publish_hz=20.0,
                       lease_s=0.15, max_speed=0.25)
    engine = loop.engine
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    stop = threading.Event()
    hidden = threading.Event()
    states: list[dict] = []

    def drain():
        out = []
        while not inbox.empty():
            out.append(inbox.get())
        return out

    def feeder():  # the page: a reading every 10 ms while visible (iagf_input.js sends none hidden)
        seq = 0
        inbox.put(InputConnected(time.perf_counter()))
        while not stop.is_set():
            if not hidden.is_set():
                seq += 1
                inbox.put(InputReading(_reading(seq), time.perf_counter()))
            time.sleep(0.01)

    th = threading.Thread(target=loop.run, kwargs=dict(
        inbox=drain, publish=lambda r: states.append(r.snapshot.study), stopped=stop.is_set),
        daemon=True)
    fd = threading.Thread(target=feeder, daemon=True)
    th.start(), fd.start()
    try:
        wait_for(lambda: b.state == BindingState.READY, what="the binding to be ready")
        with pytest.raises(Conflict, match="not paused"):
            live.resume(p, b.tab)  # nothing to continue before the trial runs
        live.go(p, b.tab)
        t_go = time.perf_counter()
        wait_for(lambda: engine.trial.t >= 0.3, what="0.3 s of trial time")
        hidden.set()
        inbox.put(PageVisibility(True, time.perf_counter()))
        wait_for(lambda: engine.paused == "hidden", what="the pause")
        t_paused = engine.trial.t
        time.sleep(1.2)  # hidden for a while: the trial clock must not move
        assert engine.trial.t == t_paused and engine.trial.t < TIMEOUT_S
        assert b.state == BindingState.RUNNING
        wait_for(lambda: states and states[-1]["paused"] == "hidden", what="a published pause")
        # continuing while still hidden does not resume: the lease must be live again
        live.resume(p, b.tab)
        time.sleep(0.3)
        assert engine.paused == "hidden" and engine.trial.t == t_paused
        hidden.clear()
        inbox.put(PageVisibility(False, time.perf_counter()))
        wait_for(lambda: engine.paused is None, what="the resume")
        wait_for(lambda: b.state == BindingState.COMMITTED, what="the commit")
        wall = time.perf_counter() - t_go
    finally:
        stop.set()
        th.join(10), fd.join(10)
    # the timeout was charged in trial time only: 1 s, though the trial lasted > 1 s + the pause
    (t_p, reason, dur), = engine.pauses
    assert reason == "hidden" and t_p == pytest.approx(t_paused) and dur >= 1.4
    assert b.result["status"] == "timeout" and b.result["duration_s"] == pytest.approx(TIMEOUT_S, abs=2e-3)
    assert wall >= TIMEOUT_S + dur
    row = store.trials(p.id)[0]
    assert row.duration_s == pytest.approx(TIMEOUT_S, abs=2e-3)
    rec = read_trial(row.mcap_path)
    pauses = [e for e in rec.events if e["kind"] == "pause"]
    assert len(pauses) == 1 and pauses[0]["data"]["detail"] == "hidden"
    assert pauses[0]["data"]["duration_s"] == pytest.approx(dur, abs=1e-3)
    assert pauses[0]["t"] == pytest.approx(t_paused)
    ev = store.frames(live.service.study_id)["events"]
    stored = ev[ev.kind == "trial_pause"]
    assert len(stored) == 1 and stored.iloc[0]["trial_idx"] == 0
    assert stored.iloc[0]["data"]["duration_s"] == pytest.approx(dur, abs=1e-3)
    # the recorded time series has no gap and no time during the pause: steps stay 1 policy period
    t = rec.series["t"] if isinstance(rec.series, dict) else rec.series.t
    import numpy as np

    steps = np.diff(np.asarray(t))
    assert steps.max() == pytest.approx(steps.min(), abs=1e-6)


@pytest.mark.parametrize("reason,stale_for,pauses", [
    ("disconnected", 0.0, True), ("hidden", 0.0, True), ("stale", PAUSE_STALE_S + 0.01, True),
    ("stale", PAUSE_STALE_S * 0.5, False), ("no input yet", 5.0, False)])
def test_which_lapses_pause(bound, reason, stale_for, pauses):
    live, p, b, plan, store = bound
    engine = plan.make_engine(plan.method)
    b.state = BindingState.READY
    live.go(p, b.tab)
    engine.tick()  # starts the trial clock
    now = 100.0
    cmd = LeasedCommand((0.0, 0.0), False, False, reason, 3, 1.0, now - stale_for)
    engine.lease_changed(cmd, now)
    assert (engine.paused == reason) is pauses
    t0 = engine.trial.t
    for _ in range(20):
        engine.tick()
    assert (engine.trial.t == t0) is pauses
    assert engine.public_state()["paused"] == (reason if pauses else None)
    engine.abandon("test over")


def test_a_stale_pause_resumes_by_itself_unless_the_page_was_hidden_meanwhile(bound):
    live, p, b, plan, store = bound
    engine = plan.make_engine(plan.method)
    b.state = BindingState.READY
    live.go(p, b.tab)
    engine.tick()
    now = 100.0
    stale = LeasedCommand((0.0, 0.0), False, False, "stale", 3, 1.0, now - PAUSE_STALE_S - 0.01)
    live_cmd = LeasedCommand((0.0, 0.0), False, True, "live", 4, 2.0, None)
    engine.lease_changed(stale, now)
    assert engine.paused == "stale"
    engine.tick()
    t0 = engine.trial.t
    engine.lease_changed(live_cmd, now + 1.0)  # inputs arrive again: no click needed
    engine.tick()
    assert engine.paused is None and engine.trial.t > t0 and engine.pauses[-1][1] == "stale"
    # stale, then hidden while paused: it now waits for the participant to continue
    engine.lease_changed(stale, now + 5.0)
    engine.lease_changed(LeasedCommand((0.0, 0.0), False, False, "hidden", 4, 2.0, now), now + 5.1)
    assert engine.paused == "hidden"
    engine.lease_changed(live_cmd, now + 6.0)
    t1 = engine.trial.t
    engine.tick()
    assert engine.paused == "hidden" and engine.trial.t == t1
    live.resume(p, b.tab)
    engine.tick()
    assert engine.paused is None and engine.trial.t > t1
    engine.abandon("test over")
