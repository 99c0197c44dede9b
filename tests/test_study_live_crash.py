"""SIGKILL of the real server process (``python -m app.cli serve --db …``) in the middle of a
live study trial, then a restart on the same SQLite file: every completed trial and every
answer is intact, and the participant resumes at the trial that was running."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from participants.questionnaires import CAS_KEYS, SUS_KEYS
from participants.recording import read_trial
from participants.storage import StudyStore
from participants.study import StudyConfig
from tests.conftest import _free_port
from tests.study_live_driver import Participant

ROOT = Path(__file__).resolve().parents[1]
CRED = "crash-researcher-credential-0123"


class ServerProcess:
    def __init__(self, tmp: Path, port: int) -> None:
        self.url = f"http://127.0.0.1:{port}"
        self.log = open(tmp / f"server-{port}-{time.monotonic_ns()}.log", "wb")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "serve", "--port", str(port), "--db", str(tmp / "study.sqlite"),
             "--study-out", str(tmp / "out"), "--study-config", str(tmp / "config.json"),
             "--researcher-token-file", str(tmp / "token"), "--log-level", "warning"],
            cwd=ROOT, stdout=self.log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 60
        while True:
            try:
                if httpx.get(self.url + "/healthz", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"server did not start: {(tmp / self.log.name).read_text()[-2000:]}")
            time.sleep(0.2)

    def kill(self) -> None:
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(timeout=10)
        self.log.close()

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        self.log.close()


def _forms(p: Participant, rng) -> int:
    n = 0
    step = p.next()
    while step["kind"] == "questionnaire":
        inst = step["form"]["instrument"]
        body = (dict(answers={k: float(rng.integers(0, 101)) for k in CAS_KEYS},
                     touched={k: True for k in CAS_KEYS}) if inst == "CAS"
                else dict(answers={k: int(rng.integers(1, 6)) for k in SUS_KEYS}))
        r = p.call("POST", "/questionnaire", json=dict(device=step["device"], mode_label=step["mode_label"],
                                                       instrument=inst, **body))
        assert r.status_code == 200, r.text
        n += 1
        step = p.next()
    return n


def test_sigkill_mid_trial_then_resume(tmp_path):
    config = StudyConfig.shortened(seed=2, methods=("IAGF-SA",), scenario_ids=("S1",),
                                   trial_timeout_s=20.0)
    assert config.n_trials == 2  # one trial per device block; forms after the first
    (tmp_path / "config.json").write_text(config.to_json())
    (tmp_path / "token").write_text(CRED + "\n")
    rng = np.random.default_rng(0)
    server = ServerProcess(tmp_path, _free_port())
    try:
        created = httpx.post(server.url + "/study/api/researcher/participants",
                             headers={"Authorization": f"Bearer {CRED}"}).json()
        p = Participant(server.url, created["token"])
        step = p.next()
        p.call("POST", "/consent", json={"version": step["version"]})
        p.call("POST", "/phase/tutorial/done")
        step = p.call("POST", "/phase/practice/done").json()
        run = p.run_trial(step["index"])
        assert run.last["study"]["state"] == "committed"
        assert _forms(p, rng) == 2
        step = p.next()
        assert step["kind"] == "trial" and step["index"] == 1
        # trial 1 runs live; SIGKILL once the arm is on its way (trial time > 1 s)
        run = p.run_trial(1, stop_when=lambda r: r.last["study"]["t"] > 1.0)
        assert not run.last["study"]["done"]
        server.kill()
    except BaseException:
        server.stop()
        raise
    p.close()
    # what the crash left: trial 0 committed with its recording, trial 1 running
    store = StudyStore(tmp_path / "study.sqlite")
    pid = store.participant_by_token(created["token"]).id
    before = store.trials(pid)
    answers_before = store.answers(pid)
    store.close()
    assert before[0].status in ("completed", "timeout") and before[1].status == "running", before
    assert len(answers_before) == 8 + 10
    assert not Path(server_rec := before[0].mcap_path).with_name("trial_001.mcap").exists()
    # (a trial_001.mcap.part may or may not exist yet: the recorder thread opens it when it
    # drains its first samples; what matters is that no finished recording claims trial 1)
    rec0 = read_trial(before[0].mcap_path)
    assert rec0.outcome["status"] == before[0].status

    server = ServerProcess(tmp_path, _free_port())
    try:
        p = Participant(server.url, created["token"])
        step = p.next()
        assert step["kind"] == "trial" and step["index"] == 1 and step["status"] == "running"
        store = StudyStore(tmp_path / "study.sqlite")
        after = store.trials(pid)
        assert after[0] == before[0]  # the completed trial is intact (status, metrics, path)
        assert store.answers(pid) == answers_before
        store.close()
        # the participant re-runs the interrupted trial live and finishes the study
        run = p.run_trial(1)
        assert run.last["study"]["state"] == "committed"
        assert _forms(p, rng) == 2
        assert p.next()["kind"] == "done"
        store = StudyStore(tmp_path / "study.sqlite")
        final = store.trials(pid)
        store.close()
        assert final[1].status in ("completed", "timeout") and final[1].attempts == 2
        assert read_trial(final[1].mcap_path).outcome["status"] == final[1].status
        assert not list(Path(final[1].mcap_path).parent.glob("*.part"))
        p.close()
    finally:
        server.stop()
    log = b"".join(f.read_bytes() for f in tmp_path.glob("server-*.log"))
    assert CRED.encode() not in log and created["token"].encode() not in log
