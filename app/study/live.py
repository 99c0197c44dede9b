"""Live study trials: a participant's scheduled trial run in their browser session.

Flow of one trial (the participant page is ``web_assets/study/participant.js``, the trial page
``web_assets/study/study-live.js``)::

    POST /study/api/me/trials/{i}/live   StudyService.begin_trial → a LiveBinding with a fresh,
                                         server-made tab id (an unguessable capability)
    GET  /study/session/{tab}            the 3-D page (viser client + input script + study script)
    WS   /study/session/{tab}            viser connects → SessionRegistry asks plan_for(tab) →
                                         a Session whose engine is a StudyTrialEngine (the
                                         scheduled method, task, device, seed, timeout) and whose
                                         view is the participant's scene (no overlay, no panel)
    WS   /ws/input?tab=…                 the participant's device input, and the state back,
                                         with a ``study`` part: trial time, switch prompts, end
    POST /study/api/me/live/{tab}/go     the trial clock starts (the page counts down first)
    … the trial ends by a server-detected grasp of the final goal or by its timeout …
    the recorder thread closes the MCAP file and commits the trial (StudyService.end_trial,
    metrics computed here from ``Trial.metrics()``, never taken from the browser); the state
    says ``committed`` and the page goes back to ``/study/`` for the next step.

One pipeline: the engine only drives :class:`iagf.trial.Trial`; the session's loop thread owns
it. Everything slow (MCAP writes, fsync, the database commit) runs on the binding's recorder
thread, fed through a queue, so it never delays a 1 ms tick.

A session that ends before its trial is committed (tab closed, reloaded, network lost, a
newer attempt) abandons the trial: its partial recording is discarded and the trial stays
``running`` in the store, so the participant resumes at it (StudyService.next_step). A server
crash leaves the same state (plus a ``.part`` file the next attempt overwrites).

Blinding (a property of study mode): nothing the participant's browser receives or shows
differs by method except the arm's motion. The session reports the block's "Mode k" label as
its method; every message on the input socket has the same fields with the same meaning under
NA, SA and IAGF-SA (:meth:`StudySnapshot.input_feedback`: no field resistance; a ``rumble``
that is 0 unless :attr:`StudySettings.rumble` turns it on for every method alike, and then
computed from the arm's motion and the participant's own command only); the participant's
scene has neither the field overlay nor the researcher panel; the switching line is never
drawn (it exists only inside the trial). Free play (with its method selector) is closed in
study mode unless :attr:`StudySettings.free_play` opens it.

A trial's tab id is in its page's address; driving the trial also needs the tab's input key
(:class:`app.web.security.TabKeys`), which only the bound participant receives (``input_key`` of
``POST …/trials/{i}/live`` and ``GET /api/me/live/{tab}``).
"""

from __future__ import annotations

import logging
import queue
import secrets
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.session.engine import Snapshot
from app.session.input import DEVICE_WORDS, InputLease, LeasedCommand, input_device_for
from app.session.session import SessionPlan, SessionRefused
from app.session.trial_engine import rendered_bodies
from iagf.config import IAGFConfig
from iagf.errors import IAGFError
from iagf.metrics import TrialMetrics
from iagf.sim.scene import ITEM_NAMES
from participants.recording import FRAME_PERIOD_S, TrialFrame, TrialRecorder, input_summary
from participants.recording import TrialSample as RecordedSample
from participants.storage import ParticipantRow, TrialRow, TrialStatus
from participants.study_service import StudyService

log = logging.getLogger("iagf.app.study")

#: Trial outcome of :class:`iagf.trial.Trial` → trial status in the store.
STATUS_OF_OUTCOME = {"success": TrialStatus.COMPLETED, "timeout": TrialStatus.TIMEOUT,
                     "wrong_item": TrialStatus.WRONG_ITEM}
#: A binding whose page never connected is forgotten after this [s].
BINDING_TTL_S = 600.0
#: Lease reasons that pause a running trial at once (StudyTrialEngine.lease_changed).
PAUSE_REASONS = ("hidden", "disconnected")
#: A lease that has been stale this long pauses it too [s]: inputs stopped arriving on a socket
#: that stayed open; 1 s is ~7 lease periods, past the lapses a busy browser or network makes.
PAUSE_STALE_S = 1.0
#: The trial state names a refused device (``input.wrong_device``) for this long after its last
#: refused reading [s]: long enough for the page to show it, short enough to clear once the
#: participant stops using the wrong device.
WRONG_DEVICE_NOTICE_S = 1.0


class BindingState:
    WAITING = "waiting"  # made; the page has not connected yet
    READY = "ready"  # the session runs; the trial clock waits for "go"
    RUNNING = "running"  # the trial clock runs
    ENDED = "ended"  # the trial ended; the recorder is committing it
    COMMITTED = "committed"  # stored: the page moves on
    ABANDONED = "abandoned"  # the session ended before the commit; the trial will be re-run
    FAILED = "failed"  # the commit failed (see error); the trial will be re-run


@dataclass
class LiveBinding:
    """One attempt at one scheduled trial, bound to a server-made tab id."""

    tab: str
    participant: ParticipantRow
    trial: TrialRow
    n_trials: int
    created_at: float = field(default_factory=time.monotonic)
    state: str = BindingState.WAITING
    go: threading.Event = field(default_factory=threading.Event)
    #: the participant asked to continue a paused trial (``POST …/live/{tab}/continue``)
    resume: threading.Event = field(default_factory=threading.Event)
    error: str | None = None
    result: dict[str, Any] | None = None
    mcap_path: str | None = None

    input_key: str = field(default="", repr=False)  # the tab's input credential

    def public(self) -> dict[str, Any]:
        """What the participant's page may know (never the method)."""
        t = self.trial
        return {"tab": self.tab, "input_key": self.input_key, "state": self.state, "index": t.index, "n_trials": self.n_trials,
                "mode_label": t.mode_label, "device": t.device.value, "scenario": t.scenario,
                "first_goal": t.task.goals[0], "timeout_s": t.timeout_s,
                "result": self.result, "error": self.error}


def _recorded(s: Any, events: tuple[str, ...], device: str = "none") -> RecordedSample:
    """An ``iagf.trial.TrialSample`` as the recorder's sample (no field → mode "none", d_h 0);
    ``device``: the input device that drove its step ("none": no live input)."""
    return RecordedSample(
        t=s.t, a_h=s.a_h, a_r=s.a_r, a_SA=s.a_SA, x=s.x, x_dot=s.x_dot,
        posterior=tuple(float(p) for p in s.posterior), C=s.C, beta=s.beta,
        field_mode=s.field_mode or "none", d_h=0.0 if s.d_h is None else s.d_h, f_c=s.f_c,
        m=s.m, events=events, device=device)


class TrialWriter:
    """The recorder thread of one binding: MCAP writes and the commit, off the loop thread.

    The engine (loop thread) puts ``("sample", (s, device))`` (``device``: the input device that
    drove the sample's step, or "none"), ``("event", e)``, ``("frame", f)`` (a
    :class:`participants.recording.TrialFrame`, for the replay), ``("network", summary)`` (the
    trial's :class:`app.session.netstats.NetStats` summary, just before the finish), ``("wrong_device",
    n)`` (readings refused as from another device, just before the finish), ``("finish", …)``
    and ``("abort", reason)``; the thread writes each decision step's sample with the events of
    its step [t_k, t_{k+1}) and its device, every event on ``/trial/event``, the network summary
    on ``/trial/network``, the input summary on ``/trial/input``, and at the end closes the file
    and commits the trial (with its network and input summaries) in one transaction.
    """

    def __init__(self, binding: LiveBinding, service: StudyService, trial: Any, *,
                 spec: dict[str, Any]) -> None:
        self.binding = binding
        self.service = service
        self.trial = trial
        self.path = service.recording_path(binding.participant, binding.trial.index)
        self._spec = spec
        self._q: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, daemon=True,
                                        name=f"rec-{binding.participant.code}-{binding.trial.index}")
        self.samples = 0
        self.network: dict[str, Any] | None = None
        self.devices: list[str] = []  # per written sample: the device that drove it
        self.wrong_device = 0
        self.input: dict[str, Any] | None = None
        self.done = threading.Event()

    def start(self) -> None:
        self._thread.start()

    def put(self, kind: str, item: Any) -> None:
        self._q.put((kind, item))

    def join(self, timeout: float) -> bool:
        return self.done.wait(timeout)

    def _run(self) -> None:
        rec: TrialRecorder | None = None
        pending: Any = None  # the last sample, written once the next one shows where its step ends
        events: list[Any] = []
        try:
            rec = TrialRecorder(self.path, spec=self._spec)
            while True:
                kind, item = self._q.get()
                if kind == "sample":
                    if pending is not None:
                        step = tuple(e.kind for e in events if e.t < item[0].t)
                        events = [e for e in events if e.t >= item[0].t]
                        rec.write(_recorded(pending[0], step, pending[1]))
                        self.devices.append(pending[1])
                        self.samples += 1
                    pending = item
                elif kind == "wrong_device":
                    self.wrong_device = int(item)
                elif kind == "frame":
                    rec.frame(item)
                elif kind == "network":
                    t_net, self.network = item
                    rec.network(t_net, self.network)
                elif kind == "pause":  # (t, reason, duration_s): the trial clock stood still
                    t_p, reason, dur = item  # on /trial/event and in the store's events
                    rec.event(t_p, "pause", detail=reason, duration_s=round(dur, 3))
                    self.service.store.add_event(
                        "trial_pause", participant_id=self.binding.participant.id,
                        trial_idx=self.binding.trial.index,
                        data={"t": round(t_p, 3), "reason": reason, "duration_s": round(dur, 3)})
                elif kind == "event":
                    events.append(item)
                    rec.event(item.t, item.kind, **{k: v for k, v in (("goal", item.goal),
                                                                    ("detail", item.detail)) if v})
                elif kind == "abort":
                    rec.abort()
                    self.binding.state = BindingState.ABANDONED
                    log.info("participant %s trial %d abandoned (%s); it will be re-run",
                             self.binding.participant.code, self.binding.trial.index, item)
                    return
                elif kind == "finish":
                    if pending is not None:
                        rec.write(_recorded(pending[0], tuple(e.kind for e in events), pending[1]))
                        self.devices.append(pending[1])
                        self.samples += 1
                    allowed = self._spec.get("input_device")
                    self.input = input_summary(allowed, self.devices, self.wrong_device)
                    rec.input(item[1], self.input)
                    self._commit(rec, *item)
                    return
        except Exception as exc:  # never let a recorder error pass silently
            log.exception("participant %s trial %d: recording/commit failed",
                          self.binding.participant.code, self.binding.trial.index)
            if rec is not None and not rec.closed:
                rec.abort()
            self.binding.error = f"the trial could not be stored: {exc}"
            self.binding.state = BindingState.FAILED
        finally:
            self.done.set()

    def _commit(self, rec: TrialRecorder, outcome: str, t_end: float) -> None:
        b = self.binding
        status = STATUS_OF_OUTCOME[outcome]
        metrics = TrialMetrics(**self.trial.metrics())  # server-side, from the pipeline's samples
        t_grasp = self.trial.t_grasp
        path = rec.close(status=status, t_grasp=t_grasp, duration_s=t_end)
        self.service.end_trial(b.participant, b.trial.index, status=status, metrics=metrics,
                               duration_s=t_end, mcap_path=path, network=self.network,
                               input=self.input)
        b.mcap_path = str(path)
        b.result = {"status": status, "duration_s": round(t_end, 3)}
        b.state = BindingState.COMMITTED
        log.info("participant %s trial %d committed: %s after %.2f s (%d samples)",
                 b.participant.code, b.trial.index, status, t_end, self.samples)


def motion_rumble(v_h: NDArray[np.float64], x_dot: NDArray[np.float64], live: bool) -> float:
    """A rumble strength in [0, 1] from the arm's motion and the participant's own command only:
    the share of the commanded speed ``|v_h|`` [m/s] the end-effector's velocity ``x_dot``
    [m/s] does not deliver along it, ``clip(1 − (x_dot · v_h) / |v_h|², 0, 1)``. The same rule
    under every method (it reads nothing of the field), so it tells the participant nothing
    their eyes do not; 0 without a live command."""
    speed2 = float(v_h @ v_h)
    if not live or speed2 < 1e-12:
        return 0.0
    return float(np.clip(1.0 - float(x_dot @ v_h) / speed2, 0.0, 1.0))


@dataclass(frozen=True, eq=False)
class StudySnapshot(Snapshot):
    """A study session's snapshot: what its page is sent is the same under every method.

    ``method`` stays the real method for the server's own use; the page is sent the mode
    label instead, and no field quantity (no ``resistance``). ``study`` is the public trial
    state; ``rumble_on``: the study's rumble setting (:func:`motion_rumble`, else 0).
    """

    mode_label: str = ""
    study: dict[str, Any] = field(default_factory=dict)
    rumble_on: bool = False

    def to_json(self) -> dict[str, Any]:
        return {"t": self.t, "method": self.mode_label, "x": self.x.tolist(), "z": self.z,
                "study": self.study}

    def input_feedback(self, *, t_echo: float) -> dict[str, Any]:
        lease = self.lease
        rumble = motion_rumble(self.v_h, self.x_dot, lease.live) if self.rumble_on else 0.0
        return {"type": "state", "seq": lease.seq, "t": t_echo, "live": lease.live,
                "reason": lease.reason, "x": [round(float(v), 5) for v in self.x],
                "v_h": [round(float(v), 4) for v in self.v_h], "method": self.mode_label,
                "x_dot": [round(float(v), 5) for v in self.x_dot],
                "rumble": round(rumble, 3), "study": self.study}


class StudyTrialEngine:
    """The :class:`app.session.engine.Engine` of a study session: one scheduled ``iagf.trial.Trial``.

    The trial clock stands still (no physics step, no recording) until the binding's ``go``;
    then every tick steps the trial, forwards each new decision-step sample and event to the
    recorder thread, and at the trial's end (grasp of the final goal, wrong item, or timeout,
    all detected by the trial) hands it the outcome. Afterwards the arm holds.
    """

    def __init__(self, binding: LiveBinding, service: StudyService, *, policy: str = "act",
                 config: IAGFConfig = IAGFConfig(), rumble: bool = False) -> None:
        from iagf.trial import Trial, TrialSpec

        t = binding.trial
        self.binding = binding
        self.rumble = rumble
        self.config = config
        spec = TrialSpec(method=t.method.value, task=t.task.pipeline_task(), device=t.device.value,
                         seed=int(t.seed), timeout_s=float(t.timeout_s), policy=policy, config=config)
        self.trial = Trial(spec)
        self.arm = self.trial.arm
        self.model = self.arm.model
        self._names, self._ids = rendered_bodies(self.model)
        #: the one input device that drives this trial (app.session.input.input_device_for)
        self.input_device = input_device_for(t.device)
        study = service.config
        self.deadman = bool(getattr(study, "deadman", False))
        meta = {"study_id": service.study_id, "participant": binding.participant.code,
                "index": t.index, "attempt": t.attempts, "method": t.method.value,
                "mode_label": t.mode_label, "device": t.device.value,
                "input_device": self.input_device.value,
                "input_settings": {"deadzone": getattr(study, "deadzone", None),
                                   "sensitivity": getattr(study, "sensitivity", None),
                                   "deadman": self.deadman},
                "scenario": t.scenario,
                "task": t.task.id, "seed": int(t.seed), "timeout_s": float(t.timeout_s),
                "policy": policy, "layout": spec.layout,
                "goal_xy": {g: [float(v) for v in xy] for g, xy in self.trial.goal_positions.items()}}
        self.writer = TrialWriter(binding, service, self.trial, spec=meta)
        self._goals_public = {g: [round(float(v), 4) for v in xy]
                              for g, xy in self.trial.goal_positions.items()}
        self._v_h = np.zeros(2)
        self._grasp = False
        self._started = False
        self._last_key: tuple[float, float, bool] | None = None  # last command validated
        self._finished = False
        self._t_end: float | None = None
        self._n_samples = 0
        self._n_events = 0
        #: a scene frame for the replay every this many ticks (FRAME_PERIOD_S of trial time)
        self._frame_every = max(1, round(FRAME_PERIOD_S / self.trial.dt))
        self._ticks = 0
        self._net: Any = None  # the loop's app.session.netstats.NetStats (attach_network)
        self._paused: tuple[str, float] | None = None  # (reason, wall time [s]) while paused
        self._lease_live = True  # the lease at the latest lease_changed
        self.pauses: list[tuple[float, str, float]] = []  # (trial t, reason, duration [s])
        self._lease: InputLease | None = None  # the loop's input lease (attach_input)
        self._wrong_at_start = 0

    def attach_input(self, lease: InputLease) -> None:
        """The loop's :class:`app.session.input.InputLease`: restricted to this trial's device (any other
        device's readings are refused and counted; with the study's dead-man on, a gamepad
        reading moves the arm only while LB is held), and read at each decision step for the
        device that drove it (loop thread only)."""
        self._lease = lease
        lease.restrict(self.input_device,
                       require_enable=self.deadman and self.input_device.value == "gamepad")

    def _driving_device(self) -> str:
        cur = None if self._lease is None else self._lease.current
        return cur.device.value if cur is not None and cur.live and cur.device is not None else "none"

    def attach_network(self, net: Any) -> None:
        """The loop's :class:`app.session.netstats.NetStats`: its window restarts when the trial clock
        starts, and its summary is recorded with the trial when it ends (loop thread only)."""
        self._net = net

    # -- pauses --------------------------------------------------------------------------------
    def lease_changed(self, cmd: LeasedCommand, now: float) -> None:
        """The loop's lease at a tick where it is not live, and at the first live one after
        (``now``: the tick's time [perf_counter s]; loop thread). Decides the pause.

        A running trial pauses — the trial clock and the arm stand still: the loop still ticks
        but the trial is not stepped, so trial time, the timeout and the metrics exclude the
        pause — when the lease is revoked because the page is hidden or its input socket is
        gone (reasons in :data:`PAUSE_REASONS`), or when inputs have stopped arriving for
        :data:`PAUSE_STALE_S` (a lost connection that did not close). After a hidden tab or a
        lost socket it resumes only when the participant continues (:meth:`StudyLive.resume`)
        and the lease is live again: their hands are back on the device and they see the scene.
        A stale pause (the page stayed, its inputs stopped: a stalled browser or network)
        resumes by itself at the first live lease — the participant did not leave — unless the
        page was hidden or lost meanwhile. The same rule under every method (it reads only the
        lease).
        """
        self._lease_live = cmd.live
        if self._paused is not None:
            if self._paused[0] == "stale" and cmd.reason in PAUSE_REASONS:
                self._paused = (cmd.reason, self._paused[1])  # now hidden / gone: needs a click
            return
        if not self._started or self._finished or cmd.live:
            return
        stale = (cmd.reason == "stale" and cmd.expired_at is not None
                 and now - cmd.expired_at >= PAUSE_STALE_S)
        if cmd.reason in PAUSE_REASONS or stale:
            self._paused = (cmd.reason, now)
            self.binding.resume.clear()
            log.info("participant %s trial %d paused at t=%.3f s (%s)", self.binding.participant.code,
                     self.binding.trial.index, self.trial.t, cmd.reason)

    @property
    def paused(self) -> str | None:
        """The reason the trial is paused now (None: not paused)."""
        p = self._paused
        return None if p is None else p[0]

    def _still_paused(self) -> bool:
        """Whether the trial stays paused at this tick: until the lease is live again and, after
        a hidden tab or a lost socket, the participant has continued (a stale pause — the
        inputs stopped, the page stayed — ends by itself when they arrive again)."""
        if not self._lease_live or not (self._paused[0] == "stale" or self.binding.resume.is_set()):  # type: ignore[index]
            return True
        reason, since = self._paused  # type: ignore[misc]
        duration = time.perf_counter() - since
        self._paused = None
        self.pauses.append((self.trial.t, reason, duration))
        self.writer.put("pause", (self.trial.t, reason, duration))
        return False

    # -- Engine --------------------------------------------------------------------------------
    def command(self, v_h: NDArray[np.float64], grasp: bool) -> None:
        from iagf.command import HumanCommand

        if not self._started:
            v_h, grasp = np.zeros(2), False  # nothing moves before the trial starts
        key = (float(v_h[0]), float(v_h[1]), bool(grasp))
        if key == self._last_key:
            return  # unchanged: validated once, not at every tick
        self._v_h, self._grasp = v_h, grasp
        self.trial.set_command(HumanCommand.from_velocity(v_h, grasp=grasp,
                                                          max_speed=self.config.max_speed))
        self._last_key = key

    def tick(self) -> None:
        if not self._started:
            if not self.binding.go.is_set() or self.binding.state != BindingState.READY:
                return
            self._started = True
            self._wrong_at_start = 0 if self._lease is None else self._lease.wrong_device
            self.binding.state = BindingState.RUNNING
            if self._net is not None:
                self._net.reset(time.perf_counter())
            self.writer.start()
        if self._paused is not None and self._still_paused():
            return  # paused: no physics step, so the trial's time and the arm stand still
        trial = self.trial
        trial.tick()
        if self._finished:
            return
        if self._ticks % self._frame_every == 0 or trial.done:
            self.writer.put("frame", TrialFrame.of_trial(trial, grasp=self._grasp))
        self._ticks += 1
        if len(trial.samples) > self._n_samples:
            device = self._driving_device()
            for s in trial.samples[self._n_samples:]:
                self.writer.put("sample", (s, device))
            self._n_samples = len(trial.samples)
        if len(trial.events) > self._n_events:
            for e in trial.events[self._n_events:]:
                self.writer.put("event", e)
            self._n_events = len(trial.events)
        if trial.done:
            self._finished = True
            self._t_end = trial.t
            self.binding.state = BindingState.ENDED
            if self._net is not None:
                self.writer.put("network", (trial.t, self._net.summary(time.perf_counter())))
            self.writer.put("wrong_device", self._wrong_inputs())
            self.writer.put("finish", (trial.outcome, trial.t))

    def abandon(self, reason: str) -> None:
        """The session ended: discard an uncommitted attempt (called once, after the loop stopped)."""
        if self._started and not self._finished:
            self.writer.put("abort", reason)
        elif not self._started and self.binding.state in (BindingState.WAITING, BindingState.READY):
            self.binding.state = BindingState.ABANDONED

    def _wrong_inputs(self) -> int:
        return 0 if self._lease is None else self._lease.wrong_device - self._wrong_at_start

    def input_state(self) -> dict[str, Any]:
        """The trial's input device as the page is told (the same under every method):
        ``device`` the one that drives, ``wrong_device`` a device whose readings were refused in
        the last :data:`WRONG_DEVICE_NOTICE_S` (None otherwise) with ``notice`` the sentence to
        show (or, with the study's dead-man on, a reminder while the last gamepad reading did not
        say ``enable: true``), ``wrong_device_inputs`` the readings refused since the trial clock
        started."""
        want = self.input_device
        wrong, notice = None, None
        last = None if self._lease is None else self._lease.last_wrong
        if last is not None and time.perf_counter() - last[1] <= WRONG_DEVICE_NOTICE_S:
            wrong = last[0].value
            words = DEVICE_WORDS[want]
            notice = (f"This block uses the {words} — connect your {words}. "
                      f"Input from the {DEVICE_WORDS[last[0]]} is ignored.")
        elif self._lease is not None and self._lease.deadman_released:
            notice = "Hold LB (the dead-man button) to move the arm."
        return {"device": want.value, "wrong_device": wrong, "notice": notice,
                "wrong_device_inputs": self._wrong_inputs() if self._started else 0}

    def public_state(self) -> dict[str, Any]:
        trial = self.trial
        b = self.binding
        prompts = [{"n": i + 1, "goal": e.goal, "t": round(e.t, 3)}
                   for i, e in enumerate(x for x in trial.events if x.kind == "switch_prompt")]
        t = self._t_end if self._t_end is not None else trial.t
        return {"index": b.trial.index, "n_trials": b.n_trials, "mode_label": b.trial.mode_label,
                "device": b.trial.device.value, "state": b.state, "started": self._started,
                "t": round(t, 3), "timeout_s": b.trial.timeout_s, "first_goal": b.trial.task.goals[0],
                "target": trial.target, "prompts": prompts, "goals": self._goals_public,
                "grasp_phase": self.arm.grasp_status.phase.value, "done": self._finished,
                "outcome": trial.outcome, "result": b.result, "error": b.error,
                "paused": None if self._paused is None else self._paused[0],
                "pauses": len(self.pauses),
                "input": self.input_state()}

    def observe(self, *, method: str, lease: LeasedCommand) -> Snapshot:
        st = self.trial.state
        d = self.arm.data
        goals = tuple(ITEM_NAMES)
        return StudySnapshot(
            t=float(st.t), method=self.trial.spec.method.value, body_names=self._names,
            body_pos=d.xpos[self._ids].copy(), body_quat=d.xquat[self._ids].copy(),
            x=st.x, x_dot=st.x_dot, z=float(st.z), v_h=np.asarray(st.v_h, dtype=float),
            goals=goals, goal_pos=np.array([self.trial.goal_positions[g] for g in goals]),
            posterior=np.full(len(goals), 1.0 / len(goals)), g_star=None, C=0.0, beta=0.0,
            m=float(st.m), fields={"IntGF": None, "SinGF": None, "fused": st.field},
            f_c=np.asarray(st.f_c, dtype=float), grasp=self._grasp, lease=lease,
            mode_label=self.binding.trial.mode_label, study=self.public_state(),
            rumble_on=self.rumble)


class StudyLive:
    """The live trials of a study: bindings tab → trial attempt, and the session planner."""

    def __init__(self, service: StudyService, *, policy: str = "act",
                 config: IAGFConfig = IAGFConfig(), tab_keys: Any = None,
                 rumble: bool = False) -> None:
        from app.web.security import TabKeys
        from iagf.decision import PolicyKind

        PolicyKind.parse(policy)
        self.service = service
        self.policy = policy
        self.config = config
        self.rumble = rumble
        #: the server's tab keys (shared with its input websocket), app.web.security.TabKeys
        self.tab_keys = tab_keys if tab_keys is not None else TabKeys()
        self._lock = threading.Lock()
        self._binding_now: set[int] = set()  # participants whose bind is in progress
        self._by_tab: dict[str, LiveBinding] = {}
        self._by_participant: dict[int, LiveBinding] = {}
        self._engines: dict[str, StudyTrialEngine] = {}
        from app.study.phases import StudyPhases

        #: the live tutorial and practice attempts (app.study.phases), on the same sessions
        self.phases = StudyPhases(service, policy=policy, config=config, tab_keys=self.tab_keys)

    # -- the participant's API -------------------------------------------------------------------
    def bind(self, p: ParticipantRow, index: int) -> LiveBinding:
        """Begin trial ``index`` (it must be the next step) and bind it to a new tab id.

        A previous attempt of this participant that has not started its clock is superseded
        (its session, if any, stays idle until its tab closes); one whose clock runs refuses
        the new one (Conflict), so two attempts never record at once.

        Atomic per participant: the check of the previous attempt, ``begin_trial`` and the new
        binding happen as one step; a second bind of the same participant arriving meanwhile
        (a double click, two tabs) gets Conflict (409) and changes nothing.
        """
        from participants.storage import Conflict

        with self._lock:
            if p.id in self._binding_now:
                raise Conflict("this trial is being started in another request; "
                               "wait for it or reload the study page")
            self._binding_now.add(p.id)
        try:
            with self._lock:
                old = self._by_participant.get(p.id)
                if old is not None and old.state in (BindingState.RUNNING, BindingState.ENDED):
                    raise Conflict(f"trial {old.trial.index + 1} is {old.state} in another tab; "
                                   "close that tab first")
            row = self.service.begin_trial(p, index)
            tab = secrets.token_urlsafe(16)
            b = LiveBinding(tab=tab, participant=p, trial=row,
                            n_trials=self.service.config.n_trials,
                            input_key=self.tab_keys.key_for(tab))
            with self._lock:
                if old is not None and old.state in (BindingState.WAITING, BindingState.READY):
                    old.state = BindingState.ABANDONED
                self._by_participant[p.id] = b
                self._by_tab[b.tab] = b
                self._forget_stale()
        finally:
            with self._lock:
                self._binding_now.discard(p.id)
        log.info("participant %s: trial %d bound to a live session", p.code, index)
        return b

    def _forget_stale(self) -> None:
        now = time.monotonic()
        for tab, b in list(self._by_tab.items()):
            if b.state in (BindingState.WAITING, BindingState.ABANDONED, BindingState.COMMITTED,
                           BindingState.FAILED) and now - b.created_at > BINDING_TTL_S:
                del self._by_tab[tab]

    def binding(self, tab: str) -> LiveBinding | None:
        with self._lock:
            return self._by_tab.get(tab)

    def binding_of(self, p: ParticipantRow, tab: str) -> LiveBinding | None:
        b = self.binding(tab)
        return b if b is not None and b.participant.id == p.id else None

    def go(self, p: ParticipantRow, tab: str) -> LiveBinding:
        """Start the trial clock of the participant's bound trial (its session must be ready)."""
        from participants.storage import Conflict, NotFound

        b = self.binding_of(p, tab)
        if b is None:
            raise NotFound("no live trial for this tab")
        if b.state == BindingState.WAITING:
            raise Conflict("the trial's scene is not connected yet; wait for it")
        if b.state != BindingState.READY or b.go.is_set():
            raise Conflict(f"the trial cannot start: it is {b.state}")
        b.go.set()
        return b

    def resume(self, p: ParticipantRow, tab: str) -> LiveBinding:
        """Continue the participant's paused trial (its clock runs again once the input lease is
        live; :meth:`StudyTrialEngine.lease_changed`). Conflict when it is not paused."""
        from participants.storage import Conflict, NotFound

        b = self.binding_of(p, tab)
        if b is None:
            raise NotFound("no live trial for this tab")
        eng = self.engine(tab)
        if eng is None or b.state != BindingState.RUNNING or eng.paused is None:
            raise Conflict(f"the trial is not paused (it is {b.state})")
        b.resume.set()
        return b

    # -- the session registry's hook ---------------------------------------------------------
    def plan_for(self, tab: str) -> SessionPlan | None:
        """The study session of a bound tab (a trial, or a tutorial / practice attempt of
        :attr:`phases`); None (free play) for any other tab."""
        b = self.binding(tab)
        if b is None:
            return self.phases.plan_for(tab)
        if b.state != BindingState.WAITING:
            raise SessionRefused(f"trial attempt is {b.state}; start the trial again from the study page")
        from app.study.view import ParticipantView

        try:
            engine = StudyTrialEngine(b, self.service, policy=self.policy, config=self.config,
                                      rumble=self.rumble)
        except (IAGFError, OSError, ValueError) as exc:
            b.state, b.error = BindingState.FAILED, f"the trial could not be set up: {exc}"
            log.exception("participant %s trial %d: engine failed", b.participant.code, b.trial.index)
            raise SessionRefused(b.error) from exc
        with self._lock:
            self._engines[tab] = engine
        b.state = BindingState.READY

        def on_end(session: Any, reason: str) -> None:
            with self._lock:
                eng = self._engines.pop(tab, None)
            if eng is not None:
                eng.abandon(reason)

        return SessionPlan(make_engine=lambda _method: engine, make_view=ParticipantView,
                           method=b.trial.mode_label, on_end=on_end)

    def engine(self, tab: str) -> StudyTrialEngine | None:
        with self._lock:
            return self._engines.get(tab)


@dataclass(frozen=True)
class StudySettings:
    """Study mode of the server (``iagf-sa serve --db …``).

    db: SQLite file or SQLAlchemy URL; researcher_token: the dashboard's credential (≥ 16
    characters; never logged, never in ``repr``); output_dir: MCAP recordings, exports and the
    analysis; config: the protocol for a new study (an existing study in ``db`` keeps its own);
    policy: the robot's policies ("act", the paper's learned ones, or "analytic").
    """

    db: str
    researcher_token: str = field(repr=False)
    output_dir: str
    config: Any = None  # participants.study.StudyConfig | None
    policy: str = "act"
    #: Serve free play (its method selector, the researcher panel) beside the study; off:
    #: participants reach only the study pages.
    free_play: bool = False
    #: Gamepad rumble in trials, the same rule for every method (:func:`motion_rumble`); off:
    #: no rumble at all (the paper's protocol has no haptic channel).
    rumble: bool = False
    #: Scheme and host participants' links start with (``serve --public-url``), e.g.
    #: ``https://study.example.org``; None: the address the dashboard is opened at.
    public_url: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.researcher_token, str) or len(self.researcher_token) < 16:
            raise ValueError("the researcher token must be at least 16 characters")
        if not self.db:
            raise ValueError("the study database (db) must be a path or SQLAlchemy URL")
        if not self.output_dir:
            raise ValueError("the study output_dir must be a folder path")
        if self.public_url is not None:
            object.__setattr__(self, "public_url", check_public_url(self.public_url))


def check_public_url(url: str) -> str:
    """``url`` as a link base (no trailing slash): http(s), a host, no query or fragment;
    raises ValueError naming ``public_url`` and what is wrong."""
    from urllib.parse import urlsplit

    u = urlsplit(url.strip()) if isinstance(url, str) else None
    if u is None or u.scheme not in ("http", "https") or not u.hostname:
        raise ValueError(f"public_url must be an http:// or https:// address with a host, got {url!r}")
    if u.query or u.fragment or u.username or u.password:
        raise ValueError(f"public_url must be scheme://host[:port][/path] only, got {url!r}")
    try:
        u.port  # noqa: B018  (raises on a bad port)
    except ValueError as exc:
        raise ValueError(f"public_url has a bad port: {exc}") from None
    return url.strip().rstrip("/")


def mount_study(api: Any, settings: StudySettings, *, tab_keys: Any = None) -> StudyLive:
    """Add the study routes (pages, APIs, the live trial websocket) to ``api``; returns the live
    trials, whose :meth:`StudyLive.plan_for` the session registry consults."""
    from app.study.routes import study_router
    from participants.storage import StudyStore

    Path(settings.output_dir).mkdir(parents=True, exist_ok=True)
    store = StudyStore(settings.db)
    router = study_router(store, researcher_token=settings.researcher_token,
                          output_dir=settings.output_dir, config=settings.config,
                          live_policy=settings.policy, tab_keys=tab_keys,
                          live_rumble=settings.rumble, public_url=settings.public_url)
    api.include_router(router)
    api.state.study_store = store
    return router.live  # type: ignore[attr-defined]


__all__ = ["BindingState", "LiveBinding", "StudyLive", "StudySettings", "StudySnapshot",
           "StudyTrialEngine", "TrialWriter", "mount_study"]
