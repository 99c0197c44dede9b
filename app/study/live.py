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
    the trial writer closes the MCAP file and commits the trial (StudyService.end_trial,
    metrics computed here from ``Trial.metrics()``, never taken from the browser); the state
    says ``committed`` and the page goes back to ``/study/`` for the next step.

One pipeline: the engine (:class:`app.study.trial_engine.StudyTrialEngine`) only drives
:class:`iagf.trial.Trial`; the session's loop thread owns it. Everything slow (MCAP writes,
fsync, the database commit) runs on the binding's trial writer thread
(:class:`app.study.writer.TrialWriter`), fed through a queue, so it never delays a 1 ms tick.

A session that ends before its trial is committed (tab closed, reloaded, network lost, a
newer attempt) abandons the trial: its partial recording is discarded and the trial stays
``running`` in the store, so the participant resumes at it (StudyService.next_step). A server
crash leaves the same state (plus a ``.part`` file the next attempt overwrites).

Blinding (a property of study mode): nothing the participant's browser receives or shows
differs by method except the arm's motion. The session reports the block's "Mode k" label as
its method; every message on the input socket has the same fields with the same meaning under
NA, SA and IAGF-SA (:meth:`app.study.snapshot.StudySnapshot.input_feedback`: no field resistance; a ``rumble``
that is 0 unless :attr:`app.study.settings.StudySettings.rumble` turns it on for every method alike, and then
computed from the arm's motion and the participant's own command only); the participant's
scene has neither the field overlay nor the researcher panel; the switching line is never
drawn (it exists only inside the trial). Free play (with its method selector) is closed in
study mode unless :attr:`app.study.settings.StudySettings.free_play` opens it.

A trial's tab id is in its page's address; driving the trial also needs the tab's input key
(:class:`app.web.security.TabKeys`), which only the bound participant receives (``input_key`` of
``POST …/trials/{i}/live`` and ``GET /api/me/live/{tab}``).
"""

from __future__ import annotations

import logging
import secrets
import threading
import time
from typing import Any

from app.session.plan import SessionPlan, SessionRefused
from app.study.bindings import BINDING_TTL_S, FORGETTABLE, BindingState, LiveBinding
from app.study.phases import StudyPhases
from app.study.trial_engine import StudyTrialEngine
from app.study.view import ParticipantView
from app.web.security import TabKeys
from iagf.config import IAGFConfig
from iagf.policies.kind import PolicyKind
from iagf.errors import IAGFError
from participants.storage import Conflict, NotFound, ParticipantRow
from participants.study_service import StudyService

log = logging.getLogger("iagf.app.study")


class StudyLive:
    """The live trials of a study: bindings tab → trial attempt, and the session planner."""

    def __init__(self, service: StudyService, *, policy: str = "act",
                 config: IAGFConfig = IAGFConfig(), tab_keys: TabKeys | None = None,
                 rumble: bool = False, phases: StudyPhases | None = None) -> None:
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
        #: the live tutorial and practice attempts (app.study.phases), on the same sessions
        self.phases = phases if phases is not None else StudyPhases(
            service, policy=policy, config=config, tab_keys=self.tab_keys)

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
            if b.state in FORGETTABLE and now - b.created_at > BINDING_TTL_S:
                del self._by_tab[tab]

    def binding(self, tab: str) -> LiveBinding | None:
        with self._lock:
            return self._by_tab.get(tab)

    def binding_of(self, p: ParticipantRow, tab: str) -> LiveBinding | None:
        b = self.binding(tab)
        return b if b is not None and b.participant.id == p.id else None

    def go(self, p: ParticipantRow, tab: str) -> LiveBinding:
        """Start the trial clock of the participant's bound trial (its session must be ready)."""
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


__all__ = ["StudyLive"]
