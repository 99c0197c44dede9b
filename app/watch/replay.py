"""A recorded trial as a sequence of scene snapshots: what the live view drew, from its MCAP file.

The recording's ``/trial/frame`` channel (:class:`participants.recording.TrialFrame`) holds,
every :data:`participants.recording.FRAME_PERIOD_S` of trial time, the arm's joint positions,
the finger joints, the items' free-joint poses and the field samples. A :class:`TrialReplay`
rebuilds the trial's MuJoCo model (its layout, jittered by its seed, as
:class:`iagf.sim.arm.SimArm` builds it), writes a frame's qpos and runs ``mj_kinematics``:
the body poses and the TCP are then those the live session's snapshot had at that trial time
(the live snapshot reads the kinematics of the current qpos too), bit for bit. The result is an
:class:`app.session.engine.Snapshot`, drawn by the same :class:`app.view.scene.SceneView` as the live view.

Invariants: frames are in increasing trial time; :meth:`TrialReplay.frame_index` of a time
``t`` [s] is the last frame at or before ``t`` (the first frame before it); nothing here
reads a clock or touches the network.
"""

from __future__ import annotations

import bisect
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from app.session.engine import Snapshot
from app.session.input import LeasedCommand
from app.session.trial_engine import rendered_bodies
from iagf.errors import IAGFError
from iagf.events import EventKind
from participants.recording import RecordingError, TrialFrame, TrialRecording, read_trial

#: The lease a replayed snapshot carries (nobody drives a replay).
REPLAY_LEASE = LeasedCommand(u=(0.0, 0.0), grasp=False, live=False, reason="replay", seq=-1,
                             t_client=0.0, expired_at=None)


class ReplayUnavailable(RecordingError):
    """A readable recording that cannot be replayed (the message says what it lacks)."""


#: The timeline's label of each event kind ({goal}: the goal it concerns); a kind not here
#: (a refused command, a kind this version does not know) is labelled with its name.
MARK_LABELS = {EventKind.SWITCH_PROMPT: "prompt → {goal}", EventKind.GRASP_START: "grasp",
               EventKind.GRASP_SUCCESS: "grasped {goal}", EventKind.GRASP_WRONG: "wrong item {goal}",
               EventKind.GRASP_MISSED: "grasp missed", EventKind.TIMEOUT: "timeout"}


@dataclass(frozen=True)
class EventMark:
    """A trial event on the timeline: time [s], kind (an :class:`iagf.events.EventKind`, or the
    recorded word where it is none), label."""

    t: float
    kind: EventKind | str
    label: str


def event_marks(events: tuple[dict, ...]) -> tuple[EventMark, ...]:
    """The recording's events as timeline marks (prompts name the new goal)."""
    out = []
    for e in events:
        raw = str(e.get("kind", ""))
        try:
            kind: EventKind | str = EventKind(raw)
        except ValueError:
            kind = raw
        goal = (e.get("data") or {}).get("goal")
        label = MARK_LABELS[kind].format(goal=goal) if kind in MARK_LABELS else raw
        out.append(EventMark(float(e.get("t", 0.0)), kind, label))
    return tuple(out)


def _recording_dims(spec: dict, first: TrialFrame, source: str) -> int:
    """The recording's mode: the trial spec's ``dims`` (2 where it has none: every planar
    recording), which its frames' vectors must match (v_h, x_dot, f_c of that length)."""
    dims = spec.get("dims", 2)
    if isinstance(dims, bool) or dims not in (2, 3):
        raise ReplayUnavailable(f"{source}: the trial spec's dims must be 2 or 3, got {dims!r}")
    for name in ("v_h", "x_dot", "f_c"):
        if len(getattr(first, name)) != dims:
            raise ReplayUnavailable(f"{source}: the frames' {name} has {len(getattr(first, name))} "
                                    f"components, the trial spec says dims {dims}")
    return int(dims)


class TrialReplay:
    """One recorded trial, ready to be drawn at any trial time. Thread-safe (one lock around
    the MuJoCo data that :meth:`snapshot` writes)."""

    def __init__(self, recording: TrialRecording, *, source: str = "") -> None:
        import mujoco

        from iagf.sim.scene import LAYOUTS, build_model

        self.source = source
        missing = recording.missing_for_replay()
        if missing:
            what = "; ".join(f"{t}: {w}" for t, w in missing.items())
            raise ReplayUnavailable(
                f"{source or 'this recording'} cannot be replayed: it lacks {what} "
                "(recorded before replay frames were added; its samples, events and outcome "
                "are still readable)")
        if not recording.frames:
            raise ReplayUnavailable(f"{source or 'this recording'} has a /trial/frame channel "
                                    "but no frames: nothing to replay")
        spec = recording.spec
        layout, seed = spec.get("layout", "default"), spec.get("seed")
        if layout not in LAYOUTS:
            raise ReplayUnavailable(f"{source}: unknown layout {layout!r} in the trial spec; "
                                    f"valid: {sorted(LAYOUTS)}")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
            raise ReplayUnavailable(f"{source}: the trial spec's seed must be an integer, got {seed!r}")
        lay = LAYOUTS[layout] if seed is None else LAYOUTS[layout].jittered(seed)
        self.dims = _recording_dims(spec, recording.frames[0], source)
        if self.dims not in getattr(lay, "dims", (2,)):
            raise ReplayUnavailable(f"{source}: the trial spec's layout {layout!r} does not support "
                                    f"the {self.dims}-D mode the recording is of")
        self.layout = lay
        self.model = build_model(lay)
        self._data = mujoco.MjData(self.model)
        self._mj = mujoco
        self.recording = recording
        self.frames: tuple[TrialFrame, ...] = recording.frames
        self.times = [f.t for f in self.frames]
        self.names, self._ids = rendered_bodies(self.model)
        self.goals = tuple(sorted(self.frames[0].items))
        self._qadr = {g: int(self.model.jnt_qposadr[self.model.joint(f"item_{g}_free").id])
                      for g in self.goals}
        if self.model.nq != 9 + 7 * len(self.goals):
            raise ReplayUnavailable(f"{source}: the frames' items {self.goals} do not match the "
                                    f"scene's {self.model.nq} joint coordinates")
        self._site = self.model.site("tcp").id
        self.marks = event_marks(recording.events)
        self._lock = threading.Lock()

    @classmethod
    def open(cls, path: str | Path) -> TrialReplay:
        """Read ``path`` and prepare it; :class:`participants.recording.RecordingError` (an
        :class:`iagf.errors.IAGFError`) names what is wrong with a file that cannot be replayed."""
        try:
            return cls(read_trial(path, frames=True), source=str(path))
        except (KeyError, ValueError, TypeError) as exc:  # a frame that does not fit the scene
            raise RecordingError(f"{path}: its frames do not fit the desk scene "
                                 f"({type(exc).__name__}: {exc})") from exc

    @property
    def duration(self) -> float:
        """Trial time [s] of the last frame."""
        return self.times[-1]

    def frame_index(self, t: float) -> int:
        """Index of the last frame at or before ``t`` [s] (0 before the first)."""
        return max(0, bisect.bisect_right(self.times, float(t)) - 1)

    def snapshot(self, index: int) -> Snapshot:
        """The scene snapshot of frame ``index`` (body poses from MuJoCo kinematics of its qpos)."""
        if not 0 <= index < len(self.frames):
            raise IAGFError(f"frame index must be in [0, {len(self.frames)}), got {index}")
        f = self.frames[index]
        with self._lock:
            d = self._data
            d.qpos[:7] = f.q
            d.qpos[7:9] = f.gripper
            for g, adr in self._qadr.items():
                d.qpos[adr:adr + 7] = f.items[g]
            self._mj.mj_kinematics(self.model, d)
            body_pos = d.xpos[self._ids].copy()
            body_quat = d.xquat[self._ids].copy()
            tcp = d.site_xpos[self._site].copy()
        if self.dims == 3:  # the goal points where the items stand in this frame, the TCP in space
            from iagf.sim.scene import goal_point

            items = {it.name: it for it in self.layout.items}
            goal_pos = np.array([goal_point(items[g], f.items[g][:3]) for g in self.goals], dtype=float)
            x = tcp.copy()
        else:
            goal_pos = np.array([f.items[g][:2] for g in self.goals], dtype=float)
            x = tcp[:2].copy()
        events = tuple(m.label for m in self.marks if m.t <= f.t)[-4:]
        return Snapshot(
            t=f.t, method=str(self.recording.spec.get("method", "")), body_names=self.names,
            body_pos=body_pos, body_quat=body_quat, x=x, x_dot=np.array(f.x_dot), dims=self.dims,
            z=float(tcp[2]), v_h=np.array(f.v_h), goals=self.goals, goal_pos=goal_pos,
            posterior=np.array(f.posterior), g_star=f.g_star, C=f.C, beta=f.beta, m=f.m,
            fields=dict(f.fields), f_c=np.array(f.f_c), grasp=f.grasp, lease=REPLAY_LEASE,
            events=events)

    def snapshot_at(self, t: float) -> Snapshot:
        return self.snapshot(self.frame_index(t))

    def series_until(self, t: float) -> dict[str, np.ndarray]:
        """The decision-step series (``/trial/sample``) with sample time <= ``t`` [s]."""
        s = self.recording.series
        n = int(np.searchsorted(s["t"], float(t), side="right"))
        return {k: v[:n] for k, v in s.items()}

    def summary(self) -> dict[str, Any]:
        spec, out = self.recording.spec, self.recording.outcome
        return {"participant": spec.get("participant"), "index": spec.get("index"),
                "method": spec.get("method"), "mode_label": spec.get("mode_label"),
                "task": spec.get("task"), "device": spec.get("device"),
                "scenario": spec.get("scenario"), "status": out.get("status"),
                "layout": spec.get("layout", "default"), "dims": self.dims,
                "duration_s": self.duration, "frames": len(self.frames),
                "marks": [(m.t, m.label) for m in self.marks]}
