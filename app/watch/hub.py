"""The shared core of the read-only viewers served beside the sessions (replays, spectating).

A :class:`ViewHub` owns one internal viser server (:class:`app.web.viewer.ViserHost`, started on
first use) reached through the app's websocket proxy, and a table of open entries under
unguessable ids (``secrets.token_urlsafe(16)``: the id is the capability). Each entry holds the
views of its connected browser tabs, by viser client id. Subclasses say what an entry is, how it
is opened and what a connecting tab gets (``_claimed`` / ``_released``). Thread-safe.
"""

from __future__ import annotations

import re
import threading
from typing import Any, Generic, TypeVar

from app.web.security import origin_allowed

#: What a well-formed id looks like (anything else is unknown without a look-up).
ID_RE = re.compile(r"^[A-Za-z0-9_-]{16,64}$")

E = TypeVar("E")  # an open entry: has a ``views`` dict (viser client id -> view)


def viewer_refusal(websocket: Any, hub: "ViewHub", allowed_origins: Any) -> tuple[int, str] | None:
    """Why a viewer's websocket is refused before it reaches ``hub``'s viser server, as the
    (close code, reason) to close it with, or None when it may be accepted: 1008 when its Origin
    is not one of ``allowed_origins`` (:func:`app.web.security.origin_allowed`; checked first,
    so a refused origin never starts the hub's viser host), 1002 when its viser client speaks
    another protocol version than the host's."""
    if not origin_allowed(websocket.headers, allowed_origins):
        return 1008, "origin not allowed"
    host = hub.host
    if host.subprotocol not in (websocket.scope.get("subprotocols") or []):
        return 1002, f"viewer version mismatch: need {host.subprotocol}"
    return None


class ViewHub(Generic[E]):
    """Open entries by id and their viewers' viser server (see the module docstring)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._open: dict[str, E] = {}
        self._host: Any = None

    @property
    def host(self):
        """The hub's internal viser server (:class:`app.web.viewer.ViserHost`), started on first use."""
        with self._lock:
            if self._host is None:
                from app.web.viewer import ViserHost

                self._host = ViserHost(on_claimed=self._claimed, on_released=self._released)
            return self._host

    def get(self, key: str) -> E | None:
        """The open entry of ``key``; None for an unknown or malformed id."""
        if not isinstance(key, str) or not ID_RE.match(key):
            return None
        with self._lock:
            return self._open.get(key)

    def views(self, key: str) -> list[Any]:
        """The views of the tabs connected to ``key`` now (empty when unknown)."""
        o = self.get(key)
        if o is None:
            return []
        with self._lock:
            return list(o.views.values())

    def stop(self) -> None:
        """Close every view, forget every entry and stop the internal viser server."""
        with self._lock:
            host, self._host = self._host, None
            for o in self._open.values():
                for v in o.views.values():
                    v.close()
            self._open.clear()
        if host is not None:
            host.stop()

    def _claimed(self, key: str, client: Any) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _released(self, key: str, client: Any) -> None:  # pragma: no cover - abstract
        raise NotImplementedError
