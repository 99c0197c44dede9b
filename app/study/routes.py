"""Study-mode HTTP routes: participant pages/API keyed by token, researcher dashboard/API.

Participant link: ``/study/#t=<token>``. The token sits in the URL *fragment*, which browsers
never send to the server, so it never appears in access logs; the page sends it in the
``X-Participant-Token`` header. Researcher routes require ``Authorization: Bearer <credential>``
(compared in constant time). Errors: 401 bad credential/token, 404 unknown thing, 409 out of
order or already done, 422 invalid input with ``detail[].loc`` naming the field — nothing is
stored on any error.
"""

from __future__ import annotations

import hmac
import io
import math
import re
import zipfile
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from fastapi import APIRouter, Depends, Header, HTTPException, Request, WebSocket
from fastapi.responses import FileResponse, HTMLResponse, Response
from pydantic import BaseModel, ConfigDict

from iagf.errors import IAGFError
from iagf.metrics import METRIC_NAMES, TrialMetrics
from participants import analysis
from participants.questionnaires import QuestionnaireError
from participants.storage import Conflict, NotFound, ParticipantRow, StudyStore
from participants.study import StudyConfig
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


def _422(field: str, msg: str) -> HTTPException:
    return HTTPException(422, detail=[{"loc": ["body", *field.split(".")], "msg": msg, "type": "value_error"}])


def study_input_attr(config: StudyConfig, device: Any) -> str:
    """The trial page's ``data-study-input`` (JSON): ``{"device": "gamepad" | "spacemouse",
    "deadzone": float, "sensitivity": float, "deadman": bool}`` — the trial's one input device
    (:func:`app.session.input.input_device_for`) and the study's input settings, shown read-only."""
    import json

    from app.session.input import input_device_for

    return json.dumps({"device": input_device_for(device).value, "deadzone": config.deadzone,
                       "sensitivity": config.sensitivity, "deadman": config.deadman})


def participant_link(base: str, prefix: str, token: str) -> str:
    """The participant's link ``<base><prefix>/#t=<token>`` (``base``: scheme and host, no
    trailing slash)."""
    return f"{base.rstrip('/')}{prefix}/#t={token}"


def is_loopback_url(url: str) -> bool:
    """True when ``url``'s host is a loopback address (a link nobody else can open)."""
    import ipaddress
    from urllib.parse import urlsplit

    host = (urlsplit(url).hostname or "").strip("[]")
    if host == "localhost" or host.endswith(".localhost"):
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def study_router(store: StudyStore, *, researcher_token: str, output_dir: str | Path,
                 config: StudyConfig | None = None, prefix: str = "/study",
                 accept_client_trial_reports: bool = False,
                 live_policy: str | None = None, tab_keys: Any = None,
                 live_rumble: bool = False, public_url: str | None = None) -> APIRouter:
    """Build the study router over ``store`` (its latest study, or a new one from ``config``).

    ``accept_client_trial_reports``: allow ``POST …/trials/{i}/complete`` with a summary from
    the client (scripted / headless runs). In the browser study the app's session ends trials
    through :meth:`StudyService.end_trial` instead, so it is off by default.

    ``live_policy``: run trials live in the served app (:mod:`app.study.live`) with these
    policies ("act" or "analytic"): adds ``POST /api/me/trials/{i}/live``, ``GET/POST
    /api/me/live/{tab}[/go]``, the trial page ``GET {prefix}/session/{tab}`` and its viser
    websocket; ``router.live`` is the :class:`app.study.live.StudyLive` (its ``plan_for`` goes
    to the session registry).

    ``public_url``: the scheme and host participants' links start with (``serve --public-url``,
    e.g. ``https://study.example.org``); None: the address the dashboard was opened at (the
    dashboard warns when that is a loopback address).
    """
    if not isinstance(researcher_token, str) or len(researcher_token) < 16:
        raise ValueError("researcher_token must be a string of at least 16 characters")
    output_dir = Path(output_dir)
    service = StudyService.open(store, config or StudyConfig(), recordings_dir=output_dir / "recordings")
    router = APIRouter(prefix=prefix)
    router.service = service  # type: ignore[attr-defined]  # for the app (sessions) and tests
    live = None
    if live_policy is not None:
        from app.study.live import StudyLive

        live = StudyLive(service, policy=live_policy, tab_keys=tab_keys, rumble=live_rumble)
    router.live = live  # type: ignore[attr-defined]
    expected = researcher_token.encode()

    def researcher(authorization: str | None = Header(default=None)) -> None:
        given = b""
        if authorization and authorization.startswith("Bearer "):
            given = authorization[len("Bearer "):].encode()
        if not hmac.compare_digest(given, expected):
            raise HTTPException(401, detail="researcher credential required",
                                headers={"WWW-Authenticate": "Bearer"})

    def participant(x_participant_token: str | None = Header(default=None)) -> ParticipantRow:
        try:
            return service.authenticate(x_participant_token or "")
        except NotFound:
            raise HTTPException(401, detail="unknown participant token") from None

    def guard(fn, *args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except QuestionnaireError as e:
            raise _422(e.field, e.reason) from None
        except Conflict as e:
            raise HTTPException(409, detail=str(e)) from None
        except NotFound as e:
            raise HTTPException(404, detail=str(e)) from None
        except IAGFError as e:
            raise HTTPException(422, detail=str(e)) from None

    # --- pages -----------------------------------------------------------------------------
    @router.get("/", response_class=HTMLResponse, include_in_schema=False)
    def participant_page():
        return FileResponse(ASSETS / "participant.html", media_type="text/html")

    @router.get("/researcher", response_class=HTMLResponse, include_in_schema=False)
    def researcher_page():
        return FileResponse(ASSETS / "researcher.html", media_type="text/html")

    @router.get("/assets/{name}", include_in_schema=False)
    def asset(name: str):
        path = ASSETS / name
        if "/" in name or name.startswith(".") or path.suffix not in _ASSET_TYPES or not path.is_file():
            raise HTTPException(404, detail="no such asset")
        return FileResponse(path, media_type=_ASSET_TYPES[path.suffix])

    # --- researcher API --------------------------------------------------------------------
    def link_base(request: Request) -> str:
        return public_url or str(request.base_url).rstrip("/")

    def link_info(request: Request) -> dict[str, Any]:
        base = link_base(request)
        warn = None
        if is_loopback_url(base):
            warn = (f"Participant links start with {base}, a loopback address only this computer "
                    "can open. Start the server with --public-url https://<your host> (or open "
                    "the dashboard at the address participants use) before sending links.")
        return {"link_base": base + prefix + "/", "link_warning": warn}

    @router.post("/api/researcher/participants", dependencies=[Depends(researcher)])
    def create_participant(request: Request):
        p, token = service.create_participant()
        return {"code": p.code, "ordinal": p.ordinal, "token": token, "link": f"{prefix}/#t={token}",
                "url": participant_link(link_base(request), prefix, token), **link_info(request)}

    @router.post("/api/researcher/participants/{code}/link", dependencies=[Depends(researcher)])
    def new_link(code: str, request: Request):
        """A new link for participant ``code`` (their token rotated: the old link stops working)."""
        token = guard(service.new_link_token, code)
        return {"code": code, "token": token, "link": f"{prefix}/#t={token}",
                "url": participant_link(link_base(request), prefix, token), **link_info(request)}

    @router.get("/api/researcher/progress", dependencies=[Depends(researcher)])
    def progress(request: Request):
        return {"study_id": service.study_id, "n_trials": service.config.n_trials,
                "participants": service.progress(), **link_info(request)}

    @router.get("/api/researcher/export", dependencies=[Depends(researcher)])
    def export(anonymised: bool = False):
        stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S%fZ")
        kind = "anonymised" if anonymised else "full"
        out = output_dir / "exports" / f"{stamp}-{kind}"
        paths = analysis.export(service.frames(), out, anonymised=anonymised)
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
            for p in paths:
                z.write(p, p.name)
        return Response(buf.getvalue(), media_type="application/zip",
                        headers={"Content-Disposition": f'attachment; filename="iagf-sa-{kind}-{stamp}.zip"'})

    @router.post("/api/researcher/analyze", dependencies=[Depends(researcher)])
    def analyze():
        written = analysis.analyze(service.frames(), output_dir / "analysis")
        return {"files": sorted(p.name for p in written.values()), "report": f"{prefix}/api/researcher/analysis/report.html"}

    @router.get("/api/researcher/analysis/{name}", dependencies=[Depends(researcher)])
    def analysis_file(name: str):
        path = output_dir / "analysis" / name
        if "/" in name or name.startswith(".") or path.suffix not in (".html", ".png", ".csv") or not path.is_file():
            raise HTTPException(404, detail="no such analysis file; run analyze first")
        media = {".html": "text/html", ".png": "image/png", ".csv": "text/csv"}[path.suffix]
        return FileResponse(path, media_type=media)

    # --- researcher: replay of recorded trials (app.watch.replay_server) ------------------------
    from app.watch.replay_server import ReplayHub, add_replay_routes

    replays = ReplayHub()
    router.replays = replays  # type: ignore[attr-defined]

    def _participant_by_code(code: str) -> ParticipantRow:
        for p in service.store.participants(service.study_id):
            if p.code == code:
                return p
        raise HTTPException(404, detail=f"no participant {code!r} in this study")

    @router.get("/api/researcher/participants/{code}/recordings", dependencies=[Depends(researcher)])
    def recordings(code: str):
        """The participant's trials that have a recording (index, status, method, task,
        ``network``: the trial's network summary with its ``quality`` grade, or None, and
        ``input``: the device that drove it and the readings refused, or None)."""
        from app.session.netstats import graded

        p = _participant_by_code(code)
        return {"code": code, "trials": [
            {"index": t.index, "status": t.status, "method": t.method.value,
             "mode_label": t.mode_label, "device": t.device.value, "task": t.task.id,
             "duration_s": t.duration_s, "network": graded(t.network, t.duration_s),
             "input": t.input}
            for t in service.store.trials(p.id) if t.mcap_path]}

    @router.post("/api/researcher/participants/{code}/trials/{index}/replay",
                 dependencies=[Depends(researcher)])
    def open_replay(code: str, index: int):
        """Open the replay of a recorded trial: its page's address (an unguessable id, given
        only here, to a signed-in researcher). 404 no such trial or recording; 422 a recording
        that cannot be replayed (the detail names the problem)."""
        p = _participant_by_code(code)
        row = next((t for t in service.store.trials(p.id) if t.index == index), None)
        if row is None or not row.mcap_path:
            raise HTTPException(404, detail=f"participant {code} has no recorded trial {index}")
        try:
            rid = replays.open(row.mcap_path)
        except IAGFError as e:
            raise HTTPException(422, detail=str(e)) from None
        return {"url": f"{prefix}/replay/{rid}"}

    add_replay_routes(router, replays)

    # --- researcher: live spectating of running sessions (app.watch.spectate) -------------------
    _add_spectate_routes(router, service, live, prefix=prefix, researcher=researcher)

    # --- participant API -------------------------------------------------------------------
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
                raise _422(f"metrics.{sorted(extra)[0]}", f"unexpected field; valid: {list(METRIC_NAMES)}")
            for name in METRIC_NAMES:
                if name not in body.metrics:
                    raise _422(f"metrics.{name}", "missing")
                v = body.metrics[name]
                if v is not None and not math.isfinite(v):
                    raise _422(f"metrics.{name}", "must be finite or null")
            if not math.isfinite(body.duration_s) or body.duration_s < 0:
                raise _422("duration_s", "must be a finite number >= 0 [s]")
            m = TrialMetrics(**{n: math.nan if body.metrics[n] is None else float(body.metrics[n])
                                for n in METRIC_NAMES})
            if body.status not in ("completed", "timeout"):
                raise _422("status", "must be 'completed' or 'timeout'")
            guard(service.end_trial, p, index, status=body.status, metrics=m, duration_s=body.duration_s)
            return service.next_step(p)

    if live is not None:
        _add_live_routes(router, live, prefix=prefix, participant=participant, guard=guard,
                         config=service.config)

    @router.post("/api/me/questionnaire")
    def questionnaire(body: QuestionnaireIn, p: ParticipantRow = Depends(participant)):
        guard(service.submit_questionnaire, p, device=body.device, mode_label=body.mode_label,
              instrument=body.instrument, answers=body.answers, touched=body.touched,
              pairs=body.pairs)
        return service.next_step(p)

    return router


def _add_spectate_routes(router: APIRouter, service: StudyService, live, *, prefix: str,
                         researcher) -> None:
    """``GET /api/researcher/live`` (the running sessions: free play and study trials) and
    ``POST /api/researcher/live/{id}/spectate`` (a read-only live view's address: an
    unguessable id given only here, to the researcher credential; 404 naming an unknown or
    ended session), then the view's page and websocket (:func:`app.watch.spectate.add_spectate_routes`).
    A study trial's method name is listed and shown only if the study's
    ``StudyConfig.spectator_sees_method`` allows it; free play's always."""
    from app.web.security import short
    from app.watch.spectate import SessionGone, SpectateHub, add_spectate_routes

    hub = SpectateHub()
    router.spectate = hub  # type: ignore[attr-defined]

    def describe(s) -> dict[str, Any]:
        b = live.binding(s.tab) if live is not None else None
        if b is None:
            return {"id": s.tab, "kind": "free play", "title": f"free play {short(s.tab)}",
                    "method": s.method, "participant": None, "trial": None,
                    "spectators": hub.watching(s)}
        see = service.config.spectator_sees_method
        return {"id": s.tab, "kind": "study", "participant": b.participant.code,
                "trial": b.trial.index, "mode_label": b.trial.mode_label,
                "title": f"participant {b.participant.code} · trial {b.trial.index + 1} "
                         f"({b.trial.mode_label})",
                "method": b.trial.method.value if see else None, "spectators": hub.watching(s)}

    @router.get("/api/researcher/live", dependencies=[Depends(researcher)])
    def live_sessions(request: Request):
        """The running sessions a researcher may watch."""
        return {"sessions": [describe(s) for s in request.app.state.iagf.registry.live() if s.alive]}

    @router.post("/api/researcher/live/{tab}/spectate", dependencies=[Depends(researcher)])
    def spectate(tab: str, request: Request):
        registry = request.app.state.iagf.registry
        s = registry.get(tab)
        if s is None or not s.alive:
            ended = registry.find_ended(tab)
            if ended is not None:
                raise HTTPException(404, detail=f"session {short(tab)} has ended "
                                                f"({ended.get('end_reason') or 'ended'})")
            raise HTTPException(404, detail="no running session has this id")
        d = describe(s)
        try:
            sid = hub.open(s, method=d["method"], title=d["title"])
        except SessionGone as e:
            raise HTTPException(404, detail=f"session {short(tab)}: {e}") from None
        return {"url": f"{prefix}/spectate/{sid}", **{k: d[k] for k in ("kind", "title", "method")}}

    add_spectate_routes(router, hub)


def _add_live_routes(router: APIRouter, live, *, prefix: str, participant, guard,
                     config: StudyConfig) -> None:
    """The live-trial routes (see :mod:`app.study.live` for the flow)."""

    from app.web.page import render_page

    tab_re = re.compile(r"^[A-Za-z0-9_-]{16,64}$")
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
        b = phases.binding(tab) if tab_re.match(tab) else None
        if b is None:
            return HTMLResponse(_GONE_PAGE.format(home=prefix + "/"), status_code=404)
        if b.state not in ("waiting", "abandoned"):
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
        if not tab_re.match(tab) or phases.binding(tab) is None:
            await ws.close(code=1008, reason="no tutorial or practice for this tab")
            return
        await ws.app.state.serve_viser(ws, tab)

    @router.get("/session/{tab}", response_class=HTMLResponse, include_in_schema=False)
    def live_page(tab: str):
        b = live.binding(tab) if tab_re.match(tab) else None
        if b is None:
            return HTMLResponse(_GONE_PAGE.format(home=prefix + "/"), status_code=404)
        if live.binding(tab).state not in ("waiting", "abandoned"):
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
        if not tab_re.match(tab) or live.binding(tab) is None:
            await ws.close(code=1008, reason="no live trial for this tab")
            return
        await ws.app.state.serve_viser(ws, tab)


_GONE_PAGE = """<!doctype html><meta charset="utf-8"><title>Trial not available</title>
<link rel="stylesheet" href="{home}assets/study.css"><main class="card"><h1>This trial page has expired</h1>
<p>Go back to <a href="{home}">your study page</a> to continue.</p></main>"""

_OTHER_TAB_PAGE = """<!doctype html><meta charset="utf-8"><title>Open in another tab</title>
<link rel="stylesheet" href="{home}assets/study.css"><main class="card" id="other-tab">
<h1>This trial is open in another tab</h1>
<p>Use the tab where the trial is already open. If you closed it or reloaded this page, go back
to <a href="{home}">your study page</a> and open the trial again there: it starts again from the
beginning.</p></main>"""

__all__ = ["study_router", "ASSETS"]
