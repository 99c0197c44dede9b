"""Per-trial MCAP recording: write, read back, metrics from the file, bad samples."""

import json
import math

import numpy as np
import pytest
from mcap.reader import make_reader

from iagf.errors import IAGFError
from participants.recording import RecordedSample, TrialFrame, TrialRecorder, read_trial


def sample(t, x, **kw):
    d = dict(t=t, a_h=(x + 0.01, 0.0), a_r=(x + 0.01, 0.01), a_SA=(x + 0.01, 0.005), x=(x, 0.0),
             x_dot=(0.1, 0.0), posterior=(0.6, 0.3, 0.1), C=0.3, beta=0.2, field_mode="passive",
             d_h=1.5, f_c=(0.0, -1.0), m=0.08 - x / 10)
    d.update(kw)
    return RecordedSample(**d)


def test_round_trip_and_metrics(tmp_path):
    path = tmp_path / "p1" / "trial_000.mcap"
    rec = TrialRecorder(path, spec={"method": "IAGF-SA", "task": "A>C", "seed": 7})
    n = 21
    for i in range(n):
        rec.write(sample(0.05 * i, 0.025 * i, events=("switch_prompt",) if i == 10 else ()))
    rec.event(0.5, "switch_prompt", goal="C")
    rec.event(1.0, "grasp", goal="C")
    assert not path.exists() and path.with_name("trial_000.mcap.part").exists()
    rec.close(status="completed", t_grasp=1.0, duration_s=1.0)
    assert path.exists() and not path.with_name("trial_000.mcap.part").exists()

    r = read_trial(path)
    assert r.spec == {"method": "IAGF-SA", "task": "A>C", "seed": 7}
    assert r.series["t"].shape == (n,) and r.series["x"].shape == (n, 2)
    assert r.series["posterior"].shape == (n, 3)
    np.testing.assert_allclose(r.series["x"][:, 0], 0.025 * np.arange(n))
    assert r.field_mode[0] == "passive" and r.step_events[10] == ("switch_prompt",)
    assert [e["kind"] for e in r.events] == ["switch_prompt", "grasp"]
    assert r.events[0]["data"] == {"goal": "C"}
    assert r.outcome == {"status": "completed", "t_grasp": 1.0, "duration_s": 1.0}
    m = r.metrics([0.5, 0.0])
    assert m.completion_time == pytest.approx(1.0)
    assert m.disagreement == pytest.approx(1 - math.cos(math.pi / 4))
    assert m.alignment_time == pytest.approx(0.1)  # x ≥ 0.45 from t = 0.9
    assert m.min_manipulability == pytest.approx(0.08 - 0.05)
    # the file is standard MCAP with JSON-schema channels
    with open(path, "rb") as f:
        summ = make_reader(f).get_summary()
    assert {c.topic for c in summ.channels.values()} == {"/trial/sample", "/trial/event", "/trial/outcome",
                                                            "/trial/frame"}
    assert {s.encoding for s in summ.schemas.values()} == {"jsonschema"}
    assert json.loads(next(iter(summ.schemas.values())).data)["type"] == "object"
    assert summ.statistics.message_count == n + 3


@pytest.mark.parametrize("kw, msg", [
    (dict(x_dot=(math.nan, 0)), "RecordedSample.x_dot must be 2 finite"),
    (dict(f_c=(1, 2, 3)), "RecordedSample.f_c"),
    (dict(C=math.inf), "RecordedSample.C must be a finite"),
    (dict(posterior=(0.5, 0.6, 0.1)), "probability vector"),
    (dict(field_mode="pulling"), "field_mode must be one of"),
])
def test_bad_samples(kw, msg):
    with pytest.raises(IAGFError, match=msg):
        sample(0.0, 0.0, **kw)


def _trial_sample(**kw):
    from iagf.trial import TrialSample

    d = dict(t=0.25, x=np.array([0.5, 0.01]), x_dot=np.array([0.1, 0.0]), v_h=np.array([0.2, 0.0]),
             a_h=np.array([0.51, 0.0]), a_r=np.array([0.52, 0.01]), a_SA=np.array([0.515, 0.005]),
             posterior=np.array([0.6, 0.3, 0.1]), g_star=0, C=0.3, beta=0.2, field_mode="active",
             d_h=1.25, f_c=np.array([0.5, -1.0]), m=0.07, target="A", applied=True)
    d.update(kw)
    return TrialSample(**d)


def test_recorded_sample_is_the_trial_sample_projected():
    s = _trial_sample()
    r = RecordedSample.of_step(s, events=("switch_prompt",), device="keyboard")
    for name in ("t", "C", "beta", "d_h", "m", "field_mode"):
        assert getattr(r, name) == getattr(s, name)
    for name in ("a_h", "a_r", "a_SA", "x", "x_dot", "f_c", "posterior"):
        assert getattr(r, name) == tuple(float(v) for v in getattr(s, name))
    assert r.events == ("switch_prompt",) and r.device == "keyboard"
    assert type(r.to_json()["device"]) is str


def test_recorded_sample_of_a_step_without_a_field():
    from iagf.devices import InputDevice
    from iagf.events import EventKind

    r = RecordedSample.of_step(_trial_sample(field_mode=None, d_h=None, applied=False),
                               events=(EventKind.GRASP_START,), device=InputDevice.GAMEPAD)
    assert (r.field_mode, r.d_h) == ("none", 0.0)
    assert r.to_json()["events"] == ["grasp_start"] and r.to_json()["device"] == "gamepad"
    assert RecordedSample.of_step(_trial_sample()).device == "none"


def test_frame_of_a_trial_projects_its_state():
    from iagf.trial import Trial, TrialSpec

    trial = Trial(TrialSpec(method="IAGF-SA", task="A->C", policy="analytic"))
    for _ in range(120):
        trial.tick()
    f = TrialFrame.of_trial(trial, grasp=False)
    st = trial.state
    assert f.t == float(st.t) and f.q == tuple(float(v) for v in trial.arm.data.qpos[:7])
    assert f.x_dot == tuple(float(v) for v in st.x_dot) and f.posterior == tuple(st.posterior)
    assert (f.C, f.beta, f.m, f.g_star) == (float(st.C), float(st.beta), float(st.m), int(st.g_star))
    assert TrialFrame.from_json(json.loads(json.dumps(f.to_json()))).to_json() == f.to_json()


def test_recorder_refuses_time_going_back_and_abort(tmp_path):
    rec = TrialRecorder(tmp_path / "t.mcap", spec={})
    rec.write(sample(0.1, 0.0))
    with pytest.raises(IAGFError, match="must increase"):
        rec.write(sample(0.1, 0.0))
    with pytest.raises(IAGFError, match="takes a RecordedSample"):
        rec.write({"t": 1})
    rec.abort()
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(IAGFError, match="no trial recording"):
        read_trial(tmp_path / "t.mcap")


def _network(**kw):
    from participants.recording import NETWORK_KEYS

    d = dict.fromkeys(NETWORK_KEYS, None)
    d.update(inputs=600, inter_arrival_p50_ms=16.7, inter_arrival_p95_ms=30.1,
             inter_arrival_max_ms=48.0, rtt_p50_ms=152.0, rtt_p95_ms=175.0, lapses=1,
             stale_lapses=1, held_s=0.45)
    d.update(kw)
    return d


def test_the_network_summary_is_a_channel_of_its_own_and_reads_back(tmp_path):
    path = tmp_path / "n.mcap"
    rec = TrialRecorder(path, spec={})
    rec.write(sample(0.0, 0.0))
    rec.network(0.0, _network())
    rec.close(status="timeout", t_grasp=None, duration_s=0.0)
    r = read_trial(path)
    assert r.network == _network() and "/trial/network" in r.topics
    plain = tmp_path / "plain.mcap"  # a trial without one (an older file) reads back {}
    rec = TrialRecorder(plain, spec={})
    rec.write(sample(0.0, 0.0))
    rec.close(status="timeout", t_grasp=None, duration_s=0.0)
    assert read_trial(plain).network == {} and "/trial/network" not in read_trial(plain).topics


@pytest.mark.parametrize("bad, msg", [
    (dict(rtt_p50_ms=math.nan), "rtt_p50_ms must be a finite"), (dict(lapses="1"), "lapses must be"),
    (dict(held_s=True), "held_s must be"), (dict(extra=1.0), "extra"),
])
def test_a_bad_network_summary_is_refused(tmp_path, bad, msg):
    rec = TrialRecorder(tmp_path / "b.mcap", spec={})
    with pytest.raises(IAGFError, match=msg):
        rec.network(0.0, _network(**bad))
    rec.abort()
