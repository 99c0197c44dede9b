"""What a session runs and renders: the :class:`View` protocol and a tab's :class:`SessionPlan`.

Free play needs no plan (the registry's own engine and view factories); a study trial
(:mod:`app.study.live`) hands the registry a plan per tab through a :data:`SessionPlanner`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

from app.session.engine import EngineFactory, Snapshot

if TYPE_CHECKING:
    from app.session.session import Session


class View(Protocol):
    """What renders a session into its tab (``app.view.session_view.SessionView``); its publisher
    thread calls :meth:`build` once, :meth:`update` per snapshot, :meth:`close` at the end."""

    def build(self) -> None: ...
    def update(self, snap: Snapshot, *, plots: bool) -> None: ...
    def close(self) -> None: ...


#: ``make_view(viser_client, session)``: the view of one session.
ViewFactory = Callable[[Any, "Session"], View]
#: Where a session's messages to its page go (the input websocket's send, JSON-able dicts).
InputSink = Callable[[dict[str, Any]], None]


class SessionRefused(Exception):
    """A :data:`SessionPlanner` refuses a session for this tab (the message says why)."""


@dataclass(frozen=True)
class SessionPlan:
    """What a tab's session runs instead of free play (a study trial, :mod:`app.study.live`).

    ``method`` is what the session reports as its method (a study reports its "Mode k" label,
    never the method); ``on_end(session, reason)`` runs once after the session has stopped.
    """

    make_engine: EngineFactory
    make_view: ViewFactory | None
    method: str
    on_end: Callable[["Session", str], None] | None = None


#: ``plan_for(tab)``: the tab's plan, None for free play; raises SessionRefused to refuse.
SessionPlanner = Callable[[str], SessionPlan | None]
