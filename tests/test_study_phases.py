"""The live tutorial and practice (app.study.phases) on the real pipeline: a scripted participant
steers the real MuJoCo arm (analytic policies) through the tutorial; its steps complete only as
the server judges them from the simulation, the phase can be ended only then, and every step is
an event in the real SQLite store. Practice trials run under the participant's blind mode labels,
end with an outcome, and are not study trials."""

from __future__ import annotations

import time

import numpy as np
import pytest

from participants.storage import Conflict, StudyStore
from participants.study import StudyConfig
from participants.study_service import StudyService, practice_plan
from participants.tutorial import STEPS


@pytest.fixture
def env(tmp_path):
    from app.study.live import StudyLive

    store = StudyStore(tmp_path / "study.sqlite")
    config = StudyConfig.shortened(seed=1, devices=("joystick",), scenario_ids=("S1",),
                                   trial_timeout_s=1.5, guided_phases=True)
    service = StudyService.open(store, config, recordings_dir=tmp_path / "rec")
    p, _ = service.create_participant()
    service.consent(p, config.consent.version)
    live = StudyLive(service, policy="analytic")
    yield service, live, p, store
    store.close()


def wait_for(cond, timeout=30.0):
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.01)


def engine_for(live, p):
    b = live.phases.bind(p, live.service.next_step(p)["kind"])
    plan = live.plan_for(b.tab)  # the session registry's call
    engine = plan.make_engine(plan.method)
    live.phases.go(p, b.tab)
    return b, plan, engine


def drive(engine, target_of, *, max_s=60.0, grasp_when_near=True):
    """Steer toward target_of(engine) [m] at up to 0.2 m/s; grasp when over it and slow."""
    grasp = False
    for k in range(int(max_s * 1000)):
        tr = engine.trial
        goal = target_of(engine)
        if goal is None:
            engine.command(np.zeros(2), False)
        else:
            d = np.asarray(goal, dtype=float) - tr.arm.x[:2]
            v = d * 4.0
            n = np.linalg.norm(v)
            v = v if n <= 0.2 else v * 0.2 / n
            near = np.linalg.norm(d) < 0.006 and np.linalg.norm(tr.state.x_dot) < 0.02
            grasp = grasp_when_near and near and (k // 200) % 2 == 0
            engine.command(v if not near else np.zeros(2), grasp)
        engine.tick()
        yield k


def test_the_tutorial_steps_complete_only_when_done_and_gate_the_phase(env):
    service, live, p, store = env
    step = service.next_step(p)
    assert step["kind"] == "tutorial" and step["guided"] and not step["complete"]
    with pytest.raises(Conflict, match="not complete"):
        service.phase_done(p, "tutorial")
    b, plan, engine = engine_for(live, p)
    assert plan.method == "Tutorial" and "NA" not in str(b.public())
    done_at = {}

    def target(e):
        s = e.public_state()
        now = next((x["id"] for x in s["steps"] if x["now"]), None)
        goals = e.trial.goal_positions
        if now is None:
            return None
        if now == "steer":
            return goals["C"]  # steer somewhere (not yet grasping: grasp is a later step)
        if now == "stop":
            return None  # let go
        if now == "grasp":
            return goals["B"]
        return goals[e.trial.target]  # the switch part: the named item

    for k in drive(engine, target, max_s=90.0):
        s = engine.public_state()
        for x in s["steps"]:
            if x["done"] and x["id"] not in done_at:
                done_at[x["id"]] = (k, s["t"])
        if s["complete"]:
            break
        if k == 50:
            # before anything was done no step is checked, and the page cannot end the phase
            assert [x["done"] for x in s["steps"]] == [False] * 4
    assert list(done_at) == list(STEPS)  # each in order
    assert engine.progress.complete and engine.public_state()["prompts"], "a switch prompt was heard"
    wait_for(lambda: b.state == "committed")
    ev = [e["data"]["step"] for e in store.events_of(p.id, "tutorial_step")]
    assert ev == list(STEPS) and len(store.events_of(p.id, "tutorial_start")) == 1
    assert service.next_step(p)["complete"] is True
    service.phase_done(p, "tutorial")
    assert service.next_step(p)["kind"] == "practice"
    engine.close()


def test_practice_trials_use_blind_labels_give_outcomes_and_gate_the_phase(env):
    service, live, p, store = env
    service.store.add_event("tutorial_complete", participant_id=p.id, data={})
    service.phase_done(p, "tutorial")
    step = service.next_step(p)
    plan_items = practice_plan(service.config, p.ordinal)
    assert step["kind"] == "practice" and step["items"] == [dict(i, done=False, outcome=None) for i in plan_items]
    assert [i["mode_label"] for i in plan_items] == ["Mode 1", "Mode 2", "Mode 3"]
    for n in range(len(plan_items)):
        with pytest.raises(Conflict, match="not complete"):
            service.phase_done(p, "practice")
        b, plan, engine = engine_for(live, p)
        pub = b.public()
        assert pub["mode_label"] == f"Mode {n + 1}" and plan.method == pub["mode_label"]
        assert not any(m in str(pub) for m in ("IAGF", "'NA'", "'SA'"))
        for _ in drive(engine, lambda e: None, max_s=5.0):  # the participant does nothing
            if engine.public_state()["done"]:
                break
        s = engine.public_state()
        assert s["outcome"] == "timeout" and s["result"]["status"] == "timeout"
        assert s["t"] == pytest.approx(1.5, abs=2e-3)
        wait_for(lambda: b.state == "committed")
        engine.close()
    step = service.next_step(p)
    assert step["complete"] and all(i["done"] and i["outcome"] == "timeout" for i in step["items"])
    assert store.trials(p.id) and all(t.status == "pending" for t in store.trials(p.id))  # not study trials
    service.phase_done(p, "practice")
    assert service.next_step(p)["kind"] == "trial"


def test_bad_phase_requests_change_nothing(env):
    from participants.storage import NotFound

    service, live, p, store = env
    with pytest.raises(NotFound, match="unknown phase 'lunch'"):
        live.phases.bind(p, "lunch")
    with pytest.raises(Conflict, match="no live practice is due now"):
        live.phases.bind(p, "practice")  # the tutorial is next
    assert live.phases._by_tab == {} and store.events_of(p.id, "tutorial_start") == []
    b = live.phases.bind(p, "tutorial")
    with pytest.raises(Conflict, match="cannot start"):
        live.phases.go(p, b.tab)  # its scene is not connected yet
    other, _ = service.create_participant()
    assert live.phases.binding_of(other, b.tab) is None  # another participant's tab is not theirs
    newer = live.phases.bind(p, "tutorial")  # a second tab: the newer attempt takes over
    assert b.state == "abandoned" and newer.state == "waiting"


def test_practice_and_tutorial_drive_with_their_one_device_only(env):
    """A practice trial restricts the loop's real InputLease to its block's device, as a
    scheduled trial does; the tutorial to the participant's first block's device. The phase
    page hands the same device and the study's settings to the page (data-study-input)."""
    from app.session.input import InputDevice, DeviceInput, InputLease, input_device_for
    from app.study.live_routes import study_input_attr

    service, live, p, store = env
    for phase in ("tutorial", "practice"):
        if phase == "practice":
            service.store.add_event("tutorial_complete", participant_id=p.id, data={})
            service.phase_done(p, "tutorial")
        b, plan, engine = engine_for(live, p)
        lease = InputLease()
        engine.attach_input(lease)
        device = input_device_for(b.item["device"])
        assert device is InputDevice.GAMEPAD  # the study's one device here is the joystick
        other = DeviceInput(seq=1, t_client=0.0, u=(0.5, 0.0), grasp=False, device=InputDevice.KEYBOARD)
        assert not lease.grant(other, 0.0) and lease.wrong_device == 1
        own = DeviceInput(seq=2, t_client=0.0, u=(0.5, 0.0), grasp=False, device=device)
        assert lease.grant(own, 0.0)
        assert '"device": "gamepad"' in study_input_attr(service.config, b.item["device"])
        engine.close()
