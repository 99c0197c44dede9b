"""All live sessions by tab id (:class:`SessionRegistry`), and the policies it applies to them.

Policies (plain functions of the live sessions, applied with the registry's lock held at every
start and end): which sessions run at full priority (:func:`runs_realtime`), whether the loops
echo each applied input at once (:func:`echo_on`), the interpreter's switch interval
(:func:`switch_interval_s`), and where a plan's loop may run (:func:`isolation_for`).
"""

from __future__ import annotations

import logging
import pickle
import secrets
import sys
import threading
import time
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from app.session.engine import EngineFactory
from app.session.plan import SessionPlan, SessionPlanner, SessionRefused, ViewFactory
from app.session.session import Session
from app.session.settings import Isolation, SessionSettings
from app.web.security import short
from iagf.methods import Method

log = logging.getLogger("iagf.app.session.registry")

#: The interpreter's switch interval while a session's loop runs in a thread of the server [s]
#: (the loop needs the interpreter lock back within a tick), and otherwise (Python's default:
#: with the shorter one, the few threads per session and the event loop hand the lock back and
#: forth so often that the event loop's cost grows, benchmarks/load.py) [s].
THREAD_LOOP_SWITCH_S = 5e-4
DEFAULT_SWITCH_S = 5e-3


def isolation_for(make_engine: EngineFactory, wanted: Isolation) -> Isolation:
    """``wanted``, except THREAD for a factory that cannot cross into a process (a closure
    over live objects, e.g. a study trial's engine that records into the server's store)."""
    if wanted is not Isolation.PROCESS:
        return Isolation(wanted)
    try:
        pickle.dumps(make_engine)
    except Exception:
        return Isolation.THREAD
    return Isolation.PROCESS


def runs_realtime(live: Iterable[Session], settings: SessionSettings) -> bool:
    """Whether a session joining ``live`` runs at full priority: while fewer than the realtime
    capacity of them do (:mod:`app.session.priority`)."""
    return sum(s.realtime for s in live) < settings.realtime_capacity


def echo_on(n_live: int, settings: SessionSettings) -> bool:
    """Whether the loops echo applied inputs at once with ``n_live`` sessions live
    (:attr:`app.session.settings.SessionSettings.echo_sessions`)."""
    return n_live <= settings.echo_capacity


def switch_interval_s(live: Iterable[Session]) -> float:
    """The interpreter's switch interval for these live sessions [s]: short while a loop runs
    in a thread of this process, else the default (see :data:`THREAD_LOOP_SWITCH_S`)."""
    threaded = any(s.isolation is Isolation.THREAD for s in live)
    return THREAD_LOOP_SWITCH_S if threaded else DEFAULT_SWITCH_S


def new_tab_id() -> str:
    """A random tab id (what the page makes itself; used when it sent none)."""
    return secrets.token_urlsafe(16)


@dataclass(frozen=True, slots=True)
class _Claim:
    """A viser client of the tab connected: start its session."""

    client: Any


@dataclass(frozen=True, slots=True)
class _Release:
    """End the tab's session — only the one of ``client`` / ``session`` when given."""

    client: Any
    session: Session | None
    reason: str


#: Most input websockets that may wait for their tab's session at once (more are refused).
MAX_WAITERS = 256


class TooManyWaiting(Exception):
    """More input websockets wait for sessions than :data:`MAX_WAITERS`."""


class SessionRegistry:
    """All live sessions by tab id, and the last ended ones (thread-safe).

    Lifecycle order (invariant): the claims and releases of one tab — a viser client connecting,
    disconnecting, a loop crashing — run one after another, in the order they happened, on
    that tab's lifecycle thread (:meth:`claim`, :meth:`release`); a release therefore never
    runs before the start it undoes has registered and started its session, and it ends only
    the session of the client it names (not a newer one of the same tab). Different tabs'
    lifecycles run concurrently.
    """

    def __init__(
        self,
        *,
        make_engine: EngineFactory,
        make_view: ViewFactory | None,
        settings: SessionSettings = SessionSettings(),
        default_method: str = Method.IAGF_SA.value,
        max_sessions: int = 16,
        plan_for: SessionPlanner | None = None,
    ) -> None:
        self._plan_for = plan_for
        self._make_engine = make_engine
        self._make_view = make_view
        self.settings = settings
        self.default_method = default_method
        self.max_sessions = max_sessions
        self._lock = threading.Lock()
        self._live: dict[str, Session] = {}
        self.ended: deque[dict[str, Any]] = deque(maxlen=64)
        self._closing: dict[str, Session] = {}  # ended, threads still being joined
        self._changed = threading.Condition(self._lock)
        self._ops: dict[str, deque[_Claim | _Release]] = {}  # per-tab lifecycle queues
        self._waiters: dict[str, list[tuple[Any, Any]]] = {}  # tab -> [(event loop, future)]
        self._n_waiters = 0

    # ------------------------------------------------------------------ lifecycle (ordered)
    def claim(self, tab: str, client: Any) -> None:
        """A viser client of ``tab`` connected: start its session (returns at once)."""
        self._post(tab, _Claim(client))

    def release(self, tab: str, client: Any) -> None:
        """That client disconnected: end the session it started (returns at once)."""
        self._post(tab, _Release(client, None, "disconnected"))

    def _post(self, tab: str, op: _Claim | _Release) -> None:
        with self._lock:
            q = self._ops.get(tab)
            first = q is None
            if first:
                q = self._ops[tab] = deque()
            q.append(op)
        if first:
            threading.Thread(target=self._run_ops, args=(tab,), name=f"life-{tab[:6]}",
                             daemon=True).start()

    def _run_ops(self, tab: str) -> None:
        while True:
            with self._lock:
                q = self._ops[tab]
                if not q:
                    del self._ops[tab]
                    self._changed.notify_all()
                    return
                op = q.popleft()
            try:
                match op:
                    case _Claim(client=client):
                        self.start(tab, client)
                    case _Release(client=client, session=session, reason=reason):
                        self.end(tab, reason, client=client, session=session)
            except Exception:
                log.exception("session %s: lifecycle step %s failed", short(tab),
                              type(op).__name__)

    def settled(self) -> bool:
        """No claim or release is queued or running (for tests and the soak benchmark)."""
        with self._lock:
            return not self._ops

    # ------------------------------------------------------------------ waiting (event loop)
    async def wait_for_async(self, tab: str, timeout: float) -> Session | None:
        """Await the tab's session (None after ``timeout`` [s]) without holding a thread.

        Cancelling the awaiting task (its client left) removes the waiter at once. Raises
        :class:`TooManyWaiting` when :data:`MAX_WAITERS` already wait."""
        import asyncio

        loop = asyncio.get_running_loop()
        fut: asyncio.Future[Session] = loop.create_future()
        entry = (loop, fut)
        with self._lock:
            session = self._live.get(tab)
            if session is not None:
                return session
            if self._n_waiters >= MAX_WAITERS:
                raise TooManyWaiting(f"{self._n_waiters} input connections already wait "
                                     "for their sessions")
            self._waiters.setdefault(tab, []).append(entry)
            self._n_waiters += 1
        try:
            return await asyncio.wait_for(fut, timeout)
        except TimeoutError:
            return None
        finally:
            with self._lock:
                entries = self._waiters.get(tab)
                if entries is not None and entry in entries:
                    entries.remove(entry)
                    self._n_waiters -= 1
                    if not entries:
                        del self._waiters[tab]

    @property
    def waiting(self) -> int:
        """How many input websockets wait for a session now."""
        with self._lock:
            return self._n_waiters

    def _wake_waiters(self, tab: str, session: Session) -> None:
        """Hand the new session to the tab's waiters (call with the lock held)."""
        for loop, fut in self._waiters.pop(tab, []):
            self._n_waiters -= 1

            def deliver(fut: Any = fut) -> None:
                if not fut.done():
                    fut.set_result(session)

            try:
                loop.call_soon_threadsafe(deliver)
            except RuntimeError:  # that event loop has closed
                pass

    def start(self, tab: str, client: Any) -> Session | None:
        """Create and start the session of a newly connected tab (None when full)."""
        with self._lock:
            if tab in self._live:
                log.warning("tab %s connected twice; the older session ends", short(tab))
                old = self._live.pop(tab)
            else:
                old = None
            if len(self._live) >= self.max_sessions:
                log.error("refusing a session for tab %s: %d sessions live", short(tab), len(self._live))
                return None
        if old is not None:
            with self._lock:
                self._closing[tab] = old
            self._finish(old, "replaced")
        try:
            plan = self._plan_for(tab) if self._plan_for is not None else None
        except SessionRefused as exc:
            log.warning("refusing a session for tab %s: %s", short(tab), exc)
            return None
        if plan is None:
            plan = SessionPlan(self._make_engine, self._make_view, self.default_method)
        session = Session(tab=tab, client=client, make_engine=plan.make_engine,
                          make_view=plan.make_view, settings=self.settings,
                          method=plan.method, on_failed=self._failed,
                          isolation=isolation_for(plan.make_engine, self.settings.isolation))
        session.plan = plan
        with self._lock:  # the priority is decided where the session joins: no two take one slot
            if len(self._live) >= self.max_sessions:  # others joined while the plan was made
                log.error("refusing a session for tab %s: %d sessions live", short(tab),
                          len(self._live))
                return None
            realtime = runs_realtime(self._live.values(), self.settings)
            session.realtime = realtime  # read first by start() below
            # registered before it starts (so no two starts take one slot); only this tab's
            # lifecycle thread can end it, after this method returns
            self._live[tab] = session
            self._set_switch_interval()
            self._set_echo()
        try:
            session.start()
        except Exception:
            log.exception("session %s: could not start", short(tab))
            with self._lock:
                if self._live.get(tab) is session:
                    del self._live[tab]
                self._set_switch_interval()
                self._set_echo()
            session.close("failed to start")
            return None
        with self._lock:
            self._changed.notify_all()
            self._wake_waiters(tab, session)
        log.info("session %s started (%s, %s)", short(tab), session.method,
                 "realtime" if realtime else "best-effort: the realtime sessions are full")
        return session

    def _failed(self, session: Session) -> None:
        self._post(session.tab, _Release(None, session, "crashed"))

    def _set_switch_interval(self) -> None:
        """Apply :func:`switch_interval_s` to this process (call with the lock held)."""
        sys.setswitchinterval(switch_interval_s(self._live.values()))

    def _set_echo(self) -> None:
        """Apply :func:`echo_on` to every live session (call with the lock held)."""
        on = echo_on(len(self._live), self.settings)
        for s in self._live.values():
            s.set_echo(on)

    def end(self, tab: str, reason: str, *, client: Any = None,
            session: Session | None = None) -> None:
        """End the tab's live session — only if it is ``session`` / belongs to ``client``
        when given (a release of an older client never ends a newer session of the tab)."""
        with self._lock:
            live = self._live.get(tab)
            if live is not None and ((session is not None and live is not session)
                                     or (client is not None and live.client is not client)):
                live = None
            session = live
            if session is not None:
                del self._live[tab]
                self._closing[tab] = session
            self._changed.notify_all()
            self._set_switch_interval()
            self._set_echo()
        if session is not None:
            self._finish(session, reason)

    def _finish(self, session: Session, reason: str) -> None:
        session.close(reason)
        plan = getattr(session, "plan", None)
        if plan is not None and plan.on_end is not None:
            try:
                plan.on_end(session, reason)
            except Exception:
                log.exception("session %s: on_end failed", short(session.tab))
        summary = session.status()
        summary.pop("state", None)
        with self._lock:
            self.ended.append(summary)
            if self._closing.get(session.tab) is session:
                del self._closing[session.tab]

    def get(self, tab: str) -> Session | None:
        with self._lock:
            return self._live.get(tab)

    def wait_for(self, tab: str, timeout: float) -> Session | None:
        """Block (not in an event loop!) until the tab's session exists, or ``timeout`` [s]."""
        deadline = time.monotonic() + timeout
        with self._lock:
            while tab not in self._live:
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._changed.wait(left)
            return self._live[tab]

    def live(self) -> list[Session]:
        with self._lock:
            return list(self._live.values())

    def find_ended(self, tab: str) -> dict[str, Any] | None:
        """The summary of an ended session (also while its threads are still being joined)."""
        with self._lock:
            closing = self._closing.get(tab)
            for s in reversed(self.ended):
                if s["id"] == tab:
                    return s
        if closing is not None:
            summary = closing.status()
            summary.pop("state", None)
            summary["alive"] = False
            return summary
        return None

    def close_all(self) -> None:
        for s in self.live():
            self.end(s.tab, "server stopped")
