"""The live-trial routes: a scheduled trial, the tutorial and the practice trials in the
participant's browser (see :mod:`app.study.live` for the flow of one trial).

Participant API (token in ``X-Participant-Token``): ``POST /api/me/trials/{i}/live`` binds the
trial to a fresh tab, ``GET /api/me/live/{tab}`` its state, ``POST …/go`` starts its clock,
``POST …/continue`` continues a paused trial; the same for a tutorial or practice attempt under
``/api/me/phase/{phase}/live`` and ``/api/me/phase-live/{tab}``. Pages: ``GET /session/{tab}``
and ``GET /phase/{tab}`` (404 an unknown tab, 409 a tab whose session is open elsewhere), and
their viser websockets, served by the injected ``serve_viser(ws, tab)``.
"""

from __future__ import annotations

import json
import re
from collections.abc import Awaitable, Callable
from typing import Any

from fastapi import APIRouter, Depends, HTTPException, WebSocket
from fastapi.responses import HTMLResponse

from app.session.input import input_device_for
from app.study.access import guard
from app.study.bindings import OPENABLE
from app.study.live import StudyLive
from app.web.page import render_page
from participants.storage import ParticipantRow
from participants.study import StudyConfig

#: What a study tab id looks like (``secrets.token_urlsafe(16)``: 22 characters).
TAB_RE = re.compile(r"^[A-Za-z0-9_-]{16,64}$")

ServeViser = Callable[[WebSocket, str], Awaitable[None]]


def study_input_attr(config: StudyConfig, device: Any) -> str:
    """The trial page's ``data-study-input`` (JSON): ``{"device": "gamepad" | "spacemouse",
    "deadzone": float, "sensitivity": float, "deadman": bool}`` — the trial's one input device
    (:func:`app.session.input.input_device_for`) and the study's input settings, shown read-only."""
    return json.dumps({"device": input_device_for(device).value, "deadzone": config.deadzone,
                       "sensitivity": config.sensitivity, "deadman": config.deadman})


def add_live_routes(router: APIRouter, live: StudyLive, *, prefix: str,
                    participant: Callable[..., ParticipantRow], config: StudyConfig,
                    serve_viser: ServeViser) -> None:
    """The live-trial, tutorial and practice routes (see the module)."""

    head = ('<link rel="stylesheet" href="{p}/assets/study-live.css">'
            '<script src="{p}/assets/study-audio.js"></script>'
            '<script src="{p}/assets/study-live.js" data-api="{p}/api/me" data-home="{p}/"></script>'
            ).format(p=prefix)

    @router.post("/api/me/trials/{index}/live")
    def live_trial(index: int, p: ParticipantRow = Depends(participant)):
        b = guard(live.bind, p, index)
        return {**b.public(), "url": f"{prefix}/session/{b.tab}"}

    @router.get("/api/me/live/{tab}")
    def live_status(tab: str, p: ParticipantRow = Depends(participant)):
        b = live.binding_of(p, tab)
        if b is None:
            raise HTTPException(404, detail="no live trial of yours has this tab")
        return b.public()

    @router.post("/api/me/live/{tab}/go")
    def live_go(tab: str, p: ParticipantRow = Depends(participant)):
        return guard(live.go, p, tab).public()

    @router.post("/api/me/live/{tab}/continue")
    def live_continue(tab: str, p: ParticipantRow = Depends(participant)):
        """Continue a paused trial (409 when it is not paused)."""
        return guard(live.resume, p, tab).public()

    # the live tutorial and practice trials (app.study.phases): the same page, in phase mode
    phases = live.phases
    phase_head = head.replace('data-home=', 'data-kind="phase-live" data-home=')

    @router.post("/api/me/phase/{phase}/live")
    def phase_live(phase: str, p: ParticipantRow = Depends(participant)):
        """Open the next tutorial or practice attempt (409 when it is not the next step)."""
        b = guard(phases.bind, p, phase)
        return {**b.public(), "url": f"{prefix}/phase/{b.tab}"}

    @router.get("/api/me/phase-live/{tab}")
    def phase_live_status(tab: str, p: ParticipantRow = Depends(participant)):
        b = phases.binding_of(p, tab)
        if b is None:
            raise HTTPException(404, detail="no tutorial or practice trial of yours has this tab")
        return b.public()

    @router.post("/api/me/phase-live/{tab}/go")
    def phase_live_go(tab: str, p: ParticipantRow = Depends(participant)):
        return guard(phases.go, p, tab).public()

    @router.get("/phase/{tab}", response_class=HTMLResponse, include_in_schema=False)
    def phase_page(tab: str):
        b = phases.binding(tab) if TAB_RE.match(tab) else None
        if b is None:
            return HTMLResponse(_GONE_PAGE.format(home=prefix + "/"), status_code=404)
        if b.state not in OPENABLE:
            return HTMLResponse(_OTHER_TAB_PAGE.format(home=prefix + "/"), status_code=409,
                                headers={"Cache-Control": "no-store"})
        title = "Robot teleoperation study · " + b.phase
        # the tutorial and each practice trial drive with their one device, under the study's
        # input settings, as the scheduled trials do (PhaseEngine.attach_input enforces it)
        html = render_page(title=title, page="study-live", extra_head=phase_head,
                           script_attrs={"tab": tab, "base": f"{prefix}/phase/",
                                         "study-input": study_input_attr(config, b.item["device"])})
        return HTMLResponse(html, headers={"Cache-Control": "no-store"})

    @router.websocket("/phase/{tab}")
    async def phase_viser(ws: WebSocket, tab: str):
        if not TAB_RE.match(tab) or phases.binding(tab) is None:
            await ws.close(code=1008, reason="no tutorial or practice for this tab")
            return
        await serve_viser(ws, tab)

    @router.get("/session/{tab}", response_class=HTMLResponse, include_in_schema=False)
    def live_page(tab: str):
        b = live.binding(tab) if TAB_RE.match(tab) else None
        if b is None:
            return HTMLResponse(_GONE_PAGE.format(home=prefix + "/"), status_code=404)
        if live.binding(tab).state not in OPENABLE:
            # a second tab (or window) on a trial whose page is open: the server runs one
            # session per trial page, so this one must not connect and end the other
            return HTMLResponse(_OTHER_TAB_PAGE.format(home=prefix + "/"), status_code=409,
                                headers={"Cache-Control": "no-store"})
        html = render_page(title="Robot teleoperation study · trial", page="study-live",
                           script_attrs={"tab": tab, "base": f"{prefix}/session/",
                                         "study-input": study_input_attr(config, b.trial.device)},
                           extra_head=head)
        return HTMLResponse(html, headers={"Cache-Control": "no-store"})

    @router.websocket("/session/{tab}")
    async def live_viser(ws: WebSocket, tab: str):
        if not TAB_RE.match(tab) or live.binding(tab) is None:
            await ws.close(code=1008, reason="no live trial for this tab")
            return
        await serve_viser(ws, tab)


_GONE_PAGE = """<!doctype html><meta charset="utf-8"><title>Trial not available</title>
<link rel="stylesheet" href="{home}assets/study.css"><main class="card"><h1>This trial page has expired</h1>
<p>Go back to <a href="{home}">your study page</a> to continue.</p></main>"""

_OTHER_TAB_PAGE = """<!doctype html><meta charset="utf-8"><title>Open in another tab</title>
<link rel="stylesheet" href="{home}assets/study.css"><main class="card" id="other-tab">
<h1>This trial is open in another tab</h1>
<p>Use the tab where the trial is already open. If you closed it or reloaded this page, go back
to <a href="{home}">your study page</a> and open the trial again there: it starts again from the
beginning.</p></main>"""

__all__ = ["TAB_RE", "add_live_routes", "study_input_attr"]
