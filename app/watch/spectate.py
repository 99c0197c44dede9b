"""Live spectating: a researcher watches a running session, read-only, in a browser tab.

A :class:`SpectateHub` owns its own internal viser server (:class:`app.web.viewer.ViserHost`,
started on first use) — not the sessions' one, so a spectator's viser client is never claimed
by the session registry: it starts no session, takes no client slot, no input lease and no
input connection, and nothing it sends reaches the session's scene or GUI. Each spectator's
client gets a :class:`app.watch.spectator_view.SpectatorView` that draws the session's snapshots on
its own thread.

Opening (:meth:`SpectateHub.open`, from the researcher API only) gives an unguessable id
(``secrets.token_urlsafe(16)``) naming one session: the page ``<prefix>/spectate/<id>`` and its
viser websocket answer 404 / close 1008 to any other id, and to the id of a session that has
ended. At most :data:`MAX_SPECTATORS` watch one session at once; at most :data:`MAX_OPEN` ids
are open (the oldest goes first); an id is forgotten once its session ended and no spectator
watches it.
"""

from __future__ import annotations

import logging
import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from fastapi import APIRouter, HTTPException, WebSocket
from fastapi.responses import HTMLResponse

from app.watch.hub import ViewHub, viewer_refusal

log = logging.getLogger("iagf.app.watch.spectate")

#: Most spectators of one session at once (each costs the server a scene encode per update).
MAX_SPECTATORS = 4
#: Most open spectate ids at once (the oldest is closed first).
MAX_OPEN = 64


class SessionGone(Exception):
    """The session to watch does not exist or has ended (the message says which)."""


@dataclass
class OpenSpectate:
    sid: str
    session: Any  # app.session.session.Session
    method: str | None  # None: hidden from the spectator
    title: str
    opened_at: float = field(default_factory=time.monotonic)
    views: dict[int, Any] = field(default_factory=dict)  # viser client id -> SpectatorView
    sockets: int = 0  # live-view websockets of this id being served now


class SpectateHub(ViewHub[OpenSpectate]):
    """The open spectate ids of one server process (thread-safe)."""

    def open(self, session: Any, *, method: str | None, title: str) -> str:
        """A new spectate id for the live ``session`` (``method``: the name its spectators see,
        None: hidden); SessionGone if it has ended."""
        if not session.alive:
            raise SessionGone(f"the session has ended ({session.end_reason})")
        sid = secrets.token_urlsafe(16)
        with self._lock:
            for k, o in list(self._open.items()):
                if not o.views and not o.session.alive:
                    del self._open[k]
            while len(self._open) >= MAX_OPEN:
                oldest = min(self._open.values(), key=lambda o: o.opened_at)
                for v in oldest.views.values():
                    v.close()
                del self._open[oldest.sid]
            self._open[sid] = OpenSpectate(sid, session, method, title)
        return sid

    def watching(self, session: Any) -> int:
        """How many spectator tabs watch ``session`` now."""
        with self._lock:
            return sum(len(o.views) for o in self._open.values() if o.session is session)

    def enter(self, o: OpenSpectate) -> bool:
        """Take one of the session's :data:`MAX_SPECTATORS` websocket slots (False: all taken);
        checked and taken under one lock, so concurrent connections cannot overshoot."""
        with self._lock:
            if sum(x.sockets for x in self._open.values() if x.session is o.session) >= MAX_SPECTATORS:
                return False
            o.sockets += 1
            return True

    def leave(self, o: OpenSpectate) -> None:
        with self._lock:
            o.sockets -= 1

    def _claimed(self, sid: str, client: Any) -> None:
        from app.watch.spectator_view import SpectatorView

        o = self.get(sid)
        if o is None or not o.session.alive:
            return
        view = SpectatorView(client, o.session, method=o.method, title=o.title)
        with self._lock:
            o.views[client.client_id] = view
        view.start()

    def _released(self, sid: str, client: Any) -> None:
        o = self.get(sid)
        if o is None:
            return
        with self._lock:
            view = o.views.pop(client.client_id, None)
        if view is not None:
            view.close()


_NOT_OPEN = """<!doctype html><meta charset="utf-8"><title>Live view not available</title>
<main style="font-family:sans-serif;max-width:40em;margin:3em auto"><h1>{title}</h1>
<p>{text}</p></main>"""


def add_spectate_routes(router: APIRouter, hub: SpectateHub, *,
                        allowed_origins: Callable[[], tuple[str, ...]] = tuple) -> None:
    """``GET /spectate/{id}`` (the page), ``WS /spectate/{id}`` (its viser websocket, own
    origin only) and ``GET /spectate/{id}/state`` (what each spectator's view shows)."""
    from app.watch.replay_server import replay_page

    def gone(o: OpenSpectate | None) -> HTMLResponse | None:
        if o is None:
            return HTMLResponse(_NOT_OPEN.format(
                title="This live view is not open",
                text="Open it again from the researcher dashboard."), status_code=404)
        if not o.session.alive:
            return HTMLResponse(_NOT_OPEN.format(
                title="The session has ended",
                text=f"The session you wanted to watch ended ({o.session.end_reason})."),
                status_code=404)
        return None

    @router.get("/spectate/{sid}", response_class=HTMLResponse, include_in_schema=False)
    def page(sid: str):
        o = hub.get(sid)
        refused = gone(o)
        if refused is not None:
            return refused
        return HTMLResponse(replay_page(f"IAGF-SA · watching {o.title}"),
                            headers={"Cache-Control": "no-store"})

    @router.get("/spectate/{sid}/state", include_in_schema=False)
    def state(sid: str):
        o = hub.get(sid)
        if o is None:
            raise HTTPException(404, detail="no such live view")
        return {"title": o.title, "alive": o.session.alive, "end_reason": o.session.end_reason,
                "spectators": [v.describe() for v in hub.views(sid)]}

    @router.websocket("/spectate/{sid}")
    async def ws(websocket: WebSocket, sid: str):
        o = hub.get(sid)
        if o is None:
            await websocket.close(code=1008, reason="no such live view")
            return
        if not o.session.alive:
            await websocket.close(code=1008, reason="the session has ended")
            return
        refused = viewer_refusal(websocket, hub, allowed_origins())
        if refused is not None:
            await websocket.close(code=refused[0], reason=refused[1])
            return
        host = hub.host
        if not hub.enter(o):
            await websocket.close(code=1013, reason=f"{MAX_SPECTATORS} spectators already watch")
            return
        try:
            await websocket.accept(subprotocol=host.subprotocol)
            await host.proxy(websocket, sid)
        finally:
            hub.leave(o)


__all__ = ["MAX_SPECTATORS", "SessionGone", "SpectateHub", "add_spectate_routes"]
