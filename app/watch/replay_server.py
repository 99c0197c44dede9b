"""Serving replays: open recordings by an unguessable id, their pages, their viser websockets.

A :class:`ReplayHub` owns one internal viser server (:class:`app.web.viser_wire`'s sibling
:class:`app.web.viewer.ViserHost`, started on first use) and the open replays by id. Opening a
recording (:meth:`ReplayHub.open`) reads and checks it first — a file that cannot be replayed
raises :class:`participants.recording.RecordingError` naming the problem and opens nothing.
The id (``secrets.token_urlsafe(16)``) is the capability: whoever opened the replay (the
``iagf-sa replay`` command, or a signed-in researcher through the study's researcher API) gets
its address ``<prefix>/replay/<id>``; the page and its websocket answer 404 / close 1008 to any
other id. Replays are forgotten after :data:`REPLAY_TTL_S` without a viewer, at most
:data:`MAX_REPLAYS` are open (the oldest goes first).

Each browser tab of a replay gets its own :class:`app.watch.replay_view.ReplayView` (its own time,
speed and player), built on a thread of its own when viser reports the tab's client.
"""

from __future__ import annotations

import logging
import secrets
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fastapi import APIRouter, HTTPException, WebSocket
from fastapi.responses import HTMLResponse

from app.watch.replay import TrialReplay
from app.watch.hub import ViewHub, viewer_refusal

log = logging.getLogger("iagf.app.watch.replay")

#: An open replay without a viewer is forgotten after this [s].
REPLAY_TTL_S = 3600.0
#: At most this many replays are open at once (the oldest is closed first).
MAX_REPLAYS = 16


@dataclass
class OpenReplay:
    rid: str
    replay: TrialReplay
    opened_at: float = field(default_factory=time.monotonic)
    views: dict[int, Any] = field(default_factory=dict)  # viser client id -> ReplayView


class ReplayHub(ViewHub[OpenReplay]):
    """The open replays of one server process (thread-safe)."""

    def open(self, path: str | Path) -> str:
        """Open the recording at ``path`` for replay; its id. RecordingError: not replayable."""
        replay = TrialReplay.open(path)
        rid = secrets.token_urlsafe(16)
        with self._lock:
            now = time.monotonic()
            for k, o in list(self._open.items()):
                if not o.views and now - o.opened_at > REPLAY_TTL_S:
                    del self._open[k]
            while len(self._open) >= MAX_REPLAYS:
                oldest = min(self._open.values(), key=lambda o: o.opened_at)
                for v in oldest.views.values():
                    v.close()
                del self._open[oldest.rid]
            self._open[rid] = OpenReplay(rid, replay)
        log.info("replay opened: %s (%d frames, %.2f s)", Path(path).name, len(replay.frames),
                 replay.duration)
        return rid

    def _claimed(self, rid: str, client: Any) -> None:
        from app.watch.replay_view import ReplayView

        o = self.get(rid)
        if o is None:
            return
        view = ReplayView(client, o.replay)
        with self._lock:
            o.views[client.client_id] = view

        def build() -> None:
            try:
                view.build()
            except Exception:
                log.exception("replay %s: the view could not be built", rid[:6])

        threading.Thread(target=build, daemon=True, name=f"replay-build-{client.client_id}").start()

    def _released(self, rid: str, client: Any) -> None:
        o = self.get(rid)
        if o is None:
            return
        with self._lock:
            view = o.views.pop(client.client_id, None)
            o.opened_at = time.monotonic()  # the TTL counts from the last viewer
        if view is not None:
            view.close()


def replay_page(title: str) -> str:
    """viser's own client page (from the installed package) titled for a replay; its viser
    websocket goes to the page's own path, which :func:`add_replay_routes` serves."""
    import html

    from app.web.page import viser_client_html

    return viser_client_html().replace("<title>Viser</title>", f"<title>{html.escape(title)}</title>", 1)


_GONE = """<!doctype html><meta charset="utf-8"><title>Replay not available</title>
<main style="font-family:sans-serif;max-width:40em;margin:3em auto"><h1>This replay is not open</h1>
<p>Open it again from the researcher dashboard (or run <code>iagf-sa replay FILE.mcap</code>).</p></main>"""


def add_replay_routes(router: APIRouter, hub: ReplayHub, *, allowed_origins: tuple[str, ...] = ()) -> None:
    """``GET /replay/{id}`` (the page), ``WS /replay/{id}`` (its viser websocket, own origin
    only) and ``GET /replay/{id}/state`` (what each tab's scene shows) on ``router``."""

    @router.get("/replay/{rid}", response_class=HTMLResponse, include_in_schema=False)
    def page(rid: str):
        o = hub.get(rid)
        if o is None:
            return HTMLResponse(_GONE, status_code=404)
        s = o.replay.summary()
        title = f"IAGF-SA replay · {s['participant'] or ''} trial {'' if s['index'] is None else s['index'] + 1}"
        return HTMLResponse(replay_page(title), headers={"Cache-Control": "no-store"})

    @router.get("/replay/{rid}/state", include_in_schema=False)
    def state(rid: str):
        o = hub.get(rid)
        if o is None:
            raise HTTPException(404, detail="no such replay")
        return {"summary": o.replay.summary(), "tabs": [v.describe() for v in hub.views(rid)]}

    @router.websocket("/replay/{rid}")
    async def ws(websocket: WebSocket, rid: str):
        if hub.get(rid) is None:
            await websocket.close(code=1008, reason="no such replay")
            return
        refused = viewer_refusal(websocket, hub, allowed_origins)
        if refused is not None:
            await websocket.close(code=refused[0], reason=refused[1])
            return
        host = hub.host
        await websocket.accept(subprotocol=host.subprotocol)
        await host.proxy(websocket, rid)


def replay_app(path: str | Path):
    """The ``iagf-sa replay`` server: one recording at ``/`` (redirects to its replay page).

    Returns (FastAPI app, hub, replay id); RecordingError if the file cannot be replayed.
    """
    from fastapi import FastAPI
    from fastapi.responses import RedirectResponse

    hub = ReplayHub()
    rid = hub.open(path)
    api = FastAPI(title="IAGF-SA replay", docs_url=None, redoc_url=None, openapi_url=None)
    router = APIRouter()
    add_replay_routes(router, hub)
    api.include_router(router)

    @api.get("/", include_in_schema=False)
    def index():
        return RedirectResponse(f"/replay/{rid}")

    api.state.replay_hub = hub
    return api, hub, rid


__all__ = ["ReplayHub", "add_replay_routes", "replay_app", "replay_page"]
