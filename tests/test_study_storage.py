"""Study storage round-trips on a real SQLite file and on a real throwaway PostgreSQL server."""

import itertools
import math
import sqlite3

import pytest
import sqlalchemy as sa

from iagf.metrics import TrialMetrics
from participants.questionnaires import CAS_KEYS, SUS_KEYS, validate_cas, validate_sus
from participants.schedule import make_schedule
from iagf.events import TrialOutcome
from participants.storage import (
    ENDED_STATUSES,
    STATUS_OF_OUTCOME,
    Conflict,
    NotFound,
    StudyStore,
    TrialStatus,
    ended_status,
    hash_token,
)
from participants.study import Device, Method, PhaseKind, StudyConfig

from tests.study_pg import new_database, start_postgres


@pytest.fixture(scope="module")
def pg_server():
    server = start_postgres()
    if isinstance(server, str):
        pytest.skip(f"PostgreSQL test skipped: {server}")
    yield server
    server.stop()


_counter = itertools.count()


@pytest.fixture(params=["sqlite", "postgresql"])
def store(request, tmp_path):
    if request.param == "sqlite":
        s = StudyStore(tmp_path / "study.sqlite")
    else:
        server = request.getfixturevalue("pg_server")
        s = StudyStore(new_database(server, f"t{next(_counter)}_{abs(hash(tmp_path)) % 10**8}"))
    yield s
    s.close()


def M(ct=10.0, dis=0.3, al=2.0, mm=0.05):
    return TrialMetrics(ct, dis, al, mm)


def test_sqlite_file_is_wal_with_foreign_keys(tmp_path):
    path = tmp_path / "s.sqlite"
    s = StudyStore(path)
    with s.engine.connect() as c:
        assert c.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert c.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
        with pytest.raises(sa.exc.IntegrityError):
            c.exec_driver_sql("INSERT INTO trials (participant_id, idx, device, method, scenario, task,"
                              " device_block, mode_label, seed, timeout_s, status, attempts)"
                              " VALUES (999, 0, 'joystick', 'NA', 'S1', 'A', 0, 'Mode 1', 1, 5, 'pending', 0)")
    s.close()
    assert sqlite3.connect(path).execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_participant_schedule_and_token_round_trip(store):
    cfg = StudyConfig(seed=4)
    sid = store.create_study(cfg)
    assert store.study_config(sid) == cfg
    p0, tok0 = store.create_participant(sid)
    p1, tok1 = store.create_participant(sid)
    assert (p0.ordinal, p1.ordinal) == (0, 1) and p0.code != p1.code
    assert len(tok0) >= 43 and tok0 != tok1
    assert store.participant_by_token(tok1) == p1
    assert store.participant_by_token(tok0 + "x") is None
    assert store.participant_by_token("") is None
    rows = store.trials(p1.id)
    sched = make_schedule(cfg, 1)
    assert [(r.index, r.device, r.method, r.scenario, r.task, r.seed) for r in rows] == [
        (t.index, t.device, t.method, t.scenario, t.task, t.seed) for t in sched.trials]
    assert all(r.status == TrialStatus.PENDING for r in rows) and len(rows) == 36
    # the token itself is stored nowhere, only its hash
    with store.engine.connect() as c:
        dump = repr(c.execute(sa.text("SELECT * FROM participants")).fetchall())
    assert tok0 not in dump and hash_token(tok0) in dump
    cols = {c["name"] for t in ("participants", "studies", "trials", "answers", "events")
            for c in sa.inspect(store.engine).get_columns(t)}
    assert not {"name", "email", "e_mail", "first_name", "last_name", "token"} & cols


def test_trial_lifecycle_resume_and_conflicts(store):
    sid = store.create_study(StudyConfig.shortened(seed=1))
    p, _ = store.create_participant(sid)
    store.record_consent(p.id, "v1")
    with pytest.raises(Conflict, match="consent was already given"):
        store.record_consent(p.id, "v1")
    store.mark_phase_done(p.id, PhaseKind.TUTORIAL)
    assert store.participant(p.id).tutorial_done and not store.participant(p.id).practice_done
    assert store.next_pending_trial(p.id).index == 0
    with pytest.raises(Conflict, match="trial 3 is not the next trial"):
        store.start_trial(p.id, 3)
    with pytest.raises(Conflict, match="not running"):
        store.finish_trial(p.id, 0, status="completed", metrics=M(), duration_s=1.0)
    store.start_trial(p.id, 0)
    t0 = store.finish_trial(p.id, 0, status="completed", metrics=M(12.5, 0.2, 1.5, 0.04),
                            duration_s=12.6, mcap_path="rec/p/0.mcap")
    assert t0.metrics == M(12.5, 0.2, 1.5, 0.04) and t0.mcap_path == "rec/p/0.mcap"
    store.start_trial(p.id, 1)
    t1 = store.finish_trial(p.id, 1, status="timeout", metrics=M(math.nan, 0.5, math.nan, 0.03),
                            duration_s=5.0)
    assert t1.status == "timeout" and math.isnan(t1.metrics.completion_time)
    assert t1.metrics.disagreement == 0.5
    # a trial left running (crash) is the next one again and may be restarted
    store.start_trial(p.id, 2)
    assert store.next_pending_trial(p.id).index == 2
    assert store.start_trial(p.id, 2).attempts == 2
    with pytest.raises(ValueError, match="status must be one of"):
        store.finish_trial(p.id, 2, status="done", metrics=M(), duration_s=1.0)
    with pytest.raises(ValueError, match="duration_s"):
        store.finish_trial(p.id, 2, status="completed", metrics=M(), duration_s=math.inf)
    with pytest.raises(NotFound):
        store.trial(p.id, 99)
    with pytest.raises(NotFound):
        store.participant(12345)
    with pytest.raises(NotFound):
        store.study_config("nope")
    kinds = [e for e in store.frames(sid)["events"]["kind"]]
    assert kinds.count("trial_started") == 4 and "trial_interrupted" in kinds


def test_trial_status_is_a_str_enum_stored_as_its_string(store):
    assert [s.value for s in TrialStatus] == ["pending", "running", "completed", "timeout", "wrong_item"]
    assert [s for s in TrialStatus if s.ended] == list(ENDED_STATUSES)
    assert {o: s for o, s in STATUS_OF_OUTCOME.items()} == {
        TrialOutcome.SUCCESS: TrialStatus.COMPLETED, TrialOutcome.TIMEOUT: TrialStatus.TIMEOUT,
        TrialOutcome.WRONG_ITEM: TrialStatus.WRONG_ITEM}
    assert ended_status("timeout") is TrialStatus.TIMEOUT
    with pytest.raises(ValueError, match=r"one of \('completed', 'timeout', 'wrong_item'\), got 'running'"):
        ended_status("running")
    sid = store.create_study(StudyConfig.shortened(seed=2))
    p, _ = store.create_participant(sid)
    store.start_trial(p.id, 0)
    t = store.finish_trial(p.id, 0, status=TrialStatus.WRONG_ITEM, metrics=TrialMetrics(*(math.nan,) * 4),
                           duration_s=2.0)
    assert t.status is TrialStatus.WRONG_ITEM and store.trials(p.id)[1].status is TrialStatus.PENDING
    with store.engine.connect() as c:
        raw = c.execute(sa.select(sa.column("status")).select_from(sa.table("trials"))
                        .where(sa.column("participant_id") == p.id).order_by(sa.column("idx"))
                        .limit(2)).all()
    assert [type(r[0]) for r in raw] == [str, str] and [r[0] for r in raw] == ["wrong_item", "pending"]
    assert [e["trial_idx"] for e in store.events_of(p.id, "trial_wrong_item")] == [0]


def test_answers_round_trip_and_no_double_submit(store):
    sid = store.create_study(StudyConfig.shortened())
    p, _ = store.create_participant(sid)
    cas = validate_cas({k: 10 * i for i, k in enumerate(CAS_KEYS)}, {k: True for k in CAS_KEYS})
    sus = validate_sus({k: 1 + i % 5 for i, k in enumerate(SUS_KEYS)})
    store.submit_answers(p.id, device=Device.HAPTIC, method=Method.IAGF_SA, response=cas)
    store.submit_answers(p.id, device=Device.HAPTIC, method=Method.IAGF_SA, response=sus)
    with pytest.raises(Conflict, match="already submitted"):
        store.submit_answers(p.id, device=Device.HAPTIC, method=Method.IAGF_SA, response=sus)
    rows = store.answers(p.id)
    assert len(rows) == 18
    assert [(r["item"], r["value"]) for r in rows if r["instrument"] == "CAS"] == \
        [(k, 10.0 * i) for i, k in enumerate(CAS_KEYS)]
    assert store.answered(p.id) == {("haptic", "IAGF-SA", "CAS"), ("haptic", "IAGF-SA", "SUS")}
    f = store.frames(sid)
    assert set(f) == {"studies", "participants", "trials", "answers", "events"}
    assert "token_sha256" not in f["participants"].columns and len(f["answers"]) == 18


def _net(**kw):
    from participants.recording import NETWORK_KEYS

    d = dict.fromkeys(NETWORK_KEYS, None)
    d.update(inputs=612, inter_arrival_p50_ms=16.6, inter_arrival_p95_ms=29.0,
             inter_arrival_max_ms=47.5, rtt_p50_ms=151.0, rtt_p95_ms=178.0, lapses=1,
             stale_lapses=1, held_s=0.42)
    d.update(kw)
    return d


def test_a_trials_network_summary_round_trips_and_is_exported(store):
    from participants.storage import NETWORK_COLUMNS

    sid = store.create_study(StudyConfig.shortened(seed=1))
    p, _ = store.create_participant(sid)
    store.start_trial(p.id, 0)
    t0 = store.finish_trial(p.id, 0, status="completed", metrics=M(), duration_s=3.0, network=_net())
    assert t0.network == _net()
    store.start_trial(p.id, 1)  # a trial ended without one (scripted): None, not zeros
    assert store.finish_trial(p.id, 1, status="timeout", metrics=M(), duration_s=3.0).network is None
    df = store.frames(sid)["trials"]
    assert set(NETWORK_COLUMNS) <= set(df.columns)
    assert df.loc[df.idx == 0, "net_rtt_p95_ms"].item() == 178.0
    assert df.loc[df.idx == 1, "net_rtt_p95_ms"].isna().all()
    store.start_trial(p.id, 2)
    for bad, msg in ((_net(rtt_p50_ms=math.inf), "rtt_p50_ms must be a finite"),
                     ({"nope": 1.0}, "unknown key"), (_net(lapses=True), "lapses must be")):
        with pytest.raises(ValueError, match=msg):
            store.finish_trial(p.id, 2, status="completed", metrics=M(), duration_s=1.0, network=bad)
    assert store.trial(p.id, 2).status == "running"  # nothing stored by a refused end


def test_a_database_made_before_the_network_columns_gets_them_on_open(store):
    from participants.storage import NETWORK_COLUMNS

    sid = store.create_study(StudyConfig.shortened(seed=1))
    p, _ = store.create_participant(sid)
    store.start_trial(p.id, 0)
    store.finish_trial(p.id, 0, status="completed", metrics=M(), duration_s=3.0)
    with store.engine.begin() as c:  # the schema as it was before: no net_* columns
        for col in NETWORK_COLUMNS:
            c.execute(sa.text(f"ALTER TABLE trials DROP COLUMN {col}"))
    assert not set(NETWORK_COLUMNS) & {c["name"] for c in sa.inspect(store.engine).get_columns("trials")}
    again = StudyStore(store.url)
    try:
        have = {c["name"] for c in sa.inspect(again.engine).get_columns("trials")}
        assert set(NETWORK_COLUMNS) <= have
        assert again.trial(p.id, 0).network is None and again.trial(p.id, 0).status == "completed"
        again.start_trial(p.id, 1)
        assert again.finish_trial(p.id, 1, status="completed", metrics=M(), duration_s=2.0,
                                  network=_net()).network == _net()
        StudyStore(store.url).close()  # opening an up-to-date database changes nothing
    finally:
        again.close()
