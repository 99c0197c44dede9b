"""Crash safety: a real child process writing trials to a SQLite file is SIGKILLed mid-trial;
reopened, every completed trial, recording and answer is intact and the participant resumes at
the interrupted trial."""

import os
import signal
import subprocess
import sys
from pathlib import Path

from participants.recording import read_trial
from participants.storage import StudyStore
from participants.study_service import StudyService

ROOT = Path(__file__).resolve().parents[1]


def test_sigkill_mid_trial_loses_only_that_trial(tmp_path):
    db, rec = tmp_path / "study.sqlite", tmp_path / "rec"
    kill_at = 4  # block 0 = trials 0-2, then 6 forms, trial 3 ends, trial 4 is killed
    proc = subprocess.Popen([sys.executable, "-m", "tests.study_crash_child", str(db), str(rec), str(kill_at)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    lines = []
    try:
        for line in proc.stdout:
            lines.append(line.strip())
            if line.startswith("running"):
                proc.send_signal(signal.SIGKILL)
                break
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL, (lines, proc.stderr.read())
    assert lines[-1] == f"running {kill_at}" and "forms" in lines
    ended = [int(x.split()[1]) for x in lines if x.startswith("ended")]
    assert ended == [0, 1, 2, 3]

    store = StudyStore(db)
    service = StudyService(store, store.study_ids()[0], recordings_dir=rec)
    p = store.participants(service.study_id)[0]
    trials = store.trials(p.id)
    for t in trials[:4]:
        assert t.status == "completed" and t.metrics is not None
        assert t.metrics.completion_time > 0 and 0 <= t.metrics.disagreement <= 2
        r = read_trial(t.mcap_path)  # the committed recording is complete and readable
        assert r.outcome["status"] == "completed" and len(r.series["t"]) > 10
        assert r.metrics(r.series["x"][-1]).completion_time == t.metrics.completion_time
    assert trials[kill_at].status == "running"
    assert all(t.status == "pending" for t in trials[kill_at + 1:])
    killed = service.recording_path(p, kill_at)
    assert not killed.exists() and killed.with_name(killed.name + ".part").exists()
    answers = store.answers(p.id)
    assert len(answers) == 3 * (8 + 10)
    assert {(a["method"], a["instrument"]) for a in answers} == {(m, i) for m in ("NA", "SA", "IAGF-SA") for i in ("CAS", "SUS")}
    # resume: the participant continues at the interrupted trial
    step = service.next_step(p)
    assert step["kind"] == "trial" and step["index"] == kill_at
    again = service.begin_trial(p, kill_at)
    assert again.attempts == 2
    with store.engine.connect() as c:
        assert c.exec_driver_sql("PRAGMA integrity_check").scalar() == "ok"
    store.close()
