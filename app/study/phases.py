"""The tutorial and the practice trials, live: the same machinery as a scheduled trial.

A phase attempt is a :class:`PhaseBinding` (a fresh, server-made tab id, like
:class:`app.study.live.LiveBinding`); its page is ``GET /study/phase/{tab}`` (the trial page,
``web_assets/study/study-live.js``, in its phase mode), its viser websocket connects the
session, whose engine is a :class:`PhaseEngine` driving :class:`iagf.trial.Trial`.

Tutorial (paper: "a 5-minute tutorial"). Steps shown on the page and judged by the server from
the simulation (:mod:`participants.tutorial`): steer, stop, grasp an item, follow a switch
prompt. It runs in two parts on one page: a free-play trial (any grasp ends it) for steer, stop
and grasp, then a goal-switching task (S2, e.g. A → C) whose switch prompt is the one a study
trial plays; a part that ends without its step done starts again. Method: NA (the arm follows
the participant's command alone), so nothing of a study mode is taught or seen before the
trials; the page shows "Tutorial", never a method.

Practice (paper: "a 10-minute practice session"). One practice trial per mode and device, in
the participant's own orders (:func:`participants.study_service.practice_plan`): device block by
device block, "Mode 1", "Mode 2", … under the method that label stands for in the participant's schedule, so each mode
is met once with each device under the same blind label the trials use. Each is an S2 task with
the study's trial timeout; the page gives the outcome ("Grasped B ✓", "Time is up"). Practice
trials are not study trials: nothing is recorded to MCAP or the trials table.

Durations (``StudyConfig.tutorial_s`` / ``practice_s``) are guidance, not minimums: the page
states them as the expected length; a phase ends when its content is done (every tutorial
step; every practice trial), because a minimum would keep a participant who has learned
waiting idle and the paper's durations describe its schedule, not a learning criterion. The
store records each phase's start, each step and practice trial, and its end as events
(``tutorial_start``, ``tutorial_step`` with the step and its time, ``tutorial_complete`` with
the duration, ``practice_start`` and ``practice_trial`` with the outcome per practice trial, and
the phase's end ``…_done``); :meth:`participants.study_service.StudyService.phase_done`
accepts a guided phase only once the store shows it complete.
"""

from __future__ import annotations

import enum
import logging
import queue
import secrets
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.session.input import InputDevice, LeasedCommand, input_device_for
from app.session.plan import SessionPlan, SessionRefused
from app.session.trial_engine import rendered_bodies
from app.study.bindings import FORGETTABLE, BindingState
from app.study.snapshot import StudySnapshot, study_snapshot
from app.study.view import ParticipantView
from iagf.config import IAGFConfig
from iagf.errors import IAGFError
from iagf.events import EventKind
from iagf.methods import Method
from participants.schedule import make_schedule, mode_label_to_method, trial_seed
from participants.study_service import PRACTICE_SEED_BASE
from participants.storage import Conflict, NotFound, ParticipantRow
from participants.tutorial import TutorialObs, TutorialProgress, TutorialStep, judge

log = logging.getLogger("iagf.app.study")

#: The tutorial's parts: a free-play trial (steer, stop, grasp), then a goal-switching task.
TUTORIAL_FREE_TASK = "B"
TUTORIAL_SWITCH_TASK = "A->C"
#: An attempt that ended (or whose page never connected) is forgotten after this [s].
PHASE_BINDING_TTL_S = 600.0
#: A tutorial part never times out by itself (the participant takes the time they need) [s].
TUTORIAL_PART_S = 3600.0
#: States of an attempt that a newer one (or its session's end) abandons.
_UNDERWAY = (BindingState.WAITING, BindingState.READY, BindingState.RUNNING)

class Phase(enum.StrEnum):
    """The guided phases run live before the trials."""

    TUTORIAL = "tutorial"
    PRACTICE = "practice"


@dataclass
class PhaseBinding:
    """One attempt at the tutorial or at one practice trial, bound to a server-made tab id."""

    tab: str
    participant: ParticipantRow
    phase: Phase
    item: dict  # practice: practice_plan's entry; tutorial: {"n": 0, "device": …, "mode_label": "Tutorial"}
    n_items: int
    created_at: float = field(default_factory=time.monotonic)
    state: BindingState = BindingState.WAITING  # waiting → ready → running → ended → committed
    go: threading.Event = field(default_factory=threading.Event)
    error: str | None = None
    result: dict[str, Any] | None = None
    input_key: str = field(default="", repr=False)

    def public(self) -> dict[str, Any]:
        task = self.item.get("task", TUTORIAL_FREE_TASK)
        return {"tab": self.tab, "input_key": self.input_key, "state": self.state,
                "phase": self.phase, "index": self.item["n"], "n_trials": self.n_items,
                "mode_label": self.item["mode_label"], "device": self.item["device"],
                "scenario": "S2" if "->" in task else "S1", "first_goal": task.split("->")[0],
                "timeout_s": self.item.get("timeout_s"), "result": self.result, "error": self.error}


class _EventWriter:
    """Store events off the loop thread (one daemon thread per phase attempt)."""

    def __init__(self, service: Any, binding: PhaseBinding) -> None:
        self._q: queue.SimpleQueue[tuple[str, dict] | None] = queue.SimpleQueue()
        self._service, self._b = service, binding
        self._thread = threading.Thread(target=self._run, daemon=True, name=f"phase-{binding.tab[:6]}")
        self._thread.start()

    def put(self, kind: str, data: dict, *, then_state: str | None = None) -> None:
        self._q.put((kind, data, then_state))  # type: ignore[arg-type]

    def close(self) -> None:
        self._q.put(None)

    def _run(self) -> None:
        while (item := self._q.get()) is not None:
            kind, data, then_state = item  # type: ignore[misc]
            try:
                self._service.store.add_event(kind, participant_id=self._b.participant.id, data=data)
                if then_state:
                    self._b.state = then_state
            except Exception as exc:  # never silently: the page shows it
                log.exception("participant %s: phase event %s failed", self._b.participant.code, kind)
                self._b.error = f"could not be stored: {exc}"
                self._b.state = BindingState.FAILED


class PhaseEngine:
    """The :class:`app.session.engine.Engine` of a tutorial or practice session (loop thread only).

    Nothing moves before the binding's ``go``. Tutorial: every decision step's sample is one
    :class:`participants.tutorial.TutorialObs` for the judge; a finished part without its step
    done starts the next part (free play until "grasp" is done, then the switching task).
    Practice: one trial; its outcome is the page's feedback and a ``practice_trial`` event.
    """

    def __init__(self, binding: PhaseBinding, service: Any, *, policy: str, config: IAGFConfig) -> None:
        self.binding = binding
        self.service = service
        self.policy = policy
        self.config = config
        self._events = _EventWriter(service, binding)
        self.progress = TutorialProgress()
        self._t_offset = 0.0  # trial time of the earlier tutorial parts [s]
        self._prompts: list[dict] = []  # every switch prompt so far, numbered across parts
        self._started = False
        self._finished = False
        self._v_h = np.zeros(2)
        self._grasp = False
        self._last_key: tuple[float, float, bool] | None = None
        self.trial = self._new_trial(None)
        self.arm = self.trial.arm
        self.model = self.arm.model
        self._names, self._ids = rendered_bodies(self.model)

    @property
    def tutorial(self) -> bool:
        return self.binding.phase is Phase.TUTORIAL

    def attach_input(self, lease: Any) -> None:
        """The loop's :class:`app.session.input.InputLease`, restricted to this phase's one device (the
        tutorial: the participant's first block's; a practice trial: its block's) under the
        study's dead-man rule, as :meth:`app.study.live.StudyTrialEngine.attach_input` does for
        a scheduled trial — practice with a device is practice with that device only."""
        device = input_device_for(self.binding.item["device"])
        lease.restrict(device, require_enable=bool(self.service.config.deadman)
                       and device is InputDevice.GAMEPAD)

    def _new_trial(self, old: Any) -> Any:
        from iagf.trial import Trial, TrialSpec

        b = self.binding
        if self.tutorial:
            switch = TutorialStep.GRASP in self.progress.done
            spec = TrialSpec(method=Method.NA, task=TUTORIAL_SWITCH_TASK if switch else TUTORIAL_FREE_TASK,
                             device=b.item["device"], seed=trial_seed(self.service.config.seed,
                                                                      b.participant.ordinal, 9_999),
                             timeout_s=TUTORIAL_PART_S, policy=self.policy, config=self.config,
                             free_play=not switch)
        else:
            sched = make_schedule(self.service.config, b.participant.ordinal)
            method = mode_label_to_method(sched, b.item["mode_label"])
            spec = TrialSpec(method=method, task=b.item["task"], device=b.item["device"],
                             seed=trial_seed(self.service.config.seed, b.participant.ordinal,
                                             PRACTICE_SEED_BASE + b.item["n"]),
                             timeout_s=float(self.service.config.trial_timeout_s),
                             policy=self.policy, config=self.config)
        trial = Trial(spec, decision=None if old is None else old.decision)
        self._n_samples = 0
        self._n_events = 0
        self._goals_public = {g: [round(float(v), 4) for v in xy] for g, xy in trial.goal_positions.items()}
        return trial

    # -- Engine --------------------------------------------------------------------------------
    def command(self, v_h: NDArray[np.float64], grasp: bool) -> None:
        from iagf.command import HumanCommand

        if not self._started:
            v_h, grasp = np.zeros(2), False
        key = (float(v_h[0]), float(v_h[1]), bool(grasp))
        if key == self._last_key:
            return
        self._v_h, self._grasp = v_h, grasp
        self.trial.set_command(HumanCommand.from_velocity(v_h, grasp=grasp,
                                                          max_speed=self.config.max_speed))
        self._last_key = key

    def tick(self) -> None:
        b = self.binding
        if not self._started:
            if not b.go.is_set() or b.state != BindingState.READY:
                return
            self._started = True
            b.state = BindingState.RUNNING
            self._events.put(f"{b.phase}_start", {k: b.item[k] for k in ("n", "device", "mode_label")})
        trial = self.trial
        trial.tick()
        if self._finished:
            return
        if self.tutorial:
            self._judge(trial)
        elif trial.done:
            self._finish_practice(trial)

    def _judge(self, trial: Any) -> None:
        new = trial.samples[self._n_samples:]
        events = trial.events[self._n_events:]
        self._n_samples, self._n_events = len(trial.samples), len(trial.events)
        prompt = grasped = None
        for e in events:
            if e.kind == EventKind.SWITCH_PROMPT:
                prompt = e.goal
                self._prompts.append({"n": len(self._prompts) + 1, "goal": e.goal,
                                      "t": round(self._t_offset + e.t, 3)})
            elif e.kind in (EventKind.GRASP_SUCCESS, EventKind.GRASP_WRONG):
                grasped = e.goal
        if not new and prompt is None and grasped is None:
            return
        s = new[-1] if new else None
        x = trial.arm.x if s is None else s.x
        x_dot = np.zeros(2) if s is None else s.x_dot
        before = self.progress.done
        self.progress = judge(self.progress, TutorialObs(
            self._t_offset + trial.t, (float(x[0]), float(x[1])),
            (float(x_dot[0]), float(x_dot[1])), prompt=prompt, grasped=grasped))
        for step in self.progress.done[len(before):]:
            self._events.put("tutorial_step", {"step": step, "t": round(self._t_offset + trial.t, 3)})
        if self.progress.complete:
            self._finished = True
            self.binding.state = BindingState.ENDED
            self.binding.result = {"status": "complete", "duration_s": round(self._t_offset + trial.t, 3)}
            self._events.put("tutorial_complete", dict(self.binding.result),
                             then_state=BindingState.COMMITTED)
        elif trial.done:  # a part ended without its step: the next part starts afresh
            self._t_offset += trial.t
            self.trial = self._new_trial(trial)
            self.arm = self.trial.arm
            self._last_key = None

    def _finish_practice(self, trial: Any) -> None:
        b = self.binding
        self._finished = True
        b.state = BindingState.ENDED
        grasped = next((e.goal for e in reversed(trial.events)
                        if e.kind in (EventKind.GRASP_SUCCESS, EventKind.GRASP_WRONG)), None)
        b.result = {"status": trial.outcome, "duration_s": round(trial.t, 3), "grasped": grasped,
                    "goal": trial.spec.task.final_goal}
        data = {k: b.item[k] for k in ("n", "device", "mode_label", "task")} | {
            "outcome": trial.outcome, "duration_s": round(trial.t, 3)}
        self._events.put("practice_trial", data, then_state=BindingState.COMMITTED)

    def close(self) -> None:
        self._events.close()

    def public_state(self) -> dict[str, Any]:
        b = self.binding
        trial = self.trial
        return {"phase": b.phase, "index": b.item["n"], "n_trials": b.n_items,
                "mode_label": b.item["mode_label"], "device": b.item["device"], "state": b.state,
                "started": self._started, "t": round(self._t_offset + trial.t, 3),
                "timeout_s": b.item.get("timeout_s"), "first_goal": trial.spec.task.goals[0],
                "target": trial.target, "prompts": list(self._prompts) if self.tutorial else
                [{"n": i + 1, "goal": e.goal, "t": round(e.t, 3)}
                 for i, e in enumerate(x for x in trial.events if x.kind == EventKind.SWITCH_PROMPT)],
                "goals": self._goals_public, "grasp_phase": self.arm.grasp_status.phase.value,
                "done": self._finished, "outcome": None if self.tutorial else trial.outcome,
                "result": b.result, "error": b.error, "paused": None, "pauses": 0,
                "steps": self.progress.public() if self.tutorial else None,
                "complete": self.progress.complete if self.tutorial else self._finished}

    def observe(self, *, method: str, lease: LeasedCommand) -> StudySnapshot:
        label = self.binding.item["mode_label"]
        return study_snapshot(self.trial, self._names, self._ids, method=label, grasp=self._grasp,
                              lease=lease, mode_label=label, study=self.public_state(),
                              rumble_on=False)


class StudyPhases:
    """The live tutorial and practice attempts of a study: tab → binding, and their sessions."""

    def __init__(self, service: Any, *, policy: str, config: IAGFConfig, tab_keys: Any) -> None:
        self.service = service
        self.policy = policy
        self.config = config
        self.tab_keys = tab_keys
        self._lock = threading.Lock()
        self._by_tab: dict[str, PhaseBinding] = {}
        self._by_participant: dict[int, PhaseBinding] = {}

    def bind(self, p: ParticipantRow, phase: str) -> PhaseBinding:
        """The participant's next attempt at ``phase`` ("tutorial", or "practice": the next
        practice trial); NotFound for another name, Conflict when it is not their next step or
        is already complete (nothing changes then). A previous attempt that has not ended is
        abandoned (a newer tab takes over)."""
        if phase not in tuple(Phase):
            raise NotFound(f"unknown phase {phase!r}; valid: {[p.value for p in Phase]}")
        step = self.service.next_step(p)
        if step["kind"] != phase or not step.get("guided"):
            raise Conflict(f"no live {phase} is due now (next: {step['kind']})")
        if step.get("complete"):
            raise Conflict(f"the {step['kind']} is complete; continue to the next step")
        if step["kind"] == Phase.TUTORIAL:
            sched = make_schedule(self.service.config, p.ordinal)
            item = {"n": 0, "device": sched.device_order[0].value, "mode_label": "Tutorial"}
            n_items = 1
        else:
            item = dict(step["items"][step["next"]], timeout_s=self.service.config.trial_timeout_s)
            n_items = len(step["items"])
        tab = secrets.token_urlsafe(16)
        b = PhaseBinding(tab=tab, participant=p, phase=Phase(step["kind"]), item=item, n_items=n_items,
                         input_key=self.tab_keys.key_for(tab))
        with self._lock:
            old = self._by_participant.get(p.id)
            if old is not None and old.state in _UNDERWAY:
                old.state = BindingState.ABANDONED  # a newer attempt (another tab) takes over
            self._by_participant[p.id] = b
            self._by_tab[tab] = b
            now = time.monotonic()
            for t, old_b in list(self._by_tab.items()):  # forget ended attempts after a while
                if old_b.state in FORGETTABLE and \
                        now - old_b.created_at > PHASE_BINDING_TTL_S:
                    del self._by_tab[t]
        return b

    def binding(self, tab: str) -> PhaseBinding | None:
        with self._lock:
            return self._by_tab.get(tab)

    def binding_of(self, p: ParticipantRow, tab: str) -> PhaseBinding | None:
        b = self.binding(tab)
        return b if b is not None and b.participant.id == p.id else None

    def go(self, p: ParticipantRow, tab: str) -> PhaseBinding:
        b = self.binding_of(p, tab)
        if b is None:
            raise NotFound("no tutorial or practice trial of yours has this tab")
        if b.state != BindingState.READY or b.go.is_set():
            raise Conflict(f"it cannot start: it is {b.state}")
        b.go.set()
        return b

    def plan_for(self, tab: str) -> SessionPlan | None:
        b = self.binding(tab)
        if b is None:
            return None
        if b.state != BindingState.WAITING:
            raise SessionRefused(f"this {b.phase} attempt is {b.state}; open it again from the study page")
        try:
            engine = PhaseEngine(b, self.service, policy=self.policy, config=self.config)
        except (IAGFError, OSError, ValueError) as exc:
            b.state, b.error = BindingState.FAILED, f"the {b.phase} could not be set up: {exc}"
            raise SessionRefused(b.error) from exc
        b.state = BindingState.READY

        def on_end(session: Any, reason: str) -> None:
            engine.close()
            if b.state in _UNDERWAY:
                b.state = BindingState.ABANDONED

        return SessionPlan(make_engine=lambda _m: engine, make_view=ParticipantView,
                           method=b.item["mode_label"], on_end=on_end)


__all__ = ["Phase", "PhaseBinding", "PhaseEngine", "StudyPhases"]
