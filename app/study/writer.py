"""The trial writer: one live trial's MCAP recording and its commit, off the loop thread.

The study trial engine (:mod:`app.study.trial_engine`, on the session's 1 kHz loop thread) puts
one typed message per thing to keep (:class:`Sample`, :class:`Event`, :class:`Frame`,
:class:`Pause`, :class:`NetworkSummary`, :class:`WrongDevice`, then :class:`Finish` or
:class:`Abort`); the writer's own thread does every slow step (MCAP writes, fsync, the database
commit), so none of them delays a tick.

Invariants: each decision step's sample is written with the events of its step
[t_k, t_{k+1}) and the input device that drove it; the trial is committed (status, metrics from
``Trial.metrics()``, network and input summaries) in one transaction after the file is closed,
or discarded by :class:`Abort`. Metrics are computed here, never taken from the browser.
"""

from __future__ import annotations

import logging
import queue
import threading
from dataclasses import dataclass
from typing import Any

from app.study.bindings import BindingState, LiveBinding
from iagf.events import TrialEvent, TrialOutcome
from iagf.metrics import TrialMetrics
from participants.recording import (NO_DEVICE, RecordedSample, TrialFrame, TrialRecorder,
                                   input_summary)
from participants.storage import STATUS_OF_OUTCOME
from participants.study_service import StudyService

log = logging.getLogger("iagf.app.study")

@dataclass(frozen=True, slots=True)
class Sample:
    """A decision step's ``iagf.trial.TrialSample`` and the input device that drove it
    (:data:`participants.recording.NO_DEVICE`: no live input)."""

    sample: Any
    device: str = NO_DEVICE


@dataclass(frozen=True, slots=True)
class Event:
    """A trial event (on ``/trial/event``, and with its step's sample)."""

    event: TrialEvent


@dataclass(frozen=True, slots=True)
class Frame:
    """A scene frame for the replay."""

    frame: TrialFrame


@dataclass(frozen=True, slots=True)
class Pause:
    """The trial clock stood still from trial time ``t`` [s] for ``duration_s`` [wall s]."""

    t: float
    reason: str
    duration_s: float


@dataclass(frozen=True, slots=True)
class NetworkSummary:
    """The trial's :class:`app.session.netstats.NetStats` summary at trial time ``t`` [s]."""

    t: float
    summary: dict[str, Any]


@dataclass(frozen=True, slots=True)
class WrongDevice:
    """Readings refused as from another device since the trial clock started."""

    n: int


@dataclass(frozen=True, slots=True)
class Finish:
    """The trial ended with ``outcome`` at trial time ``t_end`` [s]: write the rest, commit."""

    outcome: TrialOutcome
    t_end: float


@dataclass(frozen=True, slots=True)
class Abort:
    """The session ended before the trial did: discard the recording."""

    reason: str


Message = Sample | Event | Frame | Pause | NetworkSummary | WrongDevice | Finish | Abort


class TrialWriter:
    """The recorder thread of one binding: MCAP writes and the commit, off the loop thread.

    ``trial``: the ``iagf.trial.Trial`` (its ``metrics()`` and ``t_grasp`` are read at the
    commit, after its last tick); ``spec``: the recording's trial metadata (its
    ``input_device`` names the one device allowed to drive).
    """

    def __init__(self, binding: LiveBinding, service: StudyService, trial: Any, *,
                 spec: dict[str, Any]) -> None:
        self.binding = binding
        self.service = service
        self.trial = trial
        self.path = service.recording_path(binding.participant, binding.trial.index)
        self._spec = spec
        self._q: queue.SimpleQueue[Message] = queue.SimpleQueue()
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

    def put(self, msg: Message) -> None:
        self._q.put(msg)

    def join(self, timeout: float) -> bool:
        return self.done.wait(timeout)

    def _run(self) -> None:
        rec: TrialRecorder | None = None
        pending: Sample | None = None  # written once the next sample shows where its step ends
        events: list[TrialEvent] = []
        try:
            rec = TrialRecorder(self.path, spec=self._spec)
            while True:
                match self._q.get():
                    case Sample() as item:
                        if pending is not None:
                            step = tuple(e.kind for e in events if e.t < item.sample.t)
                            events = [e for e in events if e.t >= item.sample.t]
                            self._write(rec, pending, step)
                        pending = item
                    case WrongDevice(n):
                        self.wrong_device = int(n)
                    case Frame(frame):
                        rec.frame(frame)
                    case NetworkSummary(t_net, summary):
                        self.network = summary
                        rec.network(t_net, summary)
                    case Pause(t_p, reason, dur):  # on /trial/event and in the store's events
                        rec.event(t_p, "pause", detail=reason, duration_s=round(dur, 3))
                        self.service.store.add_event(
                            "trial_pause", participant_id=self.binding.participant.id,
                            trial_idx=self.binding.trial.index,
                            data={"t": round(t_p, 3), "reason": reason, "duration_s": round(dur, 3)})
                    case Event(e):
                        events.append(e)
                        rec.event(e.t, e.kind, **{k: v for k, v in (("goal", e.goal),
                                                                  ("detail", e.detail)) if v})
                    case Abort(reason):
                        rec.abort()
                        self.binding.state = BindingState.ABANDONED
                        log.info("participant %s trial %d abandoned (%s); it will be re-run",
                                 self.binding.participant.code, self.binding.trial.index, reason)
                        return
                    case Finish(outcome, t_end):
                        if pending is not None:
                            self._write(rec, pending, tuple(e.kind for e in events))
                        allowed = self._spec.get("input_device")
                        self.input = input_summary(allowed, self.devices, self.wrong_device)
                        rec.input(t_end, self.input)
                        self._commit(rec, outcome, t_end)
                        return
                    case other:
                        raise TypeError(f"the trial writer got an unknown message {other!r}")
        except Exception as exc:  # never let a recorder error pass silently
            log.exception("participant %s trial %d: recording/commit failed",
                          self.binding.participant.code, self.binding.trial.index)
            if rec is not None and not rec.closed:
                rec.abort()
            self.binding.error = f"the trial could not be stored: {exc}"
            self.binding.state = BindingState.FAILED
        finally:
            self.done.set()

    def _write(self, rec: TrialRecorder, item: Sample, step: tuple[str, ...]) -> None:
        rec.write(RecordedSample.of_step(item.sample, events=step, device=item.device))
        self.devices.append(item.device)
        self.samples += 1

    def _commit(self, rec: TrialRecorder, outcome: TrialOutcome, t_end: float) -> None:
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


__all__ = ["Abort", "Event", "Finish", "Frame", "Message", "NetworkSummary", "Pause", "Sample",
           "TrialWriter", "WrongDevice"]
