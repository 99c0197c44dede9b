"""The participant's study routes: their page, its assets, and their API (keyed by token).

Participant link: ``/study/#t=<token>``; the page sends the token in the
``X-Participant-Token`` header (:mod:`app.study.access`). Every step goes through
:class:`participants.study_service.StudyService`, which enforces the study's order; each answer
is the participant's next step.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from fastapi import APIRouter, Depends, HTTPException
from fastapi.responses import FileResponse, HTMLResponse
from pydantic import BaseModel, ConfigDict

from app.study.access import guard, participant_dependency, unprocessable
from iagf.metrics import METRIC_NAMES, TrialMetrics
from participants.storage import ParticipantRow, TrialStatus
from participants.study_service import StudyService

ASSETS = Path(__file__).resolve().parents[2] / "web_assets" / "study"
_ASSET_TYPES = {".html": "text/html", ".js": "text/javascript", ".css": "text/css"}


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ConsentIn(_Strict):
    version: str


class TrialReportIn(_Strict):
    status: str
    duration_s: float
    metrics: dict[str, float | None]


class QuestionnaireIn(_Strict):
    device: str
    mode_label: str
    instrument: str
    answers: Any
    touched: Any = None
    pairs: Any = None  # the weighted NASA-TLX's 15 pairwise choices


def add_participant_pages(router: APIRouter) -> None:
    """``GET /`` (the participant's page) and ``GET /assets/{name}`` (the study's HTML, JS and
    CSS under ``web_assets/study``; 404 for any other name)."""

    @router.get("/", response_class=HTMLResponse, include_in_schema=False)
    def participant_page():
        return FileResponse(ASSETS / "participant.html", media_type="text/html")

    @router.get("/assets/{name}", include_in_schema=False)
    def asset(name: str):
        path = ASSETS / name
        if "/" in name or name.startswith(".") or path.suffix not in _ASSET_TYPES or not path.is_file():
            raise HTTPException(404, detail="no such asset")
        return FileResponse(path, media_type=_ASSET_TYPES[path.suffix])


def add_participant_api(router: APIRouter, service: StudyService, *,
                        accept_client_trial_reports: bool = False) -> None:
    """The participant's API under ``/api/me``: next step, consent, phases, breaks and trials
    started by the page (``…/trials/{i}/start``).

    ``accept_client_trial_reports``: also ``POST …/trials/{i}/complete`` with a summary from
    the client (scripted / headless runs); in the browser study the session ends trials
    through :meth:`StudyService.end_trial` instead.
    """
    participant = participant_dependency(service)

    @router.get("/api/me/next")
    def next_step(p: ParticipantRow = Depends(participant)):
        return {"code": p.code, **service.next_step(p)}

    @router.post("/api/me/consent")
    def consent(body: ConsentIn, p: ParticipantRow = Depends(participant)):
        guard(service.consent, p, body.version)
        return service.next_step(p)

    @router.post("/api/me/consent/decline")
    def decline(body: ConsentIn, p: ParticipantRow = Depends(participant)):
        guard(service.decline, p, body.version)
        return service.next_step(p)

    @router.post("/api/me/phase/{phase}/done")
    def phase_done(phase: str, p: ParticipantRow = Depends(participant)):
        guard(service.phase_done, p, phase)
        return service.next_step(p)

    @router.post("/api/me/break/{block}/done")
    def break_done(block: int, p: ParticipantRow = Depends(participant)):
        """End the break before device block ``block`` (409 when no such break is due)."""
        guard(service.break_done, p, block)
        return service.next_step(p)

    @router.post("/api/me/trials/{index}/start")
    def start_trial(index: int, p: ParticipantRow = Depends(participant)):
        t = guard(service.begin_trial, p, index)
        return service.participant_view(t, service.config.n_trials)

    if accept_client_trial_reports:
        @router.post("/api/me/trials/{index}/complete")
        def complete_trial(index: int, body: TrialReportIn, p: ParticipantRow = Depends(participant)):
            extra = set(body.metrics) - set(METRIC_NAMES)
            if extra:
                raise unprocessable(f"metrics.{sorted(extra)[0]}", f"unexpected field; valid: {list(METRIC_NAMES)}")
            for name in METRIC_NAMES:
                if name not in body.metrics:
                    raise unprocessable(f"metrics.{name}", "missing")
                v = body.metrics[name]
                if v is not None and not math.isfinite(v):
                    raise unprocessable(f"metrics.{name}", "must be finite or null")
            if not math.isfinite(body.duration_s) or body.duration_s < 0:
                raise unprocessable("duration_s", "must be a finite number >= 0 [s]")
            m = TrialMetrics(**{n: math.nan if body.metrics[n] is None else float(body.metrics[n])
                                for n in METRIC_NAMES})
            if body.status not in (TrialStatus.COMPLETED, TrialStatus.TIMEOUT):
                raise unprocessable("status", "must be 'completed' or 'timeout'")
            guard(service.end_trial, p, index, status=body.status, metrics=m, duration_s=body.duration_s)
            return service.next_step(p)


def add_questionnaire_api(router: APIRouter, service: StudyService) -> None:
    """``POST /api/me/questionnaire``: a block's questionnaire answers (422 naming the field)."""
    participant = participant_dependency(service)

    @router.post("/api/me/questionnaire")
    def questionnaire(body: QuestionnaireIn, p: ParticipantRow = Depends(participant)):
        guard(service.submit_questionnaire, p, device=body.device, mode_label=body.mode_label,
              instrument=body.instrument, answers=body.answers, touched=body.touched,
              pairs=body.pairs)
        return service.next_step(p)


__all__ = ["ASSETS", "add_participant_api", "add_participant_pages", "add_questionnaire_api"]
