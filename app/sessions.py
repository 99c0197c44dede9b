"""One session per browser tab: its own simulation, its own fixed-rate control loop thread.

Ownership (GUIDE §4: one owner for simulation state): the session's *loop thread* is the only
code that touches its engine (the trial: MuJoCo, decision, field, controller). Everything else
enqueues — the input websocket handler (device readings, visibility), the researcher panel's
callbacks (method, reset) — and the loop thread drains the queue at the start of each tick.

Each tick (1 kHz): drain the queue, read the input lease (:class:`app.input.InputLease`) at the
tick's time, hand the engine the human command ``v_h = u · max_speed`` [m/s] and step it once.
Every ``physics_hz / publish_hz`` ticks the loop takes a :class:`app.engine.Snapshot` of the
engine and hands it to the session's *publisher thread*, which renders it into this tab's viser
scene inside ``client.atomic()`` + ``client.flush()`` and sends the state to the tab's input
websocket (the latency echo, the lease status, the rumble strength). Publishing never runs on
the loop thread, so a slow send cannot delay the physics.

A session ends when its viser client disconnects (tab closed, reloaded, network gone): both
threads stop and are joined, and a summary stays in :attr:`SessionRegistry.ended`.
"""

from __future__ import annotations

import logging
import math
import queue
import secrets
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from app.engine import Engine, EngineFactory, Snapshot
from app.input import LEASE_S, DeviceInput, InputLease, InputMessage, LeasedCommand, Ping, Visibility
from app.loop import FixedRateClock
from iagf.config import IAGFConfig

log = logging.getLogger("iagf.app.sessions")


@dataclass(frozen=True)
class SessionSettings:
    """Rates and limits of a session (keyword-only options, SI units)."""

    physics_hz: float = 1000.0  # MuJoCo step and Eq. 1 impedance [Hz]
    publish_hz: float = 40.0  # scene updates to the browser [Hz] (GUIDE: 30–60 Hz)
    plot_every: int = 4  # update the panel's plots every n-th publish (10 Hz at 40 Hz)
    lease_s: float = LEASE_S  # input lease [s]
    max_speed: float = IAGFConfig().max_speed  # deflection 1 -> this speed [m/s]

    def __post_init__(self) -> None:
        for name in ("physics_hz", "publish_hz", "lease_s", "max_speed"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"SessionSettings.{name} must be a positive number, got {v!r}")
        if self.publish_hz > self.physics_hz:
            raise ValueError("SessionSettings.publish_hz must not exceed physics_hz")


class View(Protocol):
    """What renders a session into its tab (``app.scene.SessionView``)."""

    def build(self) -> None: ...
    def update(self, snap: Snapshot, *, plots: bool) -> None: ...
    def close(self) -> None: ...


ViewFactory = Callable[[Any, "Session"], View]
InputSink = Callable[[dict[str, Any]], None]


class SessionRefused(Exception):
    """A :data:`SessionPlanner` refuses a session for this tab (the message says why)."""


@dataclass(frozen=True)
class SessionPlan:
    """What a tab's session runs instead of free play (a study trial, :mod:`app.study_live`).

    ``method`` is what the session reports as its method (a study reports its "Mode k" label,
    never the method); ``on_end(session, reason)`` runs once after the session has stopped.
    """

    make_engine: EngineFactory
    make_view: ViewFactory | None
    method: str
    on_end: Callable[["Session", str], None] | None = None


#: ``plan_for(tab)``: the tab's plan, None for free play; raises SessionRefused to refuse.
SessionPlanner = Callable[[str], SessionPlan | None]


@dataclass
class LeaseEvent:
    """A lapse of the input lease as the loop saw it (server perf_counter seconds)."""

    reason: str
    last_input_at: float | None  # when the last fresh input arrived
    expired_at: float | None  # when the lease lapsed by rule (last input + lease_s)
    observed_at: float  # the tick that first executed the zero command
    seq: int


@dataclass
class _Shared:
    """State written by the loop thread, read by others (guarded by ``Session._lock``)."""

    snapshot: Snapshot | None = None
    snapshot_serial: int = 0
    applied_seq: int = -1
    applied_t_client: float = 0.0
    lease: LeasedCommand | None = None
    lease_events: deque[LeaseEvent] = field(default_factory=lambda: deque(maxlen=64))
    error: str | None = None


class Session:
    """One tab's simulation, loop thread and publisher thread."""

    def __init__(
        self,
        *,
        tab: str,
        client: Any,
        make_engine: EngineFactory,
        make_view: ViewFactory | None,
        settings: SessionSettings,
        method: str,
        on_failed: Callable[[Session], None] | None = None,
    ) -> None:
        self.tab = tab
        self.client = client
        self.settings = settings
        self.created_at = time.time()
        self._make_engine = make_engine
        self._make_view = make_view
        self._on_failed = on_failed
        self._method = method
        self._engine: Engine = make_engine(method)
        self._lease = InputLease(lease_s=settings.lease_s)
        self._last_input_at: float | None = None
        self._inbox: queue.SimpleQueue[tuple[str, Any, float]] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._shared = _Shared()
        self._new_snapshot = threading.Condition(self._lock)
        self._stop = threading.Event()
        self._clock = FixedRateClock(1.0 / settings.physics_hz)
        self._sink: InputSink | None = None
        self._sink_lock = threading.Lock()
        self.publishes = 0
        self.publish_times: deque[float] = deque(maxlen=400)
        self.input_accepted = 0
        self.view: View | None = None
        self.ended_at: float | None = None
        self.end_reason: str | None = None
        self._loop_thread = threading.Thread(target=self._run_loop, name=f"loop-{tab[:8]}",
                                             daemon=True)
        self._pub_thread = threading.Thread(target=self._run_publisher, name=f"pub-{tab[:8]}",
                                            daemon=True)

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        self._loop_thread.start()
        self._pub_thread.start()

    @property
    def alive(self) -> bool:
        return self.ended_at is None

    def close(self, reason: str) -> None:
        """Stop both threads and join them (idempotent)."""
        if self.ended_at is not None:
            return
        self.end_reason = reason
        self._stop.set()
        with self._lock:
            self._new_snapshot.notify_all()
        for t in (self._loop_thread, self._pub_thread):
            if t.is_alive() and t is not threading.current_thread():
                t.join(timeout=5.0)
        self.ended_at = time.time()
        self._send({"type": "ended", "reason": reason})
        log.info("session %s ended (%s) after %d ticks", self.tab, reason, self._clock.ticks)

    # ------------------------------------------------------------------ handlers (any thread)
    def submit(self, msg: InputMessage, now: float) -> None:
        """Enqueue a validated input message received at server time ``now`` [perf_counter s]."""
        if isinstance(msg, DeviceInput):
            self._inbox.put(("input", msg, now))
        elif isinstance(msg, Visibility):
            self._inbox.put(("visibility", msg.hidden, now))
        elif isinstance(msg, Ping):
            self._send({"type": "pong", "seq": msg.seq, "t": msg.t_client})

    def input_connected(self, sink: InputSink) -> None:
        with self._sink_lock:
            self._sink = sink
        self._inbox.put(("connect", None, time.perf_counter()))

    def input_disconnected(self, sink: InputSink) -> None:
        with self._sink_lock:
            if self._sink is not sink:
                return  # a newer connection already replaced it
            self._sink = None
        self._inbox.put(("disconnect", None, time.perf_counter()))

    def request_method(self, method: str) -> None:
        """Switch NA / SA / IAGF-SA (restarts the free-play trial with the new method)."""
        self._inbox.put(("method", method, time.perf_counter()))

    def request_reset(self) -> None:
        self._inbox.put(("reset", None, time.perf_counter()))

    @property
    def method(self) -> str:
        return self._method

    def engine_model(self) -> Any:
        """The current engine's MuJoCo model (read-only; for drawing the static scene)."""
        return self._engine.model

    # ------------------------------------------------------------------ reads (any thread)
    def snapshot(self) -> Snapshot | None:
        with self._lock:
            return self._shared.snapshot

    def lease_events(self) -> list[LeaseEvent]:
        with self._lock:
            return list(self._shared.lease_events)

    def status_light(self) -> dict[str, Any]:
        """Loop timing and publish rate only (cheap; for the panel)."""
        st = self._clock.stats()
        pub = list(self.publish_times)
        rate = (len(pub) - 1) / (pub[-1] - pub[0]) if len(pub) > 2 and pub[-1] > pub[0] else 0.0
        return {"ticks": st.ticks, "missed": st.missed, "jitter_p50": st.jitter_p50,
                "jitter_p99": st.jitter_p99, "publish_hz": rate}

    def status(self) -> dict[str, Any]:
        """A JSON-able summary for the API (positions in [m], times in [s])."""
        with self._lock:
            snap = self._shared.snapshot
            lease = self._shared.lease
            err = self._shared.error
            applied = self._shared.applied_seq
        st = self._clock.stats()
        pub = list(self.publish_times)
        pub_rate = (len(pub) - 1) / (pub[-1] - pub[0]) if len(pub) > 2 and pub[-1] > pub[0] else 0.0
        out: dict[str, Any] = {
            "id": self.tab,
            "alive": self.alive,
            "method": self._method,
            "created_at": self.created_at,
            "ended_at": self.ended_at,
            "end_reason": self.end_reason,
            "error": err,
            "ticks": st.ticks,
            "missed_ticks": st.missed,
            "dropped_ticks": st.dropped,
            "tick_jitter_p50_s": st.jitter_p50,
            "tick_jitter_p99_s": st.jitter_p99,
            "publishes": self.publishes,
            "publish_hz": pub_rate,
            "input_accepted": self.input_accepted,
            "applied_seq": applied,
            "lease": None if lease is None else {
                "live": lease.live, "reason": lease.reason, "u": list(lease.u),
                "grasp": lease.grasp, "seq": lease.seq},
            "lease_events": [e.__dict__ for e in self.lease_events()][-8:],
        }
        if snap is not None:
            out["state"] = snap.to_json()
        view = self.view
        describe = getattr(view, "describe", None)
        out["scene"] = describe() if describe is not None else None
        return out

    # ------------------------------------------------------------------ loop thread
    def _drain(self, now: float) -> None:
        while True:
            try:
                kind, arg, t = self._inbox.get_nowait()
            except queue.Empty:
                return
            if kind == "input":
                if self._lease.grant(arg, t):
                    self._last_input_at = t
                    self.input_accepted += 1
            elif kind == "visibility":
                self._lease.set_hidden(arg, t)
            elif kind == "connect":
                self._lease.connect()
            elif kind == "disconnect":
                self._lease.disconnect(t)
            elif kind == "method":
                self._method = arg
                self._engine = self._make_engine(arg)
            elif kind == "reset":
                self._engine = self._make_engine(self._method)

    def _run_loop(self) -> None:
        period_ticks = max(1, round(self.settings.physics_hz / self.settings.publish_hz))
        was_live = False
        try:
            while not self._stop.is_set():
                self._clock.wait()
                now = time.perf_counter()
                self._drain(now)
                cmd = self._lease.command(now)
                v_h = np.asarray(cmd.u, dtype=float) * self.settings.max_speed
                self._engine.command(v_h, cmd.grasp)
                self._engine.tick()
                if was_live and not cmd.live:
                    ev = LeaseEvent(cmd.reason, self._last_input_at, cmd.expired_at, now, cmd.seq)
                    with self._lock:
                        self._shared.lease_events.append(ev)
                    log.info("session %s: input lease lapsed (%s)", self.tab, cmd.reason)
                was_live = cmd.live
                if self._clock.ticks % period_ticks == 0:
                    snap = self._engine.observe(method=self._method, lease=cmd)
                    with self._lock:
                        self._shared.snapshot = snap
                        self._shared.snapshot_serial += 1
                        self._shared.lease = cmd
                        self._shared.applied_seq = cmd.seq
                        self._shared.applied_t_client = cmd.t_client
                        self._new_snapshot.notify_all()
        except Exception as exc:  # a crash ends this session only, and tells its page
            log.exception("session %s: control loop crashed", self.tab)
            with self._lock:
                self._shared.error = f"control loop crashed: {exc!r}"
                self._new_snapshot.notify_all()
            self._send({"type": "error", "fatal": True, "error": f"simulation stopped: {exc}"})
            if self._on_failed is not None:
                self._on_failed(self)

    # ------------------------------------------------------------------ publisher thread
    def _send(self, msg: dict[str, Any]) -> None:
        with self._sink_lock:
            sink = self._sink
        if sink is not None:
            sink(msg)

    def _run_publisher(self) -> None:
        view: View | None = None
        try:
            if self._make_view is not None:
                view = self._make_view(self.client, self)
                view.build()
                self.view = view
            serial = 0
            while not self._stop.is_set():
                with self._lock:
                    while self._shared.snapshot_serial == serial and not self._stop.is_set():
                        if self._shared.error is not None:
                            break
                        self._new_snapshot.wait(timeout=0.5)
                    if self._stop.is_set() or self._shared.error is not None:
                        break
                    snap = self._shared.snapshot
                    serial = self._shared.snapshot_serial
                    t_echo = self._shared.applied_t_client
                assert snap is not None
                if view is not None:
                    view.update(snap, plots=self.publishes % self.settings.plot_every == 0)
                self.publishes += 1
                self.publish_times.append(time.perf_counter())
                self._send(snap.input_feedback(t_echo=t_echo))
        except Exception:
            log.exception("session %s: publisher crashed", self.tab)
        finally:
            if view is not None:
                try:
                    view.close()
                except Exception:
                    log.exception("session %s: view close failed", self.tab)


def new_tab_id() -> str:
    """A random tab id (what the page makes itself; used when it sent none)."""
    return secrets.token_urlsafe(16)


class SessionRegistry:
    """All live sessions by tab id, and the last ended ones (thread-safe)."""

    def __init__(
        self,
        *,
        make_engine: EngineFactory,
        make_view: ViewFactory | None,
        settings: SessionSettings = SessionSettings(),
        default_method: str = "IAGF-SA",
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

    def start(self, tab: str, client: Any) -> Session | None:
        """Create and start the session of a newly connected tab (None when full)."""
        with self._lock:
            if tab in self._live:
                log.warning("tab %s connected twice; the older session ends", tab)
                old = self._live.pop(tab)
            else:
                old = None
            if len(self._live) >= self.max_sessions:
                log.error("refusing a session for tab %s: %d sessions live", tab, len(self._live))
                return None
        if old is not None:
            self._finish(old, "replaced")
        try:
            plan = self._plan_for(tab) if self._plan_for is not None else None
        except SessionRefused as exc:
            log.warning("refusing a session for tab %s: %s", tab[:6], exc)
            return None
        if plan is None:
            plan = SessionPlan(self._make_engine, self._make_view, self.default_method)
        session = Session(tab=tab, client=client, make_engine=plan.make_engine,
                          make_view=plan.make_view, settings=self.settings,
                          method=plan.method, on_failed=self._failed)
        session.plan = plan
        with self._lock:
            self._live[tab] = session
            self._changed.notify_all()
        session.start()
        log.info("session %s started (%s)", tab, session.method)
        return session

    def _failed(self, session: Session) -> None:
        threading.Thread(target=self.end, args=(session.tab, "crashed"), daemon=True).start()

    def end(self, tab: str, reason: str) -> None:
        with self._lock:
            session = self._live.pop(tab, None)
            if session is not None:
                self._closing[tab] = session
            self._changed.notify_all()
        if session is not None:
            self._finish(session, reason)

    def _finish(self, session: Session, reason: str) -> None:
        session.close(reason)
        plan = getattr(session, "plan", None)
        if plan is not None and plan.on_end is not None:
            try:
                plan.on_end(session, reason)
            except Exception:
                log.exception("session %s: on_end failed", session.tab[:6])
        summary = session.status()
        summary.pop("state", None)
        with self._lock:
            self.ended.append(summary)
            self._closing.pop(session.tab, None)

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
            return summary
        return None

    def close_all(self) -> None:
        for s in self.live():
            self.end(s.tab, "server stopped")
