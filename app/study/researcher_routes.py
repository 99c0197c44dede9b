"""The researcher's study routes: the dashboard, participants and links, progress, export and
analysis, replays of recorded trials and live spectating of running sessions.

Every API route here requires the researcher's Bearer credential (:mod:`app.study.access`);
the replay and spectate pages' own addresses are unguessable ids given only by these routes.
Blinding: a study trial's method is listed and shown to a spectator only if the study's
``StudyConfig.spectator_sees_method`` allows it (free play's always).
"""

from __future__ import annotations

import io
import zipfile
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from fastapi import APIRouter, Depends, HTTPException, Request
from fastapi.responses import FileResponse, HTMLResponse, Response

from app.study.access import guard
from app.study.participant_routes import ASSETS
from app.watch.replay_server import ReplayHub, add_replay_routes
from app.watch.spectate import SessionGone, SpectateHub, add_spectate_routes
from app.web.security import short
from iagf.errors import IAGFError
from participants import analysis
from participants.storage import ParticipantRow
from participants.study_service import StudyService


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


def add_researcher_routes(router: APIRouter, service: StudyService, *, researcher: Callable[..., None],
                          output_dir: Path, prefix: str, public_url: str | None) -> None:
    """``GET /researcher`` (the dashboard) and the researcher API: participants and their
    links, progress, export (a zip) and analysis.

    ``public_url``: the scheme and host participants' links start with (``serve --public-url``);
    None: the address the dashboard was opened at (the answers warn when that is a loopback
    address).
    """

    @router.get("/researcher", response_class=HTMLResponse, include_in_schema=False)
    def researcher_page():
        return FileResponse(ASSETS / "researcher.html", media_type="text/html")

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


def add_replay_api(router: APIRouter, service: StudyService, replays: ReplayHub, *,
                   researcher: Callable[..., None], prefix: str) -> None:
    """The researcher's replays of recorded trials: a participant's recordings, opening one
    (its page's unguessable address), then the replay's page and websocket
    (:func:`app.watch.replay_server.add_replay_routes`)."""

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


def add_spectate_api(router: APIRouter, service: StudyService, hub: SpectateHub, *,
                     researcher: Callable[..., None], prefix: str,
                     sessions: Callable[[], Any] | None, binding: Callable[[str], Any] | None) -> None:
    """``GET /api/researcher/live`` (the running sessions: free play and study trials) and
    ``POST /api/researcher/live/{id}/spectate`` (a read-only live view's address: an
    unguessable id given only here, to the researcher credential; 404 naming an unknown or
    ended session), then the view's page and websocket (:func:`app.watch.spectate.add_spectate_routes`).

    ``sessions()``: the server's :class:`app.session.registry.SessionRegistry` (None: no
    server, no sessions to list); ``binding(tab)``: the study trial a session's tab is bound to
    (:meth:`app.study.live.StudyLive.binding`; None: no live trials).
    """

    def registry() -> Any:
        if sessions is None:
            raise HTTPException(404, detail="no running session has this id")
        return sessions()

    def describe(s) -> dict[str, Any]:
        b = binding(s.tab) if binding is not None else None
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
    def live_sessions():
        """The running sessions a researcher may watch."""
        live = [] if sessions is None else sessions().live()
        return {"sessions": [describe(s) for s in live if s.alive]}

    @router.post("/api/researcher/live/{tab}/spectate", dependencies=[Depends(researcher)])
    def spectate(tab: str):
        reg = registry()
        s = reg.get(tab)
        if s is None or not s.alive:
            ended = reg.find_ended(tab)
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


__all__ = ["add_replay_api", "add_researcher_routes", "add_spectate_api", "is_loopback_url",
           "participant_link"]
