"""Live bindings: one attempt at one scheduled trial, bound to a fresh, server-made tab id.

A tab id is an unguessable capability (``secrets.token_urlsafe(16)``) that names the trial's
page and session; driving the trial also needs the tab's input key
(:class:`app.web.security.TabKeys`), which only the bound participant receives.

An attempt's state only moves forward along
``waiting → ready → running → ended → committed``; ``abandoned`` (the session ended before the
commit) and ``failed`` (the set-up or the commit failed) end it early, and the trial is re-run
from the study page. The tutorial and practice attempts (:mod:`app.study.phases`) use the same
states.
"""

from __future__ import annotations

import enum
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from participants.storage import ParticipantRow, TrialRow

#: A binding whose page never connected (or whose attempt ended) is forgotten after this [s].
BINDING_TTL_S = 600.0


class BindingState(enum.StrEnum):
    """Where one live attempt stands (its value is what the page is told)."""

    WAITING = "waiting"  # made; the page has not connected yet
    READY = "ready"  # the session runs; the trial clock waits for "go"
    RUNNING = "running"  # the trial clock runs
    ENDED = "ended"  # the trial ended; the recorder is committing it
    COMMITTED = "committed"  # stored: the page moves on
    ABANDONED = "abandoned"  # the session ended before the commit; the trial will be re-run
    FAILED = "failed"  # set-up or commit failed (see error); the trial will be re-run


#: States in which a page may still open an attempt's session (a reload of an unstarted one).
OPENABLE = (BindingState.WAITING, BindingState.ABANDONED)
#: States of an attempt that is over (forgotten after :data:`BINDING_TTL_S`), plus ``waiting``:
#: a page that never connected.
FORGETTABLE = (BindingState.WAITING, BindingState.ABANDONED, BindingState.COMMITTED,
               BindingState.FAILED)


@dataclass
class LiveBinding:
    """One attempt at one scheduled trial, bound to a server-made tab id.

    Mutable: ``state``, ``error``, ``result`` and ``mcap_path`` are written by the session's
    engine (loop thread) and its recorder thread, read by the routes.
    """

    tab: str
    participant: ParticipantRow
    trial: TrialRow
    n_trials: int
    created_at: float = field(default_factory=time.monotonic)  # [monotonic s]
    state: BindingState = BindingState.WAITING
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


__all__ = ["BINDING_TTL_S", "BindingState", "FORGETTABLE", "LiveBinding", "OPENABLE"]
