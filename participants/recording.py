"""One MCAP file per trial: the decision-step time series and the events, readable in Foxglove.

Channels (JSON messages with JSON-Schema schemas, log time = trial time t in ns):

* ``/trial/sample`` — one :class:`TrialSample` per decision step: a_h, a_r, a_SA, x, ẋ [m, m/s],
  posterior P(g) over the goals, confidence C, arbitration β, field mode, hybrid radial length
  d_h, guidance force f_c [N], manipulability m(q), and the events of that step.
* ``/trial/event`` — discrete events (``switch_prompt``, ``grasp``, ``timeout``, …) with data.
* ``/trial/outcome`` — one message at the end: status, t_grasp, duration.

The trial spec is stored as MCAP metadata ``trial``. The recorder writes ``<path>.part`` and
renames it to ``<path>`` only when the trial ends, so a finished path is always a complete,
indexed MCAP file and a crash leaves at most a ``.part`` file behind.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap.writer import Writer

from iagf.errors import IAGFError
from iagf.metrics import ALIGNMENT_RADIUS, TrialMetrics, trial_metrics

_VEC2 = {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2}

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

FIELD_MODES = ("none", "passive", "active")
_VEC_FIELDS = ("a_h", "a_r", "a_SA", "x", "x_dot", "f_c")
_SCALAR_FIELDS = ("C", "beta", "d_h", "m")


def _vec2(name: str, v) -> tuple[float, float]:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (2,) or not np.all(np.isfinite(a)):
        raise IAGFError(f"TrialSample.{name} must be 2 finite numbers, got {v!r}")
    return float(a[0]), float(a[1])


@dataclass(frozen=True)
class TrialSample:
    """One decision step of a trial (units: [s], [m], [m/s], [N])."""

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

    def __post_init__(self) -> None:
        for n in _VEC_FIELDS:
            object.__setattr__(self, n, _vec2(n, getattr(self, n)))
        for n in ("t", *_SCALAR_FIELDS):
            v = getattr(self, n)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not math.isfinite(v):
                raise IAGFError(f"TrialSample.{n} must be a finite number, got {v!r}")
            object.__setattr__(self, n, float(v))
        p = np.asarray(self.posterior, dtype=float).reshape(-1)
        if p.size == 0 or not np.all(np.isfinite(p)) or np.any(p < 0) or abs(p.sum() - 1) > 1e-6:
            raise IAGFError(f"TrialSample.posterior must be a probability vector, got {self.posterior!r}")
        object.__setattr__(self, "posterior", tuple(float(v) for v in p))
        if self.field_mode not in FIELD_MODES:
            raise IAGFError(f"TrialSample.field_mode must be one of {FIELD_MODES}, got {self.field_mode!r}")
        object.__setattr__(self, "events", tuple(str(e) for e in self.events))

    def to_json(self) -> dict:
        return {"t": self.t, **{n: list(getattr(self, n)) for n in _VEC_FIELDS},
                "posterior": list(self.posterior), **{n: getattr(self, n) for n in _SCALAR_FIELDS},
                "field_mode": self.field_mode, "events": list(self.events)}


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
                              ("/trial/outcome", OUTCOME_SCHEMA)):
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

    def write(self, sample: TrialSample) -> None:
        if not isinstance(sample, TrialSample):
            raise IAGFError(f"write() takes a TrialSample, got {type(sample).__name__}")
        if sample.t <= self._last_t:
            raise IAGFError(f"TrialSample.t must increase: {sample.t} after {self._last_t}")
        self._last_t = sample.t
        self._add("/trial/sample", sample.t, sample.to_json())

    def event(self, t: float, kind: str, **data) -> None:
        self._add("/trial/event", t, {"t": float(t), "kind": str(kind), "data": data})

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


@dataclass(frozen=True)
class TrialRecording:
    """A trial read back: spec, the sample series as arrays, events and outcome."""

    spec: dict
    series: dict[str, np.ndarray]  # t (N,), vectors (N, 2), posterior (N, G), scalars (N,)
    field_mode: tuple[str, ...]
    step_events: tuple[tuple[str, ...], ...]
    events: tuple[dict, ...]
    outcome: dict = field(default_factory=dict)

    def metrics(self, goal_xy, *, radius: float = ALIGNMENT_RADIUS) -> TrialMetrics:
        s = self.series
        return trial_metrics(s["t"], s["x"], s["a_h"], s["a_r"], s["m"], goal_xy,
                             t_grasp=self.outcome.get("t_grasp"), radius=radius)


def read_trial(path: str | Path) -> TrialRecording:
    path = Path(path)
    if not path.is_file():
        raise IAGFError(f"no trial recording at {path}")
    samples, evs, outcome, spec = [], [], {}, {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for md in reader.iter_metadata():
            if md.name == "trial":
                spec = {k: json.loads(v) for k, v in md.metadata.items()}
        for _schema, channel, message in reader.iter_messages(log_time_order=True):
            payload = json.loads(message.data)
            if channel.topic == "/trial/sample":
                samples.append(payload)
            elif channel.topic == "/trial/event":
                evs.append(payload)
            elif channel.topic == "/trial/outcome":
                outcome = payload
    series: dict[str, np.ndarray] = {"t": np.array([s["t"] for s in samples], dtype=float)}
    for n in _VEC_FIELDS:
        series[n] = np.array([s[n] for s in samples], dtype=float).reshape(-1, 2)
    for n in _SCALAR_FIELDS:
        series[n] = np.array([s[n] for s in samples], dtype=float)
    series["posterior"] = np.array([s["posterior"] for s in samples], dtype=float)
    return TrialRecording(spec, series, tuple(s["field_mode"] for s in samples),
                          tuple(tuple(s["events"]) for s in samples), tuple(evs), outcome)
