"""The study's composition root: store → service → live trials → router, each injected into
the next.

:func:`compose_study` is the one place that builds the study's parts; nothing else makes a
:class:`participants.study_service.StudyService` or a :class:`app.study.live.StudyLive` for the
server, and no part reaches back for another (no attribute on the router, nothing found through
``app.state``). The server (:func:`app.web.server.create_app`) opens it from its
:class:`app.study.settings.StudySettings` with :func:`open_study` and injects its own session
registry and viser proxy.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fastapi import APIRouter

from app.study.live import StudyLive
from app.study.live_routes import ServeViser
from app.study.routes import study_router
from app.study.settings import StudySettings
from app.watch.replay_server import ReplayHub
from app.watch.spectate import SpectateHub
from app.web.security import TabKeys
from participants.storage import StudyStore
from participants.study import StudyConfig
from participants.study_service import StudyService


@dataclass(frozen=True)
class Study:
    """A composed study: its parts, made once, and the router that serves them."""

    store: StudyStore
    service: StudyService
    live: StudyLive | None  # None: trials are not run live in this server
    replays: ReplayHub
    spectate: SpectateHub
    router: APIRouter

    def close(self) -> None:
        """Close the store (the server's shutdown, after its sessions ended)."""
        self.store.close()


def compose_study(store: StudyStore, *, researcher_token: str, output_dir: str | Path,
                  config: StudyConfig | None = None, prefix: str = "/study",
                  accept_client_trial_reports: bool = False, live_policy: str | None = None,
                  tab_keys: TabKeys | None = None, live_rumble: bool = False,
                  public_url: str | None = None, sessions: Callable[[], Any] | None = None,
                  serve_viser: ServeViser | None = None) -> Study:
    """Compose the study over ``store`` (its latest study, or a new one from ``config``).

    ``researcher_token``: the researcher routes' Bearer credential (≥ 16 characters);
    ``output_dir``: recordings (``recordings/``), exports and the analysis.
    ``accept_client_trial_reports``: allow ``POST …/trials/{i}/complete`` with a summary from
    the client (scripted / headless runs); off in the browser study, where the session ends
    trials through :meth:`StudyService.end_trial`.
    ``live_policy``: run trials live in the served app (:mod:`app.study.live`) with these
    policies ("act" or "analytic"), with the server's ``tab_keys`` (shared with its input
    websocket), ``live_rumble`` (:attr:`StudySettings.rumble`) and its ``serve_viser`` proxy;
    None: no live trials. ``sessions()``: the server's session registry, for spectating.
    ``public_url``: the scheme and host participants' links start with (None: the address the
    dashboard was opened at).
    """
    if not isinstance(researcher_token, str) or len(researcher_token) < 16:
        raise ValueError("researcher_token must be a string of at least 16 characters")
    output_dir = Path(output_dir)
    service = StudyService.open(store, config or StudyConfig(), recordings_dir=output_dir / "recordings")
    live = None
    if live_policy is not None:
        live = StudyLive(service, policy=live_policy, tab_keys=tab_keys, rumble=live_rumble)
    replays, spectate = ReplayHub(), SpectateHub()
    router = study_router(service, researcher_token=researcher_token, output_dir=output_dir,
                          replays=replays, spectate=spectate, prefix=prefix,
                          accept_client_trial_reports=accept_client_trial_reports,
                          public_url=public_url, live=live, sessions=sessions,
                          serve_viser=serve_viser)
    return Study(store=store, service=service, live=live, replays=replays, spectate=spectate,
                 router=router)


def open_study(settings: StudySettings, *, tab_keys: TabKeys, sessions: Callable[[], Any],
               serve_viser: ServeViser) -> Study:
    """The server's study from its settings: the output folder made, the store opened, trials
    run live with the settings' policies."""
    Path(settings.output_dir).mkdir(parents=True, exist_ok=True)
    return compose_study(StudyStore(settings.db), researcher_token=settings.researcher_token,
                         output_dir=settings.output_dir, config=settings.config,
                         live_policy=settings.policy, tab_keys=tab_keys,
                         live_rumble=settings.rumble, public_url=settings.public_url,
                         sessions=sessions, serve_viser=serve_viser)


__all__ = ["Study", "compose_study", "open_study"]
