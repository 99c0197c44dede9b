"""The study trial engine: one scheduled ``iagf.trial.Trial`` as a session's engine.

The session's loop thread owns the trial and calls :meth:`StudyTrialEngine.tick` at 1 kHz;
everything slow goes to the binding's :class:`app.study.writer.TrialWriter` as typed messages.
The trial clock stands still until the participant's ``go`` and during a pause
(:meth:`StudyTrialEngine.lease_changed`); the trial's time, timeout and metrics exclude both.
Every rule here reads only the lease and the arm, never the method (blinding).
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.session.engine import Snapshot
from app.session.input import (DEVICE_WORDS, InputDevice, InputLease, LeasedCommand, LeaseReason,
                               input_device_for)
from app.session.trial_engine import rendered_bodies
from app.study.bindings import BindingState, LiveBinding
from app.study.snapshot import study_snapshot
from app.study.writer import (Abort, Event, Finish, Frame, NetworkSummary, Pause, Sample,
                              TrialWriter, WrongDevice)
from iagf.config import IAGFConfig
from iagf.events import EventKind
from participants.recording import FRAME_PERIOD_S, NO_DEVICE, TrialFrame
from participants.study_service import StudyService

log = logging.getLogger("iagf.app.study")

#: Lease reasons that pause a running trial at once (StudyTrialEngine.lease_changed).
PAUSE_REASONS = (LeaseReason.HIDDEN, LeaseReason.DISCONNECTED)
#: A lease that has been stale this long pauses it too [s]: inputs stopped arriving on a socket
#: that stayed open; 1 s is ~7 lease periods, past the lapses a busy browser or network makes.
PAUSE_STALE_S = 1.0
#: The trial state names a refused device (``input.wrong_device``) for this long after its last
#: refused reading [s]: long enough for the page to show it, short enough to clear once the
#: participant stops using the wrong device.
WRONG_DEVICE_NOTICE_S = 1.0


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
        spec = TrialSpec(method=t.method, task=t.task.pipeline_task(), device=t.device,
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
                       require_enable=self.deadman and self.input_device is InputDevice.GAMEPAD)

    def _driving_device(self) -> str:
        cur = None if self._lease is None else self._lease.current
        live = cur is not None and cur.live and cur.device is not None
        return cur.device.value if live else NO_DEVICE  # type: ignore[union-attr]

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
            if self._paused[0] == LeaseReason.STALE and cmd.reason in PAUSE_REASONS:
                self._paused = (cmd.reason, self._paused[1])  # now hidden / gone: needs a click
            return
        if not self._started or self._finished or cmd.live:
            return
        stale = (cmd.reason == LeaseReason.STALE and cmd.expired_at is not None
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
        reason = self._paused[0]  # type: ignore[index]
        if not self._lease_live or not (reason == LeaseReason.STALE or self.binding.resume.is_set()):
            return True
        reason, since = self._paused  # type: ignore[misc]
        duration = time.perf_counter() - since
        self._paused = None
        self.pauses.append((self.trial.t, reason, duration))
        self.writer.put(Pause(self.trial.t, reason, duration))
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
            self.writer.put(Frame(TrialFrame.of_trial(trial, grasp=self._grasp)))
        self._ticks += 1
        if len(trial.samples) > self._n_samples:
            device = self._driving_device()
            for s in trial.samples[self._n_samples:]:
                self.writer.put(Sample(s, device))
            self._n_samples = len(trial.samples)
        if len(trial.events) > self._n_events:
            for e in trial.events[self._n_events:]:
                self.writer.put(Event(e))
            self._n_events = len(trial.events)
        if trial.done:
            self._finished = True
            self._t_end = trial.t
            self.binding.state = BindingState.ENDED
            if self._net is not None:
                self.writer.put(NetworkSummary(trial.t, self._net.summary(time.perf_counter())))
            self.writer.put(WrongDevice(self._wrong_inputs()))
            self.writer.put(Finish(trial.outcome, trial.t))

    def abandon(self, reason: str) -> None:
        """The session ended: discard an uncommitted attempt (called once, after the loop stopped)."""
        if self._started and not self._finished:
            self.writer.put(Abort(reason))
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
                   for i, e in enumerate(x for x in trial.events if x.kind == EventKind.SWITCH_PROMPT)]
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
        return study_snapshot(self.trial, self._names, self._ids,
                              method=self.trial.spec.method.value, grasp=self._grasp, lease=lease,
                              mode_label=self.binding.trial.mode_label, study=self.public_state(),
                              rumble_on=self.rumble)


__all__ = ["PAUSE_REASONS", "PAUSE_STALE_S", "StudyTrialEngine", "WRONG_DEVICE_NOTICE_S"]
