"""One MCAP file per trial: the decision-step time series and the events, readable in Foxglove.

Channels (JSON messages with JSON-Schema schemas, log time = trial time t in ns):

* ``/trial/sample`` — one :class:`RecordedSample` per decision step: a_h, a_r, a_SA, x, ẋ [m, m/s],
  posterior P(g) over the goals, confidence C, arbitration β, field mode, hybrid radial length
  d_h, guidance force f_c [N], manipulability m(q), the events of that step, and ``device``:
  the input device whose live input drove that step (``gamepad`` | ``spacemouse`` |
  ``keyboard``; ``none`` while the input lease was not live; files recorded before this field
  read back ``unrecorded``).
* ``/trial/input`` — one message at the end (before the outcome): the trial's input devices
  (:data:`INPUT_KEYS`: the device its block allows, samples driven by each device and by none,
  input readings refused as from another device). Older files read back ``{}``.
* ``/trial/event`` — discrete events (``switch_prompt``, ``grasp``, ``timeout``, …) with data.
* ``/trial/outcome`` — one message at the end: status, t_grasp, duration.
* ``/trial/network`` — one message at the end (before the outcome): the trial's network
  quality as the server saw it (:data:`NETWORK_KEYS`: input inter-arrival p50/p95/max [ms],
  the page's reported round trip p50/p95 [ms], lease lapses and the time held after them [s];
  see ``app.session.netstats``). Files recorded before this channel existed read back with ``{}``.
* ``/trial/frame`` — one :class:`TrialFrame` every :data:`FRAME_PERIOD_S` of trial time: what
  the 3-D scene shows (joint positions q [rad], finger joints [m], item poses as their free
  joints' qpos, the IntGF / SinGF / fused field samples with mode, d_h, v_r, v_h, and the
  state the researcher's overlay and plots read). From it the replay
  (:mod:`app.watch.replay`) recomputes every body's pose with MuJoCo's forward kinematics of the
  same model, so a replayed frame is the frame the live view drew. Files recorded before this
  channel existed stay readable (:func:`read_trial`); they cannot be replayed.

The trial spec is stored as MCAP metadata ``trial``. The recorder writes ``<path>.part`` and
renames it to ``<path>`` only when the trial ends, so a finished path is always a complete,
indexed MCAP file and a crash leaves at most a ``.part`` file behind.
"""

from __future__ import annotations

import json
import math
import os
import struct
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap.writer import Writer

from iagf.devices import InputDevice
from iagf.errors import IAGFError
from iagf.field import FieldMode, FieldSample, FieldSource
from iagf.metrics import ALIGNMENT_RADIUS, TrialMetrics, trial_metrics
from iagf.records import project

_VEC2 = {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2}

#: What a sample names when no live input drove its step.
NO_DEVICE = "none"
#: The input devices a sample can name (``iagf.devices.InputDevice`` values) and :data:`NO_DEVICE`.
SAMPLE_DEVICES = (*(d.value for d in InputDevice), NO_DEVICE)

SAMPLE_SCHEMA = {
    "title": "iagf_sa.TrialSample",
    "type": "object",
    "properties": {
        "t": {"type": "number", "description": "trial time [s]"},
        "a_h": {**_VEC2, "description": "human action, next position [m]"},
        "a_r": {**_VEC2, "description": "robot action Σ P(g) a_g [m]"},
        "a_SA": {**_VEC2, "description": "blended action = x_d [m]"},
        "x": {**_VEC2, "description": "end-effector position in the desk plane [m]"},
        "x_dot": {**_VEC2, "description": "end-effector velocity [m/s]"},
        "posterior": {"type": "array", "items": {"type": "number"}, "description": "P(g), goals A, B, C"},
        "C": {"type": "number", "description": "intent confidence"},
        "beta": {"type": "number", "description": "arbitration β"},
        "field_mode": {"type": "string", "description": "none | passive | active"},
        "d_h": {"type": "number", "description": "hybrid field radial length along v_h"},
        "f_c": {**_VEC2, "description": "guidance force [N]"},
        "m": {"type": "number", "description": "manipulability m(q)"},
        "events": {"type": "array", "items": {"type": "string"}},
        "device": {"type": "string", "enum": list(SAMPLE_DEVICES),
                   "description": "input device whose live input drove this step; none: no live input"},
    },
    "required": ["t", "a_h", "a_r", "a_SA", "x", "x_dot", "posterior", "C", "beta",
                 "field_mode", "d_h", "f_c", "m", "events"],
}
EVENT_SCHEMA = {
    "title": "iagf_sa.TrialEvent", "type": "object",
    "properties": {"t": {"type": "number"}, "kind": {"type": "string"}, "data": {"type": "object"}},
    "required": ["t", "kind"],
}
OUTCOME_SCHEMA = {
    "title": "iagf_sa.TrialOutcome", "type": "object",
    "properties": {"status": {"type": "string"}, "t_grasp": {"type": ["number", "null"]},
                   "duration_s": {"type": "number"}},
    "required": ["status", "duration_s"],
}

#: The ``/trial/network`` message's keys (``app.session.netstats.NETWORK_FIELDS``; None: not measured).
NETWORK_KEYS = ("inputs", "inter_arrival_p50_ms", "inter_arrival_p95_ms", "inter_arrival_max_ms",
                "send_gap_max_ms", "owd_var_p95_ms", "rtt_p50_ms", "rtt_p95_ms",
                "lapses", "stale_lapses", "held_s")
NETWORK_SCHEMA = {
    "title": "iagf_sa.TrialNetwork", "type": "object",
    "properties": {k: {"type": ["number", "null"]} for k in NETWORK_KEYS},
    "required": list(NETWORK_KEYS),
}

#: The ``/trial/input`` message's keys: the block's allowed input device, decision-step samples
#: driven by each device (and by none), and readings refused as from another device.
INPUT_KEYS = ("allowed", *(f"samples_{d}" for d in SAMPLE_DEVICES), "wrong_device")
INPUT_SCHEMA = {
    "title": "iagf_sa.TrialInput", "type": "object",
    "properties": {"allowed": {"type": ["string", "null"]},
                   **{k: {"type": "integer", "minimum": 0} for k in INPUT_KEYS[1:]}},
    "required": list(INPUT_KEYS),
}


def input_summary(allowed: str | None, devices, wrong_device: int) -> dict:
    """The ``/trial/input`` message of a trial whose samples were driven by ``devices`` (one
    :data:`SAMPLE_DEVICES` name per decision step)."""
    devices = list(devices)
    bad = sorted({d for d in devices if d not in SAMPLE_DEVICES})
    if bad:
        raise IAGFError(f"sample devices must be among {SAMPLE_DEVICES}, got {bad}")
    if isinstance(wrong_device, bool) or not isinstance(wrong_device, int) or wrong_device < 0:
        raise IAGFError(f"wrong_device must be a count >= 0, got {wrong_device!r}")
    return {"allowed": allowed, **{f"samples_{d}": devices.count(d) for d in SAMPLE_DEVICES},
            "wrong_device": wrong_device}


def driving_device(summary: Mapping) -> str | None:
    """The device that drove most decision steps of a trial (None: no live input at all)."""
    counts = {d: int(summary.get(f"samples_{d}") or 0) for d in SAMPLE_DEVICES if d != "none"}
    best = max(counts, key=counts.get)
    return best if counts[best] > 0 else None


_FIELD_JSON = {
    "type": ["object", "null"],
    "description": "a field sample: mode (passive | active), source, d1, d2, d_h, v_r, v_h "
                   "(unit, plane), alpha and components (a hybrid's fused parts)",
}
FRAME_SCHEMA = {
    "title": "iagf_sa.TrialFrame",
    "type": "object",
    "properties": {
        "t": {"type": "number", "description": "trial time [s]"},
        "q": {"type": "array", "items": {"type": "number"}, "minItems": 7, "maxItems": 7,
              "description": "arm joint positions q [rad]"},
        "gripper": {**_VEC2, "description": "finger joint positions [m] (opening = their sum)"},
        "items": {"type": "object", "additionalProperties": {
            "type": "array", "items": {"type": "number"}, "minItems": 7, "maxItems": 7},
            "description": "item name -> free-joint qpos: position [m], quaternion (w, x, y, z)"},
        "x_dot": {**_VEC2, "description": "end-effector velocity [m/s]"},
        "v_h": {**_VEC2, "description": "human command velocity [m/s]"},
        "posterior": {"type": "array", "items": {"type": "number"}},
        "g_star": {"type": ["integer", "null"]},
        "C": {"type": "number"}, "beta": {"type": "number"}, "m": {"type": "number"},
        "f_c": {**_VEC2, "description": "guidance force [N]"},
        "grasp": {"type": "boolean", "description": "grasp command on"},
        "grasp_phase": {"type": "string"},
        "fields": {"type": "object", "properties": {k: _FIELD_JSON for k in ("IntGF", "SinGF", "fused")}},
    },
    "required": ["t", "q", "gripper", "items", "x_dot", "v_h", "posterior", "g_star", "C", "beta",
                 "m", "f_c", "grasp", "fields"],
}
#: The frame's vector fields (tuples of floats).
_FRAME_VECTORS = ("q", "gripper", "x_dot", "v_h", "posterior", "f_c")
#: Trial time between two scene frames [s] (40 Hz: the live view's publish rate).
FRAME_PERIOD_S = 0.025
#: The channels a recording can replay from, and what each holds (for "what is missing").
REPLAY_CHANNELS = {
    "/trial/sample": "the decision-step series (posterior, C, β, m, d_h) for the plots",
    "/trial/frame": "the scene frames (joint positions q, gripper opening, item poses, "
                    "field samples with mode/d_h/v_r)",
}
TRIAL_TOPICS = ("/trial/sample", "/trial/event", "/trial/outcome", "/trial/frame", "/trial/network",
                "/trial/input")

#: A sample's field mode: "none" (no field along v_h) or a :class:`iagf.field.FieldMode` value.
FIELD_MODES = ("none", *(m.value for m in FieldMode))
_VEC_FIELDS = ("a_h", "a_r", "a_SA", "x", "x_dot", "f_c")
_SCALAR_FIELDS = ("C", "beta", "d_h", "m")


def _vec2(name: str, v) -> tuple[float, float]:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (2,) or not np.all(np.isfinite(a)):
        raise IAGFError(f"RecordedSample.{name} must be 2 finite numbers, got {v!r}")
    return float(a[0]), float(a[1])


@dataclass(frozen=True)
class RecordedSample:
    """One decision step as a study records it on ``/trial/sample`` (units: [s], [m], [m/s], [N]).

    A projection of the trial's record of the step (:class:`iagf.trial.TrialSample`,
    :meth:`of_step`) plus what only the study knows: the events of the step [t_k, t_{k+1}) and
    the input device that drove it. Invariants: vectors are 2 finite floats (the study is
    planar), ``posterior`` a probability vector, ``field_mode`` one of :data:`FIELD_MODES`
    ("none": no field along v_h, then ``d_h`` is 0), ``device`` one of :data:`SAMPLE_DEVICES`.
    """

    t: float
    a_h: tuple[float, float]
    a_r: tuple[float, float]
    a_SA: tuple[float, float]
    x: tuple[float, float]
    x_dot: tuple[float, float]
    posterior: tuple[float, ...]
    C: float
    beta: float
    field_mode: str
    d_h: float
    f_c: tuple[float, float]
    m: float
    events: tuple[str, ...] = ()
    device: str = NO_DEVICE  # SAMPLE_DEVICES: the input device that drove this step

    def __post_init__(self) -> None:
        if self.device not in SAMPLE_DEVICES:
            raise IAGFError(f"RecordedSample.device must be one of {SAMPLE_DEVICES}, got {self.device!r}")
        object.__setattr__(self, "device", str(self.device))
        for n in _VEC_FIELDS:
            object.__setattr__(self, n, _vec2(n, getattr(self, n)))
        for n in ("t", *_SCALAR_FIELDS):
            v = getattr(self, n)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not math.isfinite(v):
                raise IAGFError(f"RecordedSample.{n} must be a finite number, got {v!r}")
            object.__setattr__(self, n, float(v))
        p = np.asarray(self.posterior, dtype=float).reshape(-1)
        if p.size == 0 or not np.all(np.isfinite(p)) or np.any(p < 0) or abs(p.sum() - 1) > 1e-6:
            raise IAGFError(f"RecordedSample.posterior must be a probability vector, got {self.posterior!r}")
        object.__setattr__(self, "posterior", tuple(float(v) for v in p))
        if self.field_mode not in FIELD_MODES:
            raise IAGFError(f"RecordedSample.field_mode must be one of {FIELD_MODES}, got {self.field_mode!r}")
        object.__setattr__(self, "field_mode", str(self.field_mode))
        object.__setattr__(self, "events", tuple(str(e) for e in self.events))

    @classmethod
    def of_step(cls, sample, *, events=(), device: str = NO_DEVICE) -> RecordedSample:
        """The recorded form of ``sample`` (an :class:`iagf.trial.TrialSample`): its fields by
        name (:func:`iagf.records.project`), no field along v_h (``field_mode`` None) as mode
        "none" with d_h 0; ``events``: the kinds of the step's events; ``device``: the input
        device whose live input drove the step (:data:`NO_DEVICE`: none)."""
        mode = sample.field_mode
        return project(sample, cls, events=events, device=device,
                       field_mode="none" if mode is None else str(getattr(mode, "value", mode)),
                       d_h=0.0 if sample.d_h is None else sample.d_h)

    def to_json(self) -> dict:
        return {"t": self.t, **{n: list(getattr(self, n)) for n in _VEC_FIELDS},
                "posterior": list(self.posterior), **{n: getattr(self, n) for n in _SCALAR_FIELDS},
                "field_mode": self.field_mode, "events": list(self.events), "device": self.device}


def field_to_json(f: FieldSample | None) -> dict | None:
    """A field sample as JSON (None stays None); :func:`field_from_json` inverts it exactly
    (floats round-trip through JSON bit for bit)."""
    if f is None:
        return None
    return {"mode": f.mode.value, "source": f.source, "d1": float(f.d1), "d2": float(f.d2),
            "d_h": float(f.d_h), "v_r": [float(v) for v in f.v_r], "v_h": [float(v) for v in f.v_h],
            "alpha": None if f.alpha is None else float(f.alpha),
            "components": [field_to_json(c) for c in f.components]}


def field_from_json(d: dict | None) -> FieldSample | None:
    if d is None:
        return None
    return FieldSample(mode=FieldMode(d["mode"]), d1=float(d["d1"]), d2=float(d["d2"]),
                       d_h=float(d["d_h"]), v_r=np.array(d["v_r"], dtype=float),
                       v_h=np.array(d["v_h"], dtype=float), source=FieldSource(d["source"]),
                       components=tuple(field_from_json(c) for c in d.get("components") or ()),
                       alpha=None if d.get("alpha") is None else float(d["alpha"]))


@dataclass(frozen=True, eq=False)
class TrialFrame:
    """What the scene shows at trial time ``t`` [s] (see ``/trial/frame`` above).

    q (7,) [rad]; gripper (2,) finger joints [m]; items: name -> free-joint qpos (7,)
    (position [m], unit quaternion w, x, y, z); x_dot, v_h (2,) [m/s]; f_c (2,) [N]; fields:
    "IntGF", "SinGF", "fused" -> :class:`iagf.field.FieldSample` or None. Vectors are tuples
    of floats and scalars floats, whatever they were given as (JSON round-trips bit for bit).
    """

    t: float
    q: tuple[float, ...]
    gripper: tuple[float, float]
    items: dict[str, tuple[float, ...]]
    x_dot: tuple[float, float]
    v_h: tuple[float, float]
    posterior: tuple[float, ...]
    g_star: int | None
    C: float
    beta: float
    m: float
    f_c: tuple[float, float]
    grasp: bool
    grasp_phase: str
    fields: dict[str, FieldSample | None]

    def __post_init__(self) -> None:
        for n in _FRAME_VECTORS:
            object.__setattr__(self, n, tuple(float(v) for v in getattr(self, n)))
        for n in ("t", "C", "beta", "m"):
            object.__setattr__(self, n, float(getattr(self, n)))

    @classmethod
    def of_trial(cls, trial, *, grasp: bool) -> TrialFrame:
        """The frame of an ``iagf.trial.Trial`` now (read on its owner's thread: a copy): the
        trial's state (:attr:`iagf.trial.Trial.state`) projected by name
        (:func:`iagf.records.project`) plus the joint and item positions.

        ``grasp``: the grasp command the session executes. The qpos layout is the desk
        scene's (:func:`iagf.sim.scene.build_model`): 7 arm joints, 2 finger joints, then one
        free joint ``item_<name>_free`` per item.
        """
        st = trial.state  # brings the kinematics up to date, as the live view's snapshot does
        model, qpos = trial.arm.model, trial.arm.data.qpos
        items = {}
        for g in trial.goal_positions:
            adr = int(model.jnt_qposadr[model.joint(f"item_{g}_free").id])
            items[g] = tuple(float(v) for v in qpos[adr:adr + 7])
        return project(st, cls, q=qpos[:7], gripper=(qpos[7], qpos[8]), items=items,
                       g_star=int(st.g_star) if trial.samples else None, grasp=bool(grasp),
                       grasp_phase=str(st.grasp_phase),
                       fields={"IntGF": st.intent, "SinGF": st.singular, "fused": st.field})

    def to_json(self) -> dict:
        return {"t": self.t, "q": list(self.q), "gripper": list(self.gripper),
                "items": {k: list(v) for k, v in self.items.items()}, "x_dot": list(self.x_dot),
                "v_h": list(self.v_h), "posterior": list(self.posterior), "g_star": self.g_star,
                "C": self.C, "beta": self.beta, "m": self.m, "f_c": list(self.f_c),
                "grasp": self.grasp, "grasp_phase": self.grasp_phase,
                "fields": {k: field_to_json(v) for k, v in self.fields.items()}}

    @classmethod
    def from_json(cls, d: dict) -> TrialFrame:
        return cls(t=float(d["t"]), q=tuple(d["q"]), gripper=tuple(d["gripper"]),
                   items={k: tuple(v) for k, v in d["items"].items()}, x_dot=tuple(d["x_dot"]),
                   v_h=tuple(d["v_h"]), posterior=tuple(d["posterior"]), g_star=d["g_star"],
                   C=float(d["C"]), beta=float(d["beta"]), m=float(d["m"]), f_c=tuple(d["f_c"]),
                   grasp=bool(d["grasp"]), grasp_phase=str(d.get("grasp_phase", "")),
                   fields={k: field_from_json(d["fields"].get(k)) for k in ("IntGF", "SinGF", "fused")})


def _ns(t: float) -> int:
    return max(0, int(round(t * 1e9)))


class TrialRecorder:
    """Writes one trial's MCAP file. Feed :meth:`write` once per decision step, then :meth:`close`."""

    def __init__(self, path: str | Path, *, spec: Mapping) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._part = self.path.with_name(self.path.name + ".part")
        self._f = open(self._part, "wb")
        self._w = Writer(self._f)
        self._w.start(profile="", library="iagf-sa")
        self._w.add_metadata("trial", {k: json.dumps(v) for k, v in dict(spec).items()})
        ch = {}
        for topic, schema in (("/trial/sample", SAMPLE_SCHEMA), ("/trial/event", EVENT_SCHEMA),
                              ("/trial/outcome", OUTCOME_SCHEMA),
                              ("/trial/frame", FRAME_SCHEMA)):
            sid = self._w.register_schema(schema["title"], "jsonschema", json.dumps(schema).encode())
            ch[topic] = self._w.register_channel(topic, "json", sid)
        self._ch = ch
        self._last_t = -math.inf
        self._seq = 0
        self.closed = False

    def _add(self, topic: str, t: float, payload: dict) -> None:
        if self.closed:
            raise IAGFError(f"recorder for {self.path.name} is closed")
        self._seq += 1
        self._w.add_message(self._ch[topic], _ns(t), json.dumps(payload).encode(), _ns(t), self._seq)

    def write(self, sample: RecordedSample) -> None:
        """One decision step's sample on ``/trial/sample``; its ``t`` must exceed the last one's."""
        if not isinstance(sample, RecordedSample):
            raise IAGFError(f"write() takes a RecordedSample, got {type(sample).__name__}")
        if sample.t <= self._last_t:
            raise IAGFError(f"RecordedSample.t must increase: {sample.t} after {self._last_t}")
        self._last_t = sample.t
        self._add("/trial/sample", sample.t, sample.to_json())

    def frame(self, frame: TrialFrame) -> None:
        """One scene frame on ``/trial/frame`` (log time = its trial time)."""
        if not isinstance(frame, TrialFrame):
            raise IAGFError(f"frame() takes a TrialFrame, got {type(frame).__name__}")
        self._add("/trial/frame", frame.t, frame.to_json())

    def event(self, t: float, kind: str, **data) -> None:
        self._add("/trial/event", t, {"t": float(t), "kind": str(kind), "data": data})

    def network(self, t: float, summary: Mapping) -> None:
        """The trial's network summary on ``/trial/network`` (keys :data:`NETWORK_KEYS`, each a
        finite number or None; anything else is refused)."""
        missing = [k for k in NETWORK_KEYS if k not in summary]
        if missing or set(summary) - set(NETWORK_KEYS):
            raise IAGFError(f"network summary must have exactly the keys {list(NETWORK_KEYS)}; "
                            f"missing {missing}, extra {sorted(set(summary) - set(NETWORK_KEYS))}")
        for k in NETWORK_KEYS:
            v = summary[k]
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))
                                  or not math.isfinite(v)):
                raise IAGFError(f"network summary {k} must be a finite number or None, got {v!r}")
        if "/trial/network" not in self._ch:  # registered when first written (older readers)
            sid = self._w.register_schema(NETWORK_SCHEMA["title"], "jsonschema",
                                          json.dumps(NETWORK_SCHEMA).encode())
            self._ch["/trial/network"] = self._w.register_channel("/trial/network", "json", sid)
        self._add("/trial/network", t, {k: summary[k] for k in NETWORK_KEYS})

    def input(self, t: float, summary: Mapping) -> None:
        """The trial's input devices on ``/trial/input`` (:func:`input_summary`; exactly the
        keys :data:`INPUT_KEYS`, counts ≥ 0)."""
        if set(summary) != set(INPUT_KEYS):
            raise IAGFError(f"input summary must have exactly the keys {list(INPUT_KEYS)}, "
                            f"got {sorted(summary)}")
        for k in INPUT_KEYS[1:]:
            v = summary[k]
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise IAGFError(f"input summary {k} must be a count >= 0, got {v!r}")
        if "/trial/input" not in self._ch:
            sid = self._w.register_schema(INPUT_SCHEMA["title"], "jsonschema",
                                          json.dumps(INPUT_SCHEMA).encode())
            self._ch["/trial/input"] = self._w.register_channel("/trial/input", "json", sid)
        self._add("/trial/input", t, {k: summary[k] for k in INPUT_KEYS})

    def close(self, *, status: str, t_grasp: float | None, duration_s: float) -> Path:
        """Write the outcome, finish the file and move it to its final path."""
        self._add("/trial/outcome", duration_s, {"status": status, "t_grasp": t_grasp,
                                                 "duration_s": float(duration_s)})
        self._w.finish()
        self._f.flush()
        os.fsync(self._f.fileno())
        self._f.close()
        os.replace(self._part, self.path)
        self.closed = True
        return self.path

    def abort(self) -> None:
        """Discard the partial file (trial abandoned)."""
        if not self.closed:
            self._f.close()
            self._part.unlink(missing_ok=True)
            self.closed = True

    def __enter__(self) -> TrialRecorder:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self.abort()


class RecordingError(IAGFError):
    """A file that is not a readable IAGF-SA trial recording; the message names the problem."""


#: The first bytes of every MCAP file.
MCAP_MAGIC = b"\x89MCAP0\r\n"


@dataclass(frozen=True)
class TrialRecording:
    """A trial read back: spec, the sample series as arrays, events and outcome.

    ``frames``: the scene frames (``/trial/frame``), read only with ``read_trial(frames=True)``;
    ``topics``: every channel the file has.
    """

    spec: dict
    series: dict[str, np.ndarray]  # t (N,), vectors (N, 2), posterior (N, G), scalars (N,)
    field_mode: tuple[str, ...]
    step_events: tuple[tuple[str, ...], ...]
    events: tuple[dict, ...]
    outcome: dict = field(default_factory=dict)
    frames: tuple[TrialFrame, ...] = ()
    topics: tuple[str, ...] = ()
    network: dict = field(default_factory=dict)  # /trial/network ({} in older files)
    devices: tuple[str, ...] = ()  # per sample: SAMPLE_DEVICES, or "unrecorded" (older files)
    input: dict = field(default_factory=dict)  # /trial/input ({} in older files)

    def metrics(self, goal_xy, *, radius: float = ALIGNMENT_RADIUS) -> TrialMetrics:
        s = self.series
        return trial_metrics(s["t"], s["x"], s["a_h"], s["a_r"], s["m"], goal_xy,
                             t_grasp=self.outcome.get("t_grasp"), radius=radius)

    def missing_for_replay(self) -> dict[str, str]:
        """Channel -> what it would hold, for each channel the replay needs that this file lacks."""
        return {t: what for t, what in REPLAY_CHANNELS.items() if t not in self.topics}


def read_trial(path: str | Path, *, frames: bool = False) -> TrialRecording:
    """Read a trial's MCAP file. Raises :class:`RecordingError` naming the problem for a missing
    file, a file that is not MCAP, a truncated or damaged MCAP file, an MCAP file of another
    tool (no ``/trial/sample`` channel) and a message that does not match its schema."""
    from mcap.exceptions import McapError

    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"no trial recording at {path}")
    with open(path, "rb") as f:
        head = f.read(len(MCAP_MAGIC))
    if head != MCAP_MAGIC:
        raise RecordingError(f"{path} is not an MCAP file (it does not start with the MCAP magic bytes)")
    samples, evs, outcome, spec, frame_list, network, inputs = [], [], {}, {}, [], {}, {}
    topics: set[str] = set()
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            header = reader.get_header()
            summary = reader.get_summary()
            if summary is None:
                raise RecordingError(f"{path} is a truncated MCAP file (no summary section); "
                                     "a trial still being recorded is a '.part' file")
            topics = {c.topic for c in summary.channels.values()}
            if "/trial/sample" not in topics:
                raise RecordingError(
                    f"{path} is an MCAP file but not an IAGF-SA trial recording: it has no "
                    f"/trial/sample channel (channels: {sorted(topics) or 'none'}; written by "
                    f"{header.library or 'an unnamed library'!r})")
            for md in reader.iter_metadata():
                if md.name == "trial":
                    spec = {k: json.loads(v) for k, v in md.metadata.items()}
            wanted = [t for t in TRIAL_TOPICS if frames or t != "/trial/frame"]
            for _schema, channel, message in reader.iter_messages(topics=wanted, log_time_order=True):
                payload = json.loads(message.data)
                if channel.topic == "/trial/sample":
                    samples.append(payload)
                elif channel.topic == "/trial/event":
                    evs.append(payload)
                elif channel.topic == "/trial/outcome":
                    outcome = payload
                elif channel.topic == "/trial/frame":
                    frame_list.append(TrialFrame.from_json(payload))
                elif channel.topic == "/trial/network":
                    network = payload
                elif channel.topic == "/trial/input":
                    inputs = payload
    except RecordingError:
        raise
    except (McapError, EOFError, struct.error, ValueError, OSError) as exc:
        raise RecordingError(f"{path} is a truncated or damaged MCAP file "
                             f"({type(exc).__name__}: {exc})") from exc
    except (KeyError, TypeError, IAGFError) as exc:
        raise RecordingError(f"{path}: a message does not match the IAGF-SA trial schema "
                             f"({type(exc).__name__}: {exc})") from exc
    try:
        series: dict[str, np.ndarray] = {"t": np.array([s["t"] for s in samples], dtype=float)}
        for n in _VEC_FIELDS:
            series[n] = np.array([s[n] for s in samples], dtype=float).reshape(-1, 2)
        for n in _SCALAR_FIELDS:
            series[n] = np.array([s[n] for s in samples], dtype=float)
        series["posterior"] = np.array([s["posterior"] for s in samples], dtype=float)
        modes = tuple(s["field_mode"] for s in samples)
        step_events = tuple(tuple(s["events"]) for s in samples)
        devices = tuple(str(s.get("device", "unrecorded")) for s in samples)
    except (KeyError, TypeError, ValueError) as exc:
        raise RecordingError(f"{path}: a /trial/sample message does not match the IAGF-SA "
                             f"trial schema ({type(exc).__name__}: {exc})") from exc
    return TrialRecording(spec, series, modes, step_events, tuple(evs), outcome,
                          frames=tuple(frame_list), topics=tuple(sorted(topics)), network=network,
                          devices=devices, input=inputs)
