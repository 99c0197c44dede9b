"""The study router: every study route under one prefix, from injected parts.

:func:`study_router` only wires routes to what it is given (the service, the live trials, the
replay and spectate hubs, the server's sessions and viser proxy); it builds none of them and
hangs nothing on the router — :func:`app.study.compose.compose_study` makes the parts. The
routes themselves are in :mod:`app.study.participant_routes`, :mod:`app.study.researcher_routes`
and :mod:`app.study.live_routes`; who may call them and the error statuses in
:mod:`app.study.access`.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from fastapi import APIRouter

from app.study.access import participant_dependency
from app.study.live import StudyLive
from app.study.live_routes import ServeViser, add_live_routes
from app.study.participant_routes import (add_participant_api, add_participant_pages,
                                          add_questionnaire_api)
from app.study.researcher_routes import add_replay_api, add_researcher_routes, add_spectate_api
from app.watch.replay_server import ReplayHub
from app.watch.spectate import SpectateHub
from app.web.security import researcher_dependency
from participants.study_service import StudyService


def study_router(service: StudyService, *, researcher_token: str, output_dir: Path,
                 replays: ReplayHub, spectate: SpectateHub, prefix: str = "/study",
                 accept_client_trial_reports: bool = False, public_url: str | None = None,
                 live: StudyLive | None = None, sessions: Callable[[], Any] | None = None,
                 serve_viser: ServeViser | None = None) -> APIRouter:
    """The study's routes under ``prefix`` over ``service``.

    ``live``: the live trials (None: no live-trial routes; then trials are started by the page
    and, with ``accept_client_trial_reports``, reported by it); ``serve_viser(ws, tab)``: the
    server's viser websocket proxy, for the live pages' scenes (required with ``live``);
    ``sessions()``: the server's session registry, for spectating (None: none listed).
    """
    if live is not None and serve_viser is None:
        raise ValueError("live trials need serve_viser (the server's viser proxy)")
    researcher = researcher_dependency(researcher_token)
    router = APIRouter(prefix=prefix)
    add_participant_pages(router)
    add_researcher_routes(router, service, researcher=researcher, output_dir=output_dir,
                          prefix=prefix, public_url=public_url)
    add_replay_api(router, service, replays, researcher=researcher, prefix=prefix)
    add_spectate_api(router, service, spectate, researcher=researcher, prefix=prefix,
                     sessions=sessions, binding=None if live is None else live.binding)
    add_participant_api(router, service, accept_client_trial_reports=accept_client_trial_reports)
    if live is not None:
        add_live_routes(router, live, prefix=prefix, participant=participant_dependency(service),
                        config=service.config, serve_viser=serve_viser)  # type: ignore[arg-type]
    add_questionnaire_api(router, service)
    return router


__all__ = ["study_router"]
