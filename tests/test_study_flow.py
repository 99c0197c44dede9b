"""The study's flow between blocks (HTTP API, FastAPI TestClient, real SQLite file): with
``StudyConfig.breaks`` a break screen comes after the questionnaires of a device block and
before the next block's first trial; the participant ends it, once, and it is recorded."""

from __future__ import annotations

import math

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from app.study.compose import compose_study
from iagf.metrics import METRIC_NAMES
from participants.questionnaires import CAS_KEYS, SUS_KEYS
from participants.storage import StudyStore
from participants.study import StudyConfig

CRED = "researcher-credential-0123456789"


def client_for(tmp_path, **config):
    store = StudyStore(tmp_path / "study.sqlite")
    app = FastAPI()
    study = compose_study(store, researcher_token=CRED, output_dir=tmp_path / "out",
                          config=StudyConfig.shortened(seed=2, scenario_ids=("S1",), methods=("NA",),
                                                       **config),
                          accept_client_trial_reports=True)
    app.include_router(study.router)
    return TestClient(app), store


def walk(c, h, step, *, until):
    """Do trials and forms until a step of kind ``until`` (or done); returns it and the kinds."""
    kinds = []
    while step["kind"] not in (until, "done"):
        kinds.append(step["kind"])
        if step["kind"] == "trial":
            i = step["index"]
            c.post(f"/study/api/me/trials/{i}/start", headers=h)
            step = c.post(f"/study/api/me/trials/{i}/complete", headers=h, json=dict(
                status="timeout", duration_s=5.0, metrics={n: None for n in METRIC_NAMES})).json()
        elif step["kind"] == "questionnaire":
            inst = step["form"]["instrument"]
            body = ({"answers": {k: 50.0 for k in CAS_KEYS}, "touched": {k: True for k in CAS_KEYS}}
                    if inst == "CAS" else {"answers": {k: 3 for k in SUS_KEYS}})
            r = c.post("/study/api/me/questionnaire", headers=h, json=dict(
                device=step["device"], mode_label=step["mode_label"], instrument=inst, **body))
            assert r.status_code == 200, r.text
            step = r.json()
        else:
            raise AssertionError(step)
    return step, kinds


def start(c):
    tok = c.post("/study/api/researcher/participants", headers={"Authorization": f"Bearer {CRED}"}).json()["token"]
    h = {"X-Participant-Token": tok}
    step = c.get("/study/api/me/next", headers=h).json()
    c.post("/study/api/me/consent", headers=h, json={"version": step["version"]})
    c.post("/study/api/me/phase/tutorial/done", headers=h)
    return h, c.post("/study/api/me/phase/practice/done", headers=h).json()


def test_a_break_comes_between_device_blocks_and_the_participant_ends_it(tmp_path):
    c, store = client_for(tmp_path, breaks=True)
    with c:
        h, step = start(c)
        assert step["kind"] == "trial" and step["device_block"] == 0
        # no break before the first block
        assert c.post("/study/api/me/break/0/done", headers=h).status_code == 409
        step, kinds = walk(c, h, step, until="break")
        assert kinds == ["trial", "questionnaire", "questionnaire"]  # block 1: its trial, CAS, SUS
        assert step["kind"] == "break" and step["device_block"] == 1
        assert "method" not in step and step["device"] in ("joystick", "haptic")
        # the break holds until the participant ends it: the next block's trial is refused
        assert c.get("/study/api/me/next", headers=h).json()["kind"] == "break"
        nxt = c.post("/study/api/me/trials/1/start", headers=h)
        assert nxt.status_code == 409
        assert c.post("/study/api/me/break/0/done", headers=h).status_code == 409  # not this one
        step = c.post("/study/api/me/break/1/done", headers=h).json()
        assert step["kind"] == "trial" and step["device_block"] == 1
        assert c.post("/study/api/me/break/1/done", headers=h).status_code == 409  # only once
        step, kinds = walk(c, h, step, until="break")
        assert step["kind"] == "done" and "break" not in kinds  # no break after the last block
        pid = store.participants(store.study_ids()[-1])[0].id
        assert [e["data"] for e in store.events_of(pid, "break_done")] == [{"device_block": 1}]
    store.close()


def test_no_break_when_the_study_has_none(tmp_path):
    c, store = client_for(tmp_path)  # shortened(): breaks off
    with c:
        h, step = start(c)
        step, kinds = walk(c, h, step, until="break")
        assert step["kind"] == "done" and "break" not in kinds and kinds.count("trial") == 2
    store.close()


def test_bad_break_config_is_refused():
    from iagf.errors import IAGFError

    with pytest.raises(IAGFError, match="breaks"):
        StudyConfig(breaks="yes")
    assert StudyConfig().breaks is True and StudyConfig.shortened().breaks is False
    assert StudyConfig.from_json(StudyConfig().to_json()).breaks is True
    assert math.isfinite(StudyConfig().tutorial_s)
