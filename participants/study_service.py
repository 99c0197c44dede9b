"""The study's flow over the store: what a participant does next, and what the app calls.

Order per participant: consent → tutorial → practice → trials of device block 1 → CAS and SUS
(and the NASA-TLX when ``StudyConfig.tlx`` is on) for every method of block 1 → trials of block
2 → questionnaires of block 2 → done. Every form is the same for every method except its
"Mode k" label.

The live trial is run by the app's session; it asks :meth:`StudyService.begin_trial` for the
full :class:`~participants.storage.TrialRow` (method included) and calls
:meth:`StudyService.end_trial` (or :meth:`end_trial_from_recording`) when the trial ends —
that one call commits the trial. The participant's own view (:meth:`participant_view`) never
names the method: it shows the block's mode label ("Mode 2").
"""

from __future__ import annotations

from pathlib import Path

from iagf.errors import IAGFError
from iagf.metrics import TrialMetrics
from participants.questionnaires import QuestionnaireError, definition, validate
from participants.recording import read_trial
from participants.schedule import make_schedule, mode_label_to_method
from participants.storage import (
    ENDED_STATUSES,
    Conflict,
    NotFound,
    ParticipantRow,
    StudyStore,
    TrialRow,
    TrialStatus,
)
from participants.study import Device, Method, PhaseKind, StudyConfig, TLXMode


#: The S2 tasks the practice trials cycle through (the pipeline's goal-switching tasks).
PRACTICE_TASKS = ("A->C", "B->A", "C->A", "B->C")
#: Seeds of practice trials are trial_seed(study seed, participant, PRACTICE_SEED_BASE + n).
PRACTICE_SEED_BASE = 10_000


def practice_plan(config: StudyConfig, ordinal: int) -> list[dict]:
    """The participant's practice trials: for each device in their device order, each mode
    label in order (``{"n", "device", "mode_label", "task"}``; never the method)."""
    sched = make_schedule(config, ordinal)
    out = []
    for device in sched.device_order:
        for i in range(len(sched.method_order)):
            n = len(out)
            out.append({"n": n, "device": device.value, "mode_label": f"Mode {i + 1}",
                        "task": PRACTICE_TASKS[n % len(PRACTICE_TASKS)]})
    return out


class StudyService:
    def __init__(self, store: StudyStore, study_id: str, *, recordings_dir: str | Path) -> None:
        self.store = store
        self.study_id = study_id
        self.config: StudyConfig = store.study_config(study_id)
        self.recordings_dir = Path(recordings_dir)

    @classmethod
    def open(cls, store: StudyStore, config: StudyConfig, *, recordings_dir: str | Path) -> StudyService:
        """Use the store's latest study, or create one from ``config`` if there is none."""
        ids = store.study_ids()
        sid = ids[-1] if ids else store.create_study(config)
        return cls(store, sid, recordings_dir=recordings_dir)

    # --- participants ----------------------------------------------------------------------
    def create_participant(self) -> tuple[ParticipantRow, str]:
        return self.store.create_participant(self.study_id)

    def authenticate(self, token: str) -> ParticipantRow:
        p = self.store.participant_by_token(token)
        if p is None or p.study_id != self.study_id:
            raise NotFound("unknown participant token")
        return p

    def consent(self, p: ParticipantRow, version: str) -> None:
        if version != self.config.consent.version:
            raise Conflict(f"consent version {version!r} is not the current one "
                           f"({self.config.consent.version!r}); reload the page")
        self.store.record_consent(p.id, version)

    def decline(self, p: ParticipantRow, version: str) -> None:
        """The participant declines consent: recorded; :meth:`next_step` is ``declined`` from
        now on and every later step is refused."""
        if version != self.config.consent.version:
            raise Conflict(f"consent version {version!r} is not the current one "
                           f"({self.config.consent.version!r}); reload the page")
        self.store.record_decline(p.id, version)

    def new_link_token(self, code: str) -> str:
        """Rotate the access token of participant ``code`` (the researcher's "New link"): the
        old link stops working; the new token is returned once."""
        for p in self.store.participants(self.study_id):
            if p.code == code:
                return self.store.rotate_token(p.id)
        raise NotFound(f"no participant {code!r} in this study")

    def phase_done(self, p: ParticipantRow, phase: str) -> None:
        try:
            kind = PhaseKind(phase)
        except ValueError:
            raise NotFound(f"unknown phase {phase!r}; valid: {[k.value for k in PhaseKind]}") from None
        step = self.next_step(p)
        if step["kind"] != kind.value:
            raise Conflict(f"{kind.value} is not the next step (next: {step['kind']})")
        if step["guided"] and not step["complete"]:
            raise Conflict(f"the {kind.value} is not complete yet: "
                           + ("do every step first" if kind is PhaseKind.TUTORIAL
                              else "do every practice trial first"))
        self.store.mark_phase_done(p.id, kind)

    def _guided(self, p: ParticipantRow, kind: PhaseKind) -> dict:
        """A phase's live part (``StudyConfig.guided_phases``; :mod:`app.study.phases`):
        ``guided``, ``complete`` and, for practice, its ``items`` (each with ``done`` and
        ``outcome``) and ``next`` (the first not done, or None). From the store's events."""
        if not self.config.guided_phases:
            return {"guided": False, "complete": True}
        if kind is PhaseKind.TUTORIAL:
            return {"guided": True, "complete": bool(self.store.events_of(p.id, "tutorial_complete"))}
        done = {e["data"]["n"]: e["data"] for e in self.store.events_of(p.id, "practice_trial")}
        items = [dict(it, done=it["n"] in done, outcome=done.get(it["n"], {}).get("outcome"))
                 for it in practice_plan(self.config, p.ordinal)]
        nxt = next((it["n"] for it in items if not it["done"]), None)
        return {"guided": True, "complete": nxt is None, "items": items, "next": nxt}

    # --- flow ------------------------------------------------------------------------------
    def pending_forms(self, p: ParticipantRow, device_block: int) -> list[dict]:
        sched = make_schedule(self.config, p.ordinal)
        device = sched.device_order[device_block]
        done = self.store.answered(p.id)
        forms = []
        for i, m in enumerate(sched.method_order):
            for inst in self.config.instruments:
                if (device.value, m.value, inst) not in done:
                    forms.append(dict(device=device.value, device_block=device_block,
                                      mode_label=f"Mode {i + 1}", instrument=inst))
        return forms

    def next_step(self, p: ParticipantRow) -> dict:
        """What the participant does next, as JSON-able data (never names the method)."""
        p = self.store.participant(p.id)
        if p.declined:
            return {"kind": "declined", **self.contact()}
        if p.consent_version is None:
            return {"kind": "consent", "version": self.config.consent.version,
                    "text": self.config.consent.text, **self.contact()}
        for phase in self.config.phases:
            done = p.tutorial_done if phase.kind is PhaseKind.TUTORIAL else p.practice_done
            if not done:
                return {"kind": phase.kind.value, "duration_s": phase.duration_s, "text": phase.text,
                        **self._guided(p, phase.kind)}
        trials = self.store.trials(p.id)
        n_blocks = len(self.config.devices)
        for b in range(n_blocks):
            block = [t for t in trials if t.device_block == b]
            pending = [t for t in block if not t.status.ended]
            if pending:
                return {"kind": "trial", **self.participant_view(pending[0], len(trials))}
            forms = self.pending_forms(p, b)
            if forms:
                f = forms[0]
                form = definition(f["instrument"], tlx_weighted=self.config.tlx is TLXMode.WEIGHTED)
                return {"kind": "questionnaire", **f, "form": form, "remaining": len(forms)}
            if b + 1 < n_blocks and self._break_due(p, b + 1, trials):
                nxt = make_schedule(self.config, p.ordinal).device_order[b + 1]
                return {"kind": "break", "device_block": b + 1, "device": nxt.value}
        return {"kind": "done", "n_trials": len(trials)}

    def _break_due(self, p: ParticipantRow, block: int, trials: list[TrialRow]) -> bool:
        """A break before device block ``block``: the study has breaks, the participant has not
        ended this one, and no trial of the block has begun."""
        if not self.config.breaks:
            return False
        if any(t.device_block == block and t.status is not TrialStatus.PENDING for t in trials):
            return False
        return not any((e["data"] or {}).get("device_block") == block
                       for e in self.store.events_of(p.id, "break_done"))

    def break_done(self, p: ParticipantRow, block: int) -> None:
        """The participant ends the break before device block ``block`` (it must be the next
        step; recorded as the event ``break_done`` with the block)."""
        step = self.next_step(p)
        if step["kind"] != "break" or step["device_block"] != block:
            raise Conflict(f"no break before block {block} is due now (next: {step['kind']})")
        self.store.add_event("break_done", participant_id=p.id, data={"device_block": block})

    def contact(self) -> dict:
        """Whom to ask about the study (``StudyConfig.contact_name`` / ``contact_email``)."""
        return {"contact_name": self.config.contact_name, "contact_email": self.config.contact_email}

    @staticmethod
    def participant_view(t: TrialRow, n_trials: int) -> dict:
        return {"index": t.index, "n_trials": n_trials, "device": t.device.value,
                "device_block": t.device_block, "mode_label": t.mode_label, "scenario": t.scenario,
                "first_goal": t.task.goals[0], "timeout_s": t.timeout_s, "status": t.status.value}

    def _require_trial_next(self, p: ParticipantRow, index: int) -> None:
        step = self.next_step(p)
        if step["kind"] != "trial" or step["index"] != index:
            where = step["kind"] if step["kind"] != "trial" else f"trial {step['index']}"
            raise Conflict(f"trial {index} is not the next step (next: {where})")

    # --- trials: what the app calls --------------------------------------------------------
    def begin_trial(self, p: ParticipantRow, index: int) -> TrialRow:
        """Mark trial ``index`` running and return its full spec (for the app's session)."""
        self._require_trial_next(p, index)
        return self.store.start_trial(p.id, index)

    def recording_path(self, p: ParticipantRow, index: int) -> Path:
        return self.recordings_dir / self.study_id / p.code / f"trial_{index:03d}.mcap"

    def end_trial(self, p: ParticipantRow, index: int, *, status: TrialStatus | str, metrics: TrialMetrics,
                  duration_s: float, mcap_path: str | Path | None = None,
                  network: dict | None = None, input: dict | None = None) -> TrialRow:
        """Commit the end of a running trial (one transaction; ``network``: its network summary;
        ``input``: its input devices, ``participants.recording.input_summary``)."""
        return self.store.finish_trial(p.id, index, status=status, metrics=metrics, duration_s=duration_s,
                                       mcap_path=None if mcap_path is None else str(mcap_path),
                                       network=network, input=input)

    def end_trial_from_recording(self, p: ParticipantRow, index: int, mcap_path: str | Path, *,
                                 goal_xy) -> TrialRow:
        """Compute the four metrics from the trial's MCAP file and commit the trial."""
        rec = read_trial(mcap_path)
        status = rec.outcome.get("status")
        if status not in ENDED_STATUSES:
            raise IAGFError(f"recording {mcap_path} has no final outcome (status {status!r})")
        return self.end_trial(p, index, status=status, metrics=rec.metrics(goal_xy),
                              duration_s=float(rec.outcome["duration_s"]), mcap_path=mcap_path,
                              network=rec.network or None, input=rec.input or None)

    # --- questionnaires --------------------------------------------------------------------
    def submit_questionnaire(self, p: ParticipantRow, *, device: str, mode_label: str, instrument: str,
                             answers, touched=None, pairs=None) -> None:
        """Validate and store one form (raises QuestionnaireError naming the field; stores nothing then).

        ``pairs``: the 15 pairwise choices of the weighted NASA-TLX (``StudyConfig.tlx ==
        "weighted"``); a TLX form in a study without the TLX is refused on ``instrument``.
        """
        if instrument == "TLX" and self.config.tlx is TLXMode.OFF:
            raise QuestionnaireError("instrument", "this study does not use the NASA-TLX; "
                                                   f"its questionnaires are {list(self.config.instruments)}")
        response = validate(instrument, answers, touched, pairs,
                            tlx_weighted=self.config.tlx is TLXMode.WEIGHTED)
        try:
            dev = Device(device)
        except ValueError:
            raise Conflict(f"unknown device {device!r}") from None
        step = self.next_step(p)
        if step["kind"] != "questionnaire" or step["device"] != dev.value:
            raise Conflict(f"no questionnaire for {dev.value} is due now (next: {step['kind']})")
        sched = make_schedule(self.config, p.ordinal)
        try:
            method: Method = mode_label_to_method(sched, mode_label)
        except IAGFError as e:
            raise Conflict(str(e)) from None
        self.store.submit_answers(p.id, device=dev, method=method, response=response)

    # --- researcher ------------------------------------------------------------------------
    def progress(self) -> list[dict]:
        out = []
        for p in self.store.participants(self.study_id):
            trials = self.store.trials(p.id)
            ended = [t for t in trials if t.status.ended]
            wrong = sum((t.input or {}).get("wrong_device") or 0 for t in trials)
            drove = sorted({t.input["device"] for t in trials if t.input and t.input.get("device")})
            out.append(dict(code=p.code, ordinal=p.ordinal, consented=p.consent_version is not None,
                            declined=p.declined, devices_used=drove, wrong_device_inputs=wrong,
                            trials_done=len(ended), trials_total=len(trials),
                            timeouts=sum(t.status is TrialStatus.TIMEOUT for t in trials),
                            forms_done=len(self.store.answered(p.id)),
                            forms_total=len(self.config.devices) * len(self.config.methods) * len(self.config.instruments),
                            next=self.next_step(p)["kind"]))
        return out

    def frames(self):
        return self.store.frames(self.study_id)
