"""One session per browser tab: its own simulation in its own control loop, and a publisher.

Ownership (GUIDE §4: one owner for simulation state): the session's *control loop*
(:class:`app.session.loop.ControlLoop`) is the only code that touches its engine (the trial: MuJoCo,
decision, field, controller). Everything else enqueues — the input websocket handler (device
readings, visibility), the researcher panel's callbacks (method, reset) — and the loop drains
the queue at the start of each tick.

Where the loop runs (``SessionSettings.isolation``):

* ``"process"`` (default): in its own process (``multiprocessing`` forkserver, one per session),
  with its own interpreter lock. Commands go in over a pipe (a forwarder thread sends them, so
  an event loop never blocks), snapshots come out at the publish rate (a receiver thread takes
  them). A server process shares one interpreter lock between every loop, every publisher,
  viser's encoder and the websocket proxy; measured with 4 clients, that left each 1 kHz loop
  at a fraction of real time (``benchmarks/serve.py``). In its own process a loop keeps pace,
  and a crash — even a hard one, a segfault or a kill — ends only its own session.
* ``"thread"``: a thread of the server process (for factories that cannot be pickled).

Each tick (1 kHz): drain the queue, read the input lease (:class:`app.session.input.InputLease`) at the
tick's time, hand the engine the human command ``v_h = u · max_speed`` [m/s] and step it once.
Every ``physics_hz / publish_hz`` ticks the loop hands out an :class:`app.session.loop.LoopReport`
(an :class:`app.session.engine.Snapshot` and the lease); the session's *publisher thread* renders it
into this tab's viser scene inside ``client.atomic()`` + ``client.flush()`` and sends the state
to the tab's input websocket (the latency echo, the lease status, the rumble strength). A new
input wakes the loop's clock (:meth:`app.session.loop.FixedRateClock.poke`) and the loop echoes it on the
tick that applies it, so the page hears of it in a few milliseconds rather than at the next
burst and publish; while those echoes flow the publisher leaves its state message out.

A session ends when its viser client disconnects (tab closed, reloaded, network gone), or when
its loop crashes (the page is told, with ``{"type": "error", "fatal": true}``, then
``{"type": "ended", "reason": "crashed"}``): the loop and the threads stop and are joined, and
a summary stays in :attr:`SessionRegistry.ended`. Other sessions are not touched.
"""

from __future__ import annotations

import logging
import math
import os
import pickle
import queue
import secrets
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from app.session.engine import Engine, EngineFactory, Snapshot
from app.session.input import LEASE_S, DeviceInput, InputMessage, LeasedCommand, Ping, Visibility
from app.session.loop import ControlLoop, LeaseEvent, LoopReport, TickStats, run_loop_process
from app.session.priority import BEST_EFFORT_NICE, lower_thread_priority, name_os_thread
from app.web.security import short
from iagf.config import IAGFConfig

log = logging.getLogger("iagf.app.session.session")


ISOLATIONS = ("process", "thread")
#: The interpreter's switch interval while a session's loop runs in a thread of the server [s],
#: and otherwise (Python's default) [s]; see SessionRegistry._set_switch_interval.
THREAD_LOOP_SWITCH_S = 5e-4
DEFAULT_SWITCH_S = 5e-3
#: Scene updates per second of a best-effort session (half the default 40: its share of the
#: server's CPU halves with it; see app.session.priority).
BEST_EFFORT_PUBLISH_HZ = 20.0


@dataclass(frozen=True)
class SessionSettings:
    """Rates and limits of a session (keyword-only options, SI units)."""

    physics_hz: float = 1000.0  # MuJoCo step and Eq. 1 impedance [Hz]
    publish_hz: float = 40.0  # scene updates to the browser [Hz] (GUIDE: 30–60 Hz)
    plot_every: int = 4  # update the panel's plots every n-th publish (10 Hz at 40 Hz)
    #: ... and every n-th publish for a page that draws WebGL in software (2 Hz at 40 Hz): each
    #: redraw of the three plots is a long task there (benchmarks.frame_gaps)
    plot_every_software: int = 20
    lease_s: float = LEASE_S  # input lease [s]
    max_speed: float = IAGFConfig().max_speed  # deflection 1 -> this speed [m/s]
    #: Where the control loop runs: "process" (its own process and interpreter lock, so no
    #: other session, publisher or the proxy can delay its ticks) or "thread" (in the server).
    isolation: str = "process"
    #: Sessions whose loops run at full priority; later ones (while that many are live) run
    #: best-effort at a lower priority (see :mod:`app.session.priority`). None: 2 per CPU core, what
    #: this product's 2-core VMs hold in real time with their scenes (benchmarks/serve.py).
    realtime_sessions: int | None = None
    #: While at most this many sessions are live, each loop echoes every applied input to its
    #: page at once (4 tabs on 2 cores: input→state p50 21–24 → 6–9 ms, p95 36–50 → 15–31 ms,
    #: scene rate unchanged at 39–40 updates/s). Past the realtime sessions the machine is
    #: saturated and the extra messages cost scene rate (6 tabs on 2 cores: 30.5 → 26.7
    #: updates/s), so the state rides with the scene at the publish rate. None: as many as
    #: realtime sessions (:attr:`realtime_capacity`).
    echo_sessions: int | None = None

    def __post_init__(self) -> None:
        for name in ("realtime_sessions", "echo_sessions"):
            n = getattr(self, name)
            if n is not None and (isinstance(n, bool) or not isinstance(n, int) or n < 0):
                raise ValueError(f"SessionSettings.{name} must be an integer >= 0 or None, "
                                 f"got {n!r}")
        if self.isolation not in ISOLATIONS:
            raise ValueError(f"SessionSettings.isolation must be one of {ISOLATIONS}, "
                             f"got {self.isolation!r}")
        for name in ("physics_hz", "publish_hz", "lease_s", "max_speed"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"SessionSettings.{name} must be a positive number, got {v!r}")
        if self.publish_hz > self.physics_hz:
            raise ValueError("SessionSettings.publish_hz must not exceed physics_hz")

    @property
    def realtime_capacity(self) -> int:
        """How many sessions run at full priority at once."""
        if self.realtime_sessions is not None:
            return self.realtime_sessions
        return 2 * (os.cpu_count() or 1)

    @property
    def echo_capacity(self) -> int:
        """Up to how many live sessions the loops echo inputs at once."""
        if self.echo_sessions is not None:
            return self.echo_sessions
        return self.realtime_capacity

    def loop_options(self) -> dict[str, float]:
        """The :class:`app.session.loop.ControlLoop` options these settings give."""
        return {"physics_hz": self.physics_hz, "publish_hz": self.publish_hz,
                "lease_s": self.lease_s, "max_speed": self.max_speed}


class View(Protocol):
    """What renders a session into its tab (``app.view.scene.SessionView``)."""

    def build(self) -> None: ...
    def update(self, snap: Snapshot, *, plots: bool) -> None: ...
    def close(self) -> None: ...


ViewFactory = Callable[[Any, "Session"], View]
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


@dataclass
class _Shared:
    """State written by the loop thread, read by others (guarded by ``Session._lock``)."""

    snapshot: Snapshot | None = None
    snapshot_serial: int = 0
    applied_seq: int = -1
    applied_t_client: float = 0.0
    lease: LeasedCommand | None = None
    lease_events: deque[LeaseEvent] = field(default_factory=lambda: deque(maxlen=64))
    last_event_at: float = -math.inf  # observed_at of the newest lease event taken [s]
    error: str | None = None
    ticks: int = 0
    missed: int = 0
    dropped: int = 0
    input_accepted: int = 0
    stats: TickStats | None = None  # the loop process's latest percentiles


class Session:
    """One tab's control loop (its own process, or a thread) and its publisher thread."""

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
        isolation: str | None = None,
        realtime: bool = True,
    ) -> None:
        self.tab = tab
        #: Full priority (True), or best-effort: its loop and publisher run at nice
        #: +BEST_EFFORT_NICE, so the realtime sessions keep their loops on a loaded machine.
        self.realtime = realtime
        self.isolation = isolation or settings.isolation
        if self.isolation not in ISOLATIONS:
            raise ValueError(f"isolation must be one of {ISOLATIONS}, got {self.isolation!r}")
        self.client = client
        self.settings = settings
        #: the publisher skips its state message when the loop echoed an input this recently [s]
        self._echo_fresh_s = 1.0 / settings.publish_hz
        self.created_at = time.time()
        self._make_engine = make_engine
        self._make_view = make_view
        self._on_failed = on_failed
        self._method = method
        self._inbox: queue.SimpleQueue[tuple[str, Any, float]] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._shared = _Shared()
        self._new_snapshot = threading.Condition(self._lock)
        self._stop = threading.Event()
        self._model: Any = None
        self._model_ready = threading.Event()
        self._core: ControlLoop | None = None  # thread isolation only
        self._process: Any = None  # process isolation only
        self._conn: Any = None
        self._sink: InputSink | None = None
        self._sink_lock = threading.Lock()
        self._input_gen = 0  # which input connection is current (guarded by _sink_lock)
        self._started = False
        self._failed = False
        self.publishes = 0
        self.publish_times: deque[float] = deque(maxlen=400)
        self.view: View | None = None
        #: the page said its browser draws WebGL in software (input socket's auth message); the
        #: publisher then lights the view for it (View.use_software_lighting, where it has one)
        self.software_gl = False
        self.ended_at: float | None = None
        self.end_reason: str | None = None
        name = tab[:6]
        if self.isolation == "process":
            self._loop_threads = [
                threading.Thread(target=self._run_receiver, name=f"recv-{name}", daemon=True),
                threading.Thread(target=self._run_forwarder, name=f"fwd-{name}", daemon=True)]
        else:
            self._loop_threads = [
                threading.Thread(target=self._run_loop_thread, name=f"loop-{name}", daemon=True)]
        self._pub_thread = threading.Thread(target=self._run_publisher, name=f"pub-{name}",
                                            daemon=True)

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        if self.isolation == "process":
            ctx = _mp_context()
            self._conn, child = ctx.Pipe(duplex=True)
            self._process = ctx.Process(
                target=run_loop_process, name=f"iagf-loop-{self.tab[:6]}", daemon=True,
                args=(child, self._make_engine, self._method, self._loop_options()),
                kwargs={"nice": 0 if self.realtime else BEST_EFFORT_NICE})
            self._process.start()
            self._pid = self._process.pid
            child.close()
        for t in self._loop_threads:
            t.start()
        self._pub_thread.start()
        self._started = True

    def _loop_options(self) -> dict[str, float]:
        """The loop's options: a best-effort session publishes at most BEST_EFFORT_PUBLISH_HZ."""
        options = self.settings.loop_options()
        if not self.realtime:
            options["publish_hz"] = min(options["publish_hz"], BEST_EFFORT_PUBLISH_HZ)
        return options

    @property
    def alive(self) -> bool:
        return self.ended_at is None

    @property
    def pid(self) -> int | None:
        """The loop process's id (process isolation), else None."""
        return getattr(self, "_pid", None)

    def close(self, reason: str) -> None:
        """Stop the loop (process or thread) and the publisher, and join them (idempotent)."""
        if self.ended_at is not None:
            return
        self.end_reason = reason
        self._stop.set()
        self._inbox.put(("stop", None, time.perf_counter()))
        with self._lock:
            self._new_snapshot.notify_all()
        if self._process is not None and self._process.pid is not None:
            self._process.join(timeout=3.0)
            if self._process.is_alive():
                log.warning("session %s: loop process did not stop; killing it", short(self.tab))
                self._process.kill()
                self._process.join(timeout=3.0)
        for t in (*self._loop_threads, self._pub_thread):
            if t.ident is not None and t.is_alive() and t is not threading.current_thread():
                t.join(timeout=5.0)
        if self._conn is not None:
            self._conn.close()
        if self._process is not None and self._process.pid is not None and not self._process.is_alive():
            self._process.close()  # its sentinel pipe: otherwise one open file per ended session
        self.ended_at = time.time()
        self._send({"type": "ended", "reason": reason})
        log.info("session %s ended (%s) after %d ticks", short(self.tab), reason,
                 self._shared.ticks)

    # ------------------------------------------------------------------ handlers (any thread)
    def submit(self, msg: InputMessage, now: float, *, connection: int | None = None) -> bool:
        """Enqueue a validated input message received at server time ``now`` [perf_counter s].

        ``connection``: the id :meth:`input_connected` gave the connection it came on; False
        (nothing enqueued) once a newer connection has replaced that one. The check and the
        enqueue happen under the lock :meth:`input_connected` takes, so no message of a
        replaced connection reaches the loop after the new connection's ``connect`` (which
        resets the sequence numbers)."""
        if isinstance(msg, DeviceInput):
            with self._sink_lock:
                if connection is not None and connection != self._input_gen:
                    return False
                self._inbox.put(("input", msg, now))
            core = self._core
            if core is not None:  # a loop in a thread: apply it now, not at the next burst
                core.clock.poke()
        elif isinstance(msg, Visibility):
            with self._sink_lock:
                if connection is not None and connection != self._input_gen:
                    return False
                self._inbox.put(("visibility", msg.hidden, now))
        elif isinstance(msg, Ping):
            self._send({"type": "pong", "seq": msg.seq, "t": msg.t_client})
        return True

    def set_echo(self, on: bool) -> None:
        """Tell the loop whether to echo applied inputs at once (the registry decides)."""
        if on != self._echo_on:
            self._echo_on = on
            self._inbox.put(("echo", on, time.perf_counter()))

    _echo_on = False

    def input_connected(self, sink: InputSink) -> int:
        """A new input connection attached: it replaces any older one (whose messages are
        refused from now on) and starts its own sequence numbers. Returns its id."""
        with self._sink_lock:
            self._sink = sink
            self._input_gen += 1
            gen = self._input_gen
            self._inbox.put(("connect", None, time.perf_counter()))
        if self._shared.error is not None:  # it crashed before this page connected
            self._send({"type": "error", "fatal": True, "error": self._shared.error})
        return gen

    def input_current(self, connection: int) -> bool:
        """Whether ``connection`` is still this session's input connection."""
        with self._sink_lock:
            return connection == self._input_gen

    def input_disconnected(self, sink: InputSink) -> None:
        with self._sink_lock:
            if self._sink is not sink:
                return  # a newer connection already replaced it
            self._sink = None
        self._inbox.put(("disconnect", None, time.perf_counter()))

    def request_method(self, method: str) -> None:
        """Switch NA / SA / IAGF-SA (restarts the free-play trial with the new method)."""
        self._method = method
        self._inbox.put(("method", method, time.perf_counter()))

    def request_layout(self, layout: str) -> None:
        """Switch the free-play desk layout (restarts the trial); refuses an unknown name or an
        engine factory without layouts (study sessions) with :class:`iagf.errors.IAGFError`."""
        from iagf.errors import IAGFError
        from iagf.sim.scene import get_layout

        get_layout(layout)
        if not hasattr(self._make_engine, "with_layout"):
            raise IAGFError("this session's desk layout is fixed (study mode)")
        engines = self._engines().with_layout(layout)  # IAGFError: not a layout of this mode
        self._free_play = engines
        self._layout = layout
        self._inbox.put(("layout", layout, time.perf_counter()))

    def _engines(self) -> Any:
        """The free-play engine factory as the session's requests have left it (the loop's
        follows the same requests)."""
        return getattr(self, "_free_play", None) or self._make_engine

    @property
    def layout(self) -> str | None:
        """The free-play layout asked for last (None: the engine factory's own)."""
        return getattr(self, "_layout", None) or getattr(self._make_engine, "layout", None)

    def request_dims(self, dims: int) -> None:
        """Switch free play between the planar protocol (2) and the 3-D field mode (3): a new
        trial, the method kept, the layout kept where it supports the mode (to 3-D a planar-only
        layout becomes ``app.session.trial_engine.LAYOUT_3D``; back to 2-D the layout the session had).
        Refuses (:class:`iagf.errors.IAGFError`) a bad ``dims`` or engines without modes
        (study sessions: they stay planar)."""
        from app.session.trial_engine import check_dims
        from iagf.errors import IAGFError

        dims = check_dims(dims)
        if not hasattr(self._make_engine, "with_dims"):
            raise IAGFError("this session's mode is fixed (study mode is planar)")
        if dims == self.dims:
            return
        engines = self._engines().with_dims(dims)
        self._free_play = engines
        self._layout = engines.layout
        self._dims = dims
        self._inbox.put(("layout", engines, time.perf_counter()))

    @property
    def dims(self) -> int | None:
        """The free-play mode asked for last: 2 (planar) or 3; None: engines without modes."""
        return getattr(self, "_dims", None) or getattr(self._make_engine, "dims", None)

    def request_reset(self) -> None:
        self._inbox.put(("reset", None, time.perf_counter()))

    @property
    def method(self) -> str:
        return self._method

    @property
    def input_accepted(self) -> int:
        return self._shared.input_accepted

    def engine_model(self, timeout: float = 30.0) -> Any:
        """The engine's MuJoCo model (read-only; for drawing the static scene)."""
        self._model_ready.wait(timeout)
        return self._model

    # ------------------------------------------------------------------ reads (any thread)
    def snapshot(self) -> Snapshot | None:
        with self._lock:
            return self._shared.snapshot

    def lease_events(self) -> list[LeaseEvent]:
        with self._lock:
            return list(self._shared.lease_events)

    def tick_stats(self) -> TickStats:
        core = self._core
        if core is not None:
            return core.clock.stats()
        with self._lock:
            st = self._shared.stats
            ticks, missed, dropped = self._shared.ticks, self._shared.missed, self._shared.dropped
        if st is None:
            return TickStats(ticks, missed, dropped, 0.0, 0.0, 0.0)
        return TickStats(ticks, missed, dropped, st.jitter_p50, st.jitter_p99, st.jitter_max)

    def _publish_hz(self) -> float:
        pub = list(self.publish_times)
        return (len(pub) - 1) / (pub[-1] - pub[0]) if len(pub) > 2 and pub[-1] > pub[0] else 0.0

    def status_light(self) -> dict[str, Any]:
        """Loop timing and publish rate only (cheap; for the panel)."""
        st = self.tick_stats()
        return {"ticks": st.ticks, "missed": st.missed, "jitter_p50": st.jitter_p50,
                "jitter_p99": st.jitter_p99, "publish_hz": self._publish_hz()}

    def status(self) -> dict[str, Any]:
        """A JSON-able summary for the API (positions in [m], times in [s])."""
        with self._lock:
            snap = self._shared.snapshot
            lease = self._shared.lease
            err = self._shared.error
            applied = self._shared.applied_seq
        st = self.tick_stats()
        out: dict[str, Any] = {
            "id": self.tab,
            "alive": self.alive,
            "method": self._method,
            "isolation": self.isolation,
            "priority": "realtime" if self.realtime else "best-effort",
            "layout": self.layout,
            "dims": self.dims,
            "created_at": self.created_at,
            "ended_at": self.ended_at,
            "end_reason": self.end_reason,
            "error": err,
            "ticks": st.ticks,
            "missed_ticks": st.missed,
            "dropped_ticks": st.dropped,
            "tick_jitter_p50_s": st.jitter_p50,
            "tick_jitter_p99_s": st.jitter_p99,
            "tick_jitter_max_s": st.jitter_max,
            "publishes": self.publishes,
            "publish_hz": self._publish_hz(),
            "input_accepted": self.input_accepted,
            "spectators": self.spectators,
            "applied_seq": applied,
            "lease": None if lease is None else {
                "live": lease.live, "reason": lease.reason, "u": list(lease.u),
                "grasp": lease.grasp, "seq": lease.seq},
            "lease_events": [dict(e.__dict__) for e in self.lease_events()][-8:],
        }
        if snap is not None:
            out["state"] = snap.to_json()
        view = self.view
        describe = getattr(view, "describe", None)
        out["scene"] = describe() if describe is not None else None
        return out

    # ------------------------------------------------------------------ spectators (read-only)
    #: Researchers watching this session (app.watch.spectate); they hold no lease, no input
    #: connection and no viser client of this session, and never write to its inbox.
    spectators = 0

    def spectator_joined(self) -> None:
        with self._lock:
            self.spectators += 1

    def spectator_left(self) -> None:
        with self._lock:
            self.spectators = max(0, self.spectators - 1)

    def wait_snapshot(self, serial: int, timeout: float) -> tuple[Snapshot | None, int]:
        """The latest snapshot and its serial once its serial differs from ``serial``, or after
        ``timeout`` [s], or once the session stops (read-only: for spectators, whose drawing
        runs on their own threads and never delays this session's publisher or loop)."""
        with self._lock:
            if (self._shared.snapshot_serial == serial and not self._stop.is_set()
                    and self._shared.error is None):
                self._new_snapshot.wait(timeout)
            return self._shared.snapshot, self._shared.snapshot_serial

    # ------------------------------------------------------------------ the loop's output
    def _take_report(self, report: LoopReport) -> None:
        with self._lock:
            sh = self._shared
            sh.snapshot = report.snapshot
            sh.snapshot_serial += 1
            sh.lease = report.lease
            sh.applied_seq = report.lease.seq
            sh.applied_t_client = report.lease.t_client
            sh.ticks, sh.missed, sh.dropped = report.ticks, report.missed, report.dropped
            sh.input_accepted = report.input_accepted
            # the report repeats the loop's last few lapses (newest last, observed_at rising):
            # take only those newer than the newest taken, not a search of the deque per event
            for ev in report.lease_events:
                if ev.observed_at > sh.last_event_at:
                    sh.last_event_at = ev.observed_at
                    sh.lease_events.append(ev)
                    log.info("session %s: input lease lapsed (%s)", short(self.tab), ev.reason)
            self._new_snapshot.notify_all()

    def _fail(self, error: str, detail: str | None = None) -> None:
        """The loop crashed: record it, tell the page, and let the registry end the session."""
        if self._failed:
            return
        self._failed = True
        log.error("session %s: control loop crashed: %s%s", short(self.tab), error,
                  "\n" + detail if detail else "")
        with self._lock:
            self._shared.error = f"control loop crashed: {error}"
            self._new_snapshot.notify_all()
        self._model_ready.set()
        self._send({"type": "error", "fatal": True, "error": f"simulation stopped: {error}"})
        if self._on_failed is not None:
            self._on_failed(self)

    # ------------------------------------------------------------------ thread isolation
    def _drain_inbox(self) -> list[tuple[str, Any, float]]:
        msgs = []
        while True:
            try:
                msgs.append(self._inbox.get_nowait())
            except queue.Empty:
                return msgs

    def _run_loop_thread(self) -> None:
        name_os_thread()
        if not self.realtime:
            lower_thread_priority(BEST_EFFORT_NICE)
        try:
            core = ControlLoop(self._make_engine, self._method, **self._loop_options())
            self._core = core
            self._model = core.engine.model
            self._model_ready.set()
            core.run(inbox=self._drain_inbox, publish=self._take_report, stopped=self._stop.is_set,
                     echo=self._echo)
        except Exception as exc:  # a crash ends this session only, and tells its page
            import traceback

            self._fail(repr(exc), traceback.format_exc())

    # ------------------------------------------------------------------ process isolation
    def _run_forwarder(self) -> None:
        """Hand queued messages to the loop process (never blocks an event loop)."""
        name_os_thread()
        while True:
            msg = self._inbox.get()
            try:
                self._conn.send(msg)
            except (OSError, ValueError):
                return  # the process is gone; the receiver reports it
            if msg[0] == "stop":
                return

    def _run_receiver(self) -> None:
        """Read the loop process's reports until it ends; a death without ``stop`` is a crash."""
        name_os_thread()
        conn = self._conn
        try:
            while True:
                kind, *rest = conn.recv()
                if kind == "report":
                    self._take_report(rest[0])
                elif kind == "echo":
                    self._echo(rest[0])
                elif kind == "stats":
                    with self._lock:
                        self._shared.stats = rest[0]
                elif kind == "ready":
                    self._model = rest[0]
                    self._model_ready.set()
                elif kind == "error":
                    self._fail(rest[0], rest[1] if len(rest) > 1 else None)
                    return
        except (EOFError, OSError):
            pass
        if not self._stop.is_set():
            try:
                self._process.join(timeout=1.0)
                code = self._process.exitcode
            except ValueError:  # closed by a concurrent stop: the session ended anyway
                return
            self._fail(f"the simulation process exited (code {code})")

    def _echo(self, msg: dict[str, Any]) -> None:
        """The loop applied a new input: its state message goes to the page now."""
        self._echoed_at = time.perf_counter()
        self._send(msg)

    # ------------------------------------------------------------------ publisher thread
    _echoed_at = -math.inf  # when the loop last echoed an applied input [perf_counter s]

    def _send(self, msg: dict[str, Any]) -> None:
        with self._sink_lock:
            sink = self._sink
        if sink is not None:
            sink(msg)

    def _run_publisher(self) -> None:
        view: View | None = None
        name_os_thread()
        if not self.realtime:
            lower_thread_priority(BEST_EFFORT_NICE)
        try:
            if self._make_view is not None:
                view = self._make_view(self.client, self)
                view.build()
                self.view = view
            serial = 0
            lit = False  # software lighting applied to the view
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
                # the state message at the publish rate, unless the loop's echoes of applied
                # inputs (60 per second while the page sends) already keep the page current;
                # before the scene update, which it does not depend on
                if time.perf_counter() - self._echoed_at > self._echo_fresh_s:
                    self._send(snap.input_feedback(t_echo=t_echo))
                if view is not None and self.software_gl and not lit:
                    hook = getattr(view, "use_software_lighting", None)
                    lit = hook is None or bool(hook())
                if view is not None:
                    every = self.settings.plot_every_software if lit else self.settings.plot_every
                    view.update(snap, plots=self.publishes % every == 0)
                self.publishes += 1
                self.publish_times.append(time.perf_counter())
        except Exception:
            log.exception("session %s: publisher crashed", short(self.tab))
        finally:
            if view is not None:
                try:
                    view.close()
                except Exception:
                    log.exception("session %s: view close failed", short(self.tab))


#: Modules the loop processes' fork server imports once, so each session starts in ~0.1 s
#: (app.session.loop_warm: the compiled kernels and the ACT network, ~1 s to load per process).
LOOP_PRELOAD = ("app.session.loop", "app.session.trial_engine", "app.session.loop_warm")
_MP_LOCK = threading.Lock()
_MP_CTX: Any = None


def _mp_context() -> Any:
    """The ``forkserver`` multiprocessing context (a fork of this threaded server is unsafe)."""
    global _MP_CTX
    with _MP_LOCK:
        if _MP_CTX is None:
            import multiprocessing

            ctx = multiprocessing.get_context("forkserver")
            ctx.set_forkserver_preload(list(LOOP_PRELOAD))
            _MP_CTX = ctx
        return _MP_CTX


def prewarm_loop_processes() -> None:
    """Start the loop processes' fork server now (it imports MuJoCo, pinocchio and the
    pipeline once, a few seconds), so the first session does not wait for it."""
    _mp_context()
    from multiprocessing import forkserver

    forkserver.ensure_running()


def isolation_for(make_engine: EngineFactory, wanted: str) -> str:
    """``wanted``, except "thread" for a factory that cannot cross into a process (a closure
    over live objects, e.g. a study trial's engine that records into the server's store)."""
    if wanted != "process":
        return wanted
    try:
        pickle.dumps(make_engine)
    except Exception:
        return "thread"
    return "process"


def new_tab_id() -> str:
    """A random tab id (what the page makes itself; used when it sent none)."""
    return secrets.token_urlsafe(16)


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
        self._ops: dict[str, deque[tuple[Any, ...]]] = {}  # per-tab lifecycle queues
        self._waiters: dict[str, list[tuple[Any, Any]]] = {}  # tab -> [(event loop, future)]
        self._n_waiters = 0

    # ------------------------------------------------------------------ lifecycle (ordered)
    def claim(self, tab: str, client: Any) -> None:
        """A viser client of ``tab`` connected: start its session (returns at once)."""
        self._post(tab, ("start", client))

    def release(self, tab: str, client: Any) -> None:
        """That client disconnected: end the session it started (returns at once)."""
        self._post(tab, ("end", client, None, "disconnected"))

    def _post(self, tab: str, op: tuple[Any, ...]) -> None:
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
                if op[0] == "start":
                    self.start(tab, op[1])
                else:
                    _, client, session, reason = op
                    self.end(tab, reason, client=client, session=session)
            except Exception:
                log.exception("session %s: lifecycle step %s failed", short(tab), op[0])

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
            realtime = (sum(s.realtime for s in self._live.values())
                        < self.settings.realtime_capacity)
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
        self._post(session.tab, ("end", None, session, "crashed"))

    def _set_switch_interval(self) -> None:
        """The interpreter's thread switch interval (call with the lock held): short while a
        loop runs in a thread of this process, which needs the interpreter lock back within a
        tick; otherwise the default 5 ms — with 0.5 ms, the ~3 threads per session and the
        event loop hand the lock back and forth so often that the event loop's cost rose by
        a third with eight tabs (benchmarks/load.py)."""
        threaded = any(s.isolation == "thread" for s in self._live.values())
        sys.setswitchinterval(THREAD_LOOP_SWITCH_S if threaded else DEFAULT_SWITCH_S)

    def _set_echo(self) -> None:
        """Input echoes on in every live session while few are live (call with the lock held;
        see SessionSettings.echo_sessions)."""
        on = len(self._live) <= self.settings.echo_capacity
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
