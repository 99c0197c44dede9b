"""The snapshot's projections: a free-play Snapshot is the trial's state projected by name, and
what a participant's page receives is the whitelist ParticipantState — a field added to a
snapshot (or to a subclass of it) never reaches the page."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from app.session.engine import ParticipantState, Snapshot, participant_state
from app.session.input import DeviceInput, InputLease
from iagf.devices import InputDevice
from iagf.errors import IAGFError
from iagf.field import FieldMode, FieldSample, FieldSource


def _lease():
    lease = InputLease()
    lease.grant(DeviceInput(seq=7, t_client=5.0, u=(0.3, -0.2), grasp=False,
                            device=InputDevice.KEYBOARD), 1.0)
    return lease.command(1.0)


def _fused() -> FieldSample:
    return FieldSample(mode=FieldMode.PASSIVE, d1=2.0, d2=1.0, d_h=2.5, v_r=np.array([1.0, 0.0]),
                       v_h=np.array([0.8, 0.6]), source=FieldSource.HYBRID)


def _base(**kw) -> dict:
    d = dict(t=1.25, method="IAGF-SA", body_names=("panda_link0",), body_pos=np.zeros((1, 3)),
             body_quat=np.array([[1.0, 0, 0, 0]]), x=np.array([0.4512345678, -0.0123456]),
             x_dot=np.array([0.0312345, 0.0]), z=0.21, v_h=np.array([0.123456, -0.05]),
             goals=("A", "B", "C"), goal_pos=np.zeros((3, 2)), posterior=np.array([0.7, 0.2, 0.1]),
             g_star=0, C=0.6, beta=0.4, m=0.07, fields={"IntGF": None, "SinGF": None, "fused": _fused()},
             f_c=np.array([-3.0, 1.0]), grasp=False, lease=_lease(), events=("0.5s switch_prompt B",))
    d.update(kw)
    return d


#: A study-like snapshot made on the fly: a Snapshot subclass with the study's labels.
LabelledSnapshot = dataclasses.make_dataclass(
    "LabelledSnapshot", [("mode_label", str, dataclasses.field(default="")),
                         ("study", dict, dataclasses.field(default_factory=dict))],
    bases=(Snapshot,), frozen=True, eq=False)

STUDY = {"state": "running", "t_trial": 1.25, "prompt": None}


def _expected_to_json(s) -> dict:
    """The participant's state as study mode sends it (the hand-written message)."""
    return {"t": s.t, "method": s.mode_label, "x": s.x.tolist(), "z": s.z, "study": s.study}


def _expected_feedback(s, t_echo: float, rumble: float) -> dict:
    lease = s.lease
    return {"type": "state", "seq": lease.seq, "t": t_echo, "live": lease.live,
            "reason": lease.reason, "x": [round(float(v), 5) for v in s.x],
            "v_h": [round(float(v), 4) for v in s.v_h], "method": s.mode_label,
            "x_dot": [round(float(v), 5) for v in s.x_dot],
            "rumble": round(rumble, 3), "study": s.study}


def test_participant_state_sends_exactly_the_study_messages():
    snap = LabelledSnapshot(**_base(), mode_label="Mode 2", study=STUDY)
    p = participant_state(snap, rumble=0.123456)
    assert isinstance(p, ParticipantState)
    assert json.dumps(p.to_json()) == json.dumps(_expected_to_json(snap))
    assert json.dumps(p.input_feedback(t_echo=5.0)) == json.dumps(_expected_feedback(snap, 5.0, 0.123456))
    assert participant_state(snap).input_feedback(t_echo=5.0)["rumble"] == 0.0


def test_participant_state_never_names_the_method_or_a_field_quantity():
    snap = LabelledSnapshot(**_base(), mode_label="Mode 1", study=STUDY)
    p = participant_state(snap)
    for msg in (p.to_json(), p.input_feedback(t_echo=5.0)):
        text = json.dumps(msg)
        assert "IAGF" not in text and msg["method"] == "Mode 1"
        for leak in ("posterior", "C", "beta", "f_c", "fields", "resistance", "d_h", "g_star", "m"):
            assert leak not in msg
    declared = {f.name for f in dataclasses.fields(ParticipantState)}
    assert declared == {"t", "x", "z", "x_dot", "v_h", "lease", "mode_label", "study", "rumble"}


def test_a_field_added_to_a_snapshot_does_not_reach_the_participant():
    plain = LabelledSnapshot(**_base(), mode_label="Mode 3", study=STUDY)
    Wider = dataclasses.make_dataclass(
        "Wider", [("secret_method", str, dataclasses.field(default="IAGF-SA")),
                  ("d_h", float, dataclasses.field(default=2.5)),
                  ("confidence_shown", float, dataclasses.field(default=0.9))],
        bases=(LabelledSnapshot,), frozen=True, eq=False)
    wider = Wider(**_base(), mode_label="Mode 3", study=STUDY)
    a, b = participant_state(plain, rumble=0.5), participant_state(wider, rumble=0.5)
    assert a.to_json() == b.to_json()
    assert a.input_feedback(t_echo=2.0) == b.input_feedback(t_echo=2.0)
    assert "IAGF" not in json.dumps(b.to_json()) + json.dumps(b.input_feedback(t_echo=2.0))


def test_a_snapshot_without_a_label_is_refused_unless_one_is_given():
    snap = Snapshot(**_base())
    with pytest.raises(IAGFError, match="mode_label"):
        participant_state(snap, study=STUDY)
    p = participant_state(snap, mode_label="Mode 1", study=STUDY)
    assert p.to_json()["method"] == "Mode 1"


def test_snapshot_normalises_its_numbers():
    snap = Snapshot(**_base(t=np.float64(2.0), C=np.float32(0.5), v_h=[0.1, 0.2], posterior=(0.5, 0.5, 0.0)))
    assert type(snap.t) is float and type(snap.C) is float
    assert snap.v_h.dtype == float and isinstance(snap.posterior, np.ndarray)
    x_dot = np.array([0.1, 0.0])
    f_c = np.array([1.0, 2.0])
    snap = Snapshot(**_base(x_dot=x_dot, f_c=f_c))
    assert snap.x_dot is x_dot and snap.f_c is f_c  # a float array stays the same object


def test_resistance_only_where_the_method_applies_the_field():
    assert Snapshot(**_base()).resistance == pytest.approx(2.5 / 4.0)
    for method in ("SA", "NA", ""):  # "": a replay of a file that names no method
        assert Snapshot(**_base(method=method)).resistance == 0.0


def test_free_play_snapshot_is_the_trial_state_projected():
    from app.session.trial_engine import TrialEngine

    eng = TrialEngine("IAGF-SA", policy="analytic")
    eng.command(np.array([0.0, 0.1]), False)
    for _ in range(150):
        eng.tick()
    lease = _lease()
    snap = eng.observe(method="IAGF-SA", lease=lease)
    st = eng.trial.state
    for name in ("x", "x_dot", "v_h", "posterior", "f_c"):
        np.testing.assert_array_equal(getattr(snap, name), getattr(st, name))
    for name in ("t", "z", "C", "beta", "m"):
        assert getattr(snap, name) == float(getattr(st, name)) and type(getattr(snap, name)) is float
    assert snap.dims == st.dims == 2 and snap.lease is lease and snap.method == "IAGF-SA"
    assert snap.fields == {"IntGF": st.intent, "SinGF": st.singular, "fused": st.field}
    assert snap.g_star == int(st.g_star) and snap.grasp is False
    assert snap.to_json()["events"] == list(snap.events)
