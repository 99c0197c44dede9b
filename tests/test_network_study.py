"""A study trial over a participant's network: its network quality is recorded with the trial.

A real uvicorn server on 127.0.0.1 in study mode over a real SQLite file; the scripted
participant (:mod:`tests.study_live_driver`, which reports its measured round trip like the
page) reaches the server only through :class:`tests.netproxy.NetProxy` (40 ms one-way ± 10 ms:
HTTP, the scene socket and the input socket). After one live trial: the trial row's ``net_*``
columns, the MCAP's ``/trial/network`` message and the exported CSV hold the same summary; the
round trip recorded is at least the proxy's delay (causality, not speed); the researcher's
recordings list shows it with its quality grade.
"""

from __future__ import annotations

import io
import zipfile

import httpx
import pandas as pd
import pytest

from app.web.server import ServerSettings
from app.session.settings import SessionSettings
from app.study.settings import StudySettings
from participants.recording import NETWORK_KEYS, read_trial
from participants.storage import StudyStore
from participants.study import StudyConfig
from tests.conftest import LiveServer, host_factor
from tests.netproxy import NetProxy
from tests.study_live_driver import Participant

CRED = "net-study-researcher-credential-01"
R = {"Authorization": f"Bearer {CRED}"}
ONE_WAY_S, JITTER_S = 0.040, 0.010


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    d = tmp_path_factory.mktemp("netstudy")
    config = StudyConfig.shortened(seed=5, scenario_ids=("S2",), trial_timeout_s=6.0)
    settings = ServerSettings(
        session=SessionSettings(physics_hz=max(1000.0, 2000.0 / host_factor())),
        study=StudySettings(db=str(d / "study.sqlite"), researcher_token=CRED,
                            output_dir=str(d / "out"), config=config))
    server = LiveServer(settings=settings).start()
    yield server, d
    server.stop()


def test_a_trial_through_a_delayed_network_records_its_network_quality(study):
    server, d = study
    created = httpx.post(server.url + "/study/api/researcher/participants", headers=R).json()
    with NetProxy(server.port, delay_s=ONE_WAY_S, jitter_s=JITTER_S, seed=4) as proxy:
        p = Participant(f"http://127.0.0.1:{proxy.port}", created["token"])
        step = p.next()
        p.call("POST", "/consent", json={"version": step["version"]})
        p.call("POST", "/phase/tutorial/done")
        step = p.call("POST", "/phase/practice/done").json()
        assert step["kind"] == "trial"
        run = p.run_trial(step["index"])
        p.close()
    assert run.last["study"]["state"] == "committed", run.last["study"]

    store = StudyStore(d / "study.sqlite")
    try:
        pid = store.participants(store.study_ids()[0])[0].id
        row = store.trial(pid, step["index"])
    finally:
        store.close()
    net = row.network
    assert net is not None and set(net) == set(NETWORK_KEYS)
    assert net["inputs"] >= 10 and net["inter_arrival_p50_ms"] > 0
    # the round trip the driver measured went through both delayed directions
    assert net["rtt_p50_ms"] >= 2 * (ONE_WAY_S - JITTER_S) * 1e3
    assert net["lapses"] >= 0 and net["held_s"] >= 0.0
    # the same summary in the trial's MCAP ...
    rec = read_trial(row.mcap_path)
    assert {k: (None if v is None else float(v)) for k, v in rec.network.items()} == net
    # ... in the export ...
    r = httpx.get(server.url + "/study/api/researcher/export", headers=R, timeout=60)
    assert r.status_code == 200
    z = zipfile.ZipFile(io.BytesIO(r.content))
    trials_csv = next(n for n in z.namelist() if n.endswith("trials.csv"))
    df = pd.read_csv(io.BytesIO(z.read(trials_csv)))
    got = df.loc[df.idx == step["index"]].iloc[0]
    assert got["net_rtt_p50_ms"] == pytest.approx(net["rtt_p50_ms"])
    assert got["net_stale_lapses"] == net["stale_lapses"]
    assert any(n.endswith("trials.parquet") for n in z.namelist())
    # ... and on the researcher's list of recorded trials, with its grade
    code = created["code"]
    listed = httpx.get(f"{server.url}/study/api/researcher/participants/{code}/recordings",
                       headers=R).json()["trials"]
    mine = next(t for t in listed if t["index"] == step["index"])
    assert mine["network"]["rtt_p50_ms"] == pytest.approx(net["rtt_p50_ms"])
    assert mine["network"]["quality"] in ("good", "fair", "poor")
