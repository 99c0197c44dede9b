"""Replay of a recorded trial: the recording holds the scene, the replay draws the live frames.

A scripted trial (a real ``iagf.trial.Trial`` driven by ``HumanCommand``) runs through the real
study engine and recorder thread into a real MCAP file; the replay of that file must give the
same body transforms and field outlines as the live snapshots taken at the same ticks. Bad
files name their problem (CLI exit 2, HTTP 422/404); the replay routes need the researcher.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import Writer

from app.watch.replay import ReplayUnavailable, TrialReplay
from app.view.field_geometry import outline_points
from app.study.live import StudyLive
from participants.recording import (
    FRAME_PERIOD_S,
    RecordedSample,
    RecordingError,
    TrialRecorder,
    read_trial,
)
from participants.storage import StudyStore
from participants.study import StudyConfig
from participants.study_service import StudyService

ROOT = Path(__file__).resolve().parents[1]
CRED = "replay-researcher-credential-0123"


def _to_trial(service: StudyService, p) -> None:
    """Consent, tutorial and practice done: the participant's next step is trial 0."""
    while (kind := service.next_step(p)["kind"]) != "trial":
        if kind == "consent":
            service.consent(p, service.config.consent.version)
        else:
            service.phase_done(p, kind)
        p = next(q for q in service.store.participants(service.study_id) if q.id == p.id)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A scripted study trial recorded through StudyTrialEngine → TrialWriter → MCAP, and the
    live snapshots taken on the ticks whose frame the engine recorded."""
    d = tmp_path_factory.mktemp("replay")
    store = StudyStore(str(d / "study.sqlite"))
    config = StudyConfig.shortened(seed=3, scenario_ids=("S2",), trial_timeout_s=2.0)
    service = StudyService.open(store, config, recordings_dir=d / "recordings")
    p, _token = service.create_participant()
    _to_trial(service, p)
    p = next(q for q in store.participants(service.study_id) if q.id == p.id)
    live = StudyLive(service, policy="analytic")
    b = live.bind(p, 0)
    plan = live.plan_for(b.tab)
    engine = plan.make_engine(plan.method)
    live.go(p, b.tab)
    snaps = {}
    k = 0
    from app.watch.replay import REPLAY_LEASE

    while not engine.trial.done:
        v = np.array([0.08, 0.06]) if k < 1200 else np.array([0.02, -0.12])
        engine.command(v, False)
        frame_tick = engine._started and engine._ticks % engine._frame_every == 0
        engine.tick()
        if frame_tick and not engine.trial.done:
            s = engine.observe(method="x", lease=REPLAY_LEASE)
            snaps[round(s.t, 6)] = (s, engine.trial.state)
        k += 1
    assert engine.writer.join(60.0), "the recorder thread did not finish"
    assert b.state == "committed", b.error
    yield Path(b.mcap_path), snaps, engine, service, store, d
    store.close()


def test_recording_holds_the_scene(recorded):
    path, snaps, engine, *_ = recorded
    rec = read_trial(path, frames=True)
    assert "/trial/frame" in rec.topics and not rec.missing_for_replay()
    n_expected = int(engine.trial.t / FRAME_PERIOD_S)
    assert n_expected <= len(rec.frames) <= n_expected + 2
    f = rec.frames[len(rec.frames) // 2]
    assert len(f.q) == 7 and len(f.gripper) == 2 and sorted(f.items) == ["A", "B", "C"]
    assert all(len(v) == 7 for v in f.items.values())
    assert any(fr.fields["fused"] is not None for fr in rec.frames), "no field sample was recorded"
    fused = next(fr.fields["fused"] for fr in rec.frames if fr.fields["fused"] is not None)
    assert fused.mode.value in ("passive", "active") and fused.d_h > 0 and fused.v_r.shape == (2,)
    # old behaviour kept: samples, events and outcome as before, frames only when asked for
    assert read_trial(path).frames == () and len(read_trial(path).series["t"]) == len(rec.series["t"])


def test_replay_draws_the_live_frames(recorded):
    """Every recorded frame's body transforms and field outlines equal the live snapshot's."""
    path, snaps, *_ = recorded
    r = TrialReplay.open(path)
    matched = 0
    with_field = 0
    for i, f in enumerate(r.frames):
        live = snaps.get(round(f.t, 6))
        if live is None:
            continue
        s_live, st = live
        s = r.snapshot(i)
        assert s.body_names == s_live.body_names
        np.testing.assert_array_equal(s.body_pos, s_live.body_pos)
        np.testing.assert_array_equal(s.body_quat, s_live.body_quat)
        np.testing.assert_array_equal(s.x, s_live.x)
        assert s.z == s_live.z
        for key, field in (("IntGF", st.intent), ("SinGF", st.singular), ("fused", st.field)):
            assert (s.fields[key] is None) == (field is None)
            if field is not None:
                np.testing.assert_array_equal(outline_points(s.fields[key]), outline_points(field))
                assert s.fields[key].d_h == field.d_h and s.fields[key].mode is field.mode
                with_field += 1
        matched += 1
    assert matched >= len(r.frames) - 2 and matched > 40
    assert with_field > 10
    # the arm moved: the frames are not all one pose
    hand = r.names.index("panda_hand")
    assert np.linalg.norm(r.snapshot(len(r.frames) - 1).body_pos[hand] - r.snapshot(0).body_pos[hand]) > 0.05
    # time lookup: the last frame at or before t
    assert r.frame_index(r.frames[5].t) == 5 and r.frame_index(r.frames[5].t + 1e-4) == 5
    assert r.frame_index(-1.0) == 0 and r.frame_index(1e9) == len(r.frames) - 1


# --------------------------------------------------------------------------------- bad files
def _foreign_mcap(path: Path) -> Path:
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="some-other-tool")
        sid = w.register_schema("geometry_msgs/Pose", "jsonschema", b"{}")
        ch = w.register_channel("/tf", "json", sid)
        w.add_message(ch, 1, b"{}", 1)
        w.finish()
    return path


def _old_recording(path: Path) -> Path:
    """A recording as written before /trial/frame existed: samples, events, outcome only."""
    from mcap.writer import Writer as W

    from participants.recording import EVENT_SCHEMA, OUTCOME_SCHEMA, SAMPLE_SCHEMA

    s = RecordedSample(t=0.0, a_h=(0.5, 0.0), a_r=(0.5, 0.0), a_SA=(0.5, 0.0), x=(0.5, 0.0),
                    x_dot=(0.0, 0.0), posterior=(1 / 3, 1 / 3, 1 / 3), C=0.0, beta=0.0,
                    field_mode="none", d_h=0.0, f_c=(0.0, 0.0), m=0.08)
    with open(path, "wb") as f:
        w = W(f)
        w.start(profile="", library="iagf-sa")
        ch = {}
        for topic, schema in (("/trial/sample", SAMPLE_SCHEMA), ("/trial/event", EVENT_SCHEMA),
                              ("/trial/outcome", OUTCOME_SCHEMA)):
            sid = w.register_schema(schema["title"], "jsonschema", json.dumps(schema).encode())
            ch[topic] = w.register_channel(topic, "json", sid)
        w.add_message(ch["/trial/sample"], 0, json.dumps(s.to_json()).encode(), 0)
        w.add_message(ch["/trial/outcome"], 1, json.dumps({"status": "timeout", "t_grasp": None,
                                                           "duration_s": 1.0}).encode(), 1)
        w.finish()
    return path


@pytest.fixture(scope="module")
def bad_files(recorded, tmp_path_factory):
    path = recorded[0]
    d = tmp_path_factory.mktemp("bad")
    data = path.read_bytes()
    (d / "truncated.mcap").write_bytes(data[: len(data) // 2])
    (d / "notes.mcap").write_text("these are my notes, not a recording\n")
    return {
        "missing": (d / "nope.mcap", "no trial recording at"),
        "not_mcap": (d / "notes.mcap", "is not an MCAP file"),
        "truncated": (d / "truncated.mcap", "truncated"),
        "foreign": (_foreign_mcap(d / "foreign.mcap"), "not an IAGF-SA trial recording"),
        "old": (_old_recording(d / "old.mcap"), "lacks /trial/frame"),
    }


@pytest.mark.parametrize("kind", ["missing", "not_mcap", "truncated", "foreign", "old"])
def test_bad_files_name_their_problem(bad_files, kind):
    path, words = bad_files[kind]
    with pytest.raises(RecordingError, match=words):
        TrialReplay.open(path)
    if kind == "old":  # still readable as a recording, only not replayable
        rec = read_trial(path)
        assert rec.outcome["status"] == "timeout" and "/trial/frame" in rec.missing_for_replay()
        with pytest.raises(ReplayUnavailable, match="joint positions q"):
            TrialReplay(rec, source=str(path))


@pytest.mark.parametrize("kind", ["missing", "not_mcap", "truncated", "foreign", "old"])
def test_cli_replay_refuses_bad_files(bad_files, kind):
    path, words = bad_files[kind]
    out = subprocess.run([sys.executable, "-m", "app.cli", "replay", str(path), "--port", "1"],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode != 0
    assert "Traceback" not in out.stderr
    assert words in out.stderr and str(path.name) in out.stderr


# ---------------------------------------------------------------------------- study routes
@pytest.fixture(scope="module")
def study_client(recorded):
    from fastapi import FastAPI
    from fastapi.testclient import TestClient

    from app.study.compose import compose_study

    _path, _snaps, _engine, service, store, d = recorded
    api = FastAPI()
    study = compose_study(store, researcher_token=CRED, output_dir=d)
    api.include_router(study.router)
    with TestClient(api) as c:
        yield c, study, service, store
    study.replays.stop()


def test_replay_route_needs_the_researcher(study_client):
    c, study, service, store = study_client
    p = store.participants(service.study_id)[0]
    lst = f"/study/api/researcher/participants/{p.code}/recordings"
    op = f"/study/api/researcher/participants/{p.code}/trials/0/replay"
    assert c.get(lst).status_code == 401
    assert c.post(op).status_code == 401
    assert c.post(op, headers={"Authorization": "Bearer wrong-credential-0000000"}).status_code == 401
    # a participant's token is no researcher credential
    assert c.post(op, headers={"X-Participant-Token": "x" * 30}).status_code == 401
    assert c.get("/study/replay/" + "A" * 22).status_code == 404  # no id, no page
    R = {"Authorization": f"Bearer {CRED}"}
    trials = c.get(lst, headers=R).json()["trials"]
    assert [t["index"] for t in trials] == [0]
    url = c.post(op, headers=R).json()["url"]
    assert url.startswith("/study/replay/")
    page = c.get(url)
    assert page.status_code == 200 and "IAGF-SA replay" in page.text
    assert c.get(url + "/state").json()["summary"]["frames"] > 40
    assert c.post(f"/study/api/researcher/participants/{p.code}/trials/5/replay", headers=R).status_code == 404
    assert c.post("/study/api/researcher/participants/NOPE/trials/0/replay", headers=R).status_code == 404


def test_replay_route_refuses_a_bad_recording(study_client, bad_files):
    c, study, service, store = study_client
    p = store.participants(service.study_id)[0]
    row = next(t for t in store.trials(p.id) if t.index == 0)
    R = {"Authorization": f"Bearer {CRED}"}
    good = row.mcap_path
    try:
        for kind in ("truncated", "foreign", "not_mcap", "old", "missing"):
            bad, words = bad_files[kind]
            with store.engine.begin() as con:  # point the stored trial at a bad file
                import sqlalchemy as sa

                con.execute(sa.text("UPDATE trials SET mcap_path=:p WHERE participant_id=:i AND idx=0"),
                            {"p": str(bad), "i": p.id})
            r = c.post(f"/study/api/researcher/participants/{p.code}/trials/0/replay", headers=R)
            assert r.status_code == 422 and words in r.json()["detail"], (kind, r.text)
    finally:
        with store.engine.begin() as con:
            import sqlalchemy as sa

            con.execute(sa.text("UPDATE trials SET mcap_path=:p WHERE participant_id=:i AND idx=0"),
                        {"p": good, "i": p.id})


def test_recorder_refuses_a_non_frame():
    with pytest.raises(Exception, match="TrialFrame"):
        rec = TrialRecorder(Path("/tmp") / "never.mcap", spec={})
        try:
            rec.frame({"t": 0})
        finally:
            rec.abort()


def test_a_replay_websocket_from_another_origin_or_viser_version_is_refused(recorded):
    """The viewer's websocket checks (app.watch.hub.viewer_refusal), on the real replay app: a
    foreign Origin is closed with 1008 before the hub's viser host is even started; a client of
    another viser version (no matching subprotocol) with 1002, naming the version it needs."""
    from fastapi.testclient import TestClient
    from starlette.websockets import WebSocketDisconnect

    from app.watch.replay_server import replay_app

    path = recorded[0]
    api, hub, rid = replay_app(path)
    try:
        with TestClient(api) as c:
            with pytest.raises(WebSocketDisconnect) as e:
                with c.websocket_connect(f"/replay/{rid}", headers={"Origin": "http://evil.example"}):
                    pass
            assert (e.value.code, e.value.reason) == (1008, "origin not allowed")
            assert hub._host is None, "a refused origin started the viewer's viser host"
            with pytest.raises(WebSocketDisconnect) as e:
                with c.websocket_connect(f"/replay/{rid}", headers={"Origin": "http://testserver"},
                                         subprotocols=["viser-v0.0.0"]):
                    pass
            assert e.value.code == 1002 and "viewer version mismatch: need " in e.value.reason
            assert hub.host.subprotocol in e.value.reason
            with pytest.raises(WebSocketDisconnect) as e:
                with c.websocket_connect("/replay/" + "B" * 22, headers={"Origin": "http://testserver"}):
                    pass
            assert (e.value.code, e.value.reason) == (1008, "no such replay")
    finally:
        hub.stop()
