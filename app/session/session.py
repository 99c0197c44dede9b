"""One session per browser tab: its own simulation in its own control loop, and a publisher.

Ownership (one owner for simulation state): the session's *control loop*
(:class:`app.session.loop.ControlLoop`) is the only code that touches its engine (the trial:
MuJoCo, decision, field, controller). Everything else sends it
:data:`app.session.messages.ToLoop` messages through the session's
:class:`app.session.handle.LoopHandle` — the input websocket handler (device readings,
visibility), the researcher panel's callbacks (method, layout, reset) — and the loop drains
them at the start of each tick. Where the loop runs (its own process, or a thread of the
server) is the handle's business (:class:`app.session.settings.Isolation`).

Each tick (``physics_hz``, 1 kHz): drain the inbox, read the input lease
(:class:`app.session.input.InputLease`) at the tick's time, hand the engine the human command
``v_h = u · max_speed`` [m/s] and step it once. Every ``physics_hz / publish_hz`` ticks the loop
hands out an :class:`app.session.messages.LoopReport` (an :class:`app.session.engine.Snapshot`
and the lease); the session's :class:`app.session.publisher.Publisher` renders it into this
tab's viser scene and sends the state to the tab's input websocket (the latency echo, the
lease status, the rumble strength). A new input wakes the loop's clock
(:meth:`app.session.clock.FixedRateClock.poke`) and the loop echoes it on the tick that applies
it, so the page hears of it within milliseconds rather than at the next burst and publish;
while those echoes flow the publisher leaves its state message out.

A session ends when its viser client disconnects (tab closed, reloaded, network gone), or when
its loop crashes (the page is told, with ``{"type": "error", "fatal": true}``, then
``{"type": "ended", "reason": "crashed"}``): the loop and the threads stop and are joined, and
a summary stays in :attr:`app.session.registry.SessionRegistry.ended`. Other sessions are not
touched.
"""

from __future__ import annotations

import dataclasses
import logging
import queue
import threading
import time
from collections.abc import Callable
from typing import Any

from app.session.clock import TickStats
from app.session.engine import EngineFactory, Snapshot
from app.session.handle import LOOP_HANDLES, LoopHandle, LoopOutputs
from app.session.input import DeviceInput, InputMessage, Ping, Visibility
from app.session.messages import (EchoInputs, InputConnected, InputDisconnected, InputReading,
                                  LeaseEvent, LoopReport, PageVisibility, Restart, SwitchLayout,
                                  SwitchMethod, ToLoop, refuse)
from app.session.plan import InputSink, View, ViewFactory
from app.session.priority import BEST_EFFORT_NICE
from app.session.publisher import Publisher
from app.session.settings import ISOLATIONS, Isolation, SessionSettings
from app.session.shared import LoopState
from app.web.security import short

log = logging.getLogger("iagf.app.session.session")


class Session:
    """One tab's control loop (behind its :class:`app.session.handle.LoopHandle`) and its
    publisher thread."""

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
        isolation: Isolation | str | None = None,
        realtime: bool = True,
    ) -> None:
        self.tab = tab
        #: Full priority (True), or best-effort: its loop and publisher run at nice
        #: +BEST_EFFORT_NICE, so the realtime sessions keep their loops on a loaded machine.
        self.realtime = realtime
        isolation = isolation or settings.isolation
        if isolation not in ISOLATIONS:
            raise ValueError(f"isolation must be one of {ISOLATIONS}, got {isolation!r}")
        self.isolation = Isolation(isolation)
        self.client = client
        self.settings = settings
        self.created_at = time.time()
        self._make_engine = make_engine
        self._make_view = make_view
        self._on_failed = on_failed
        self._method = method
        #: the loop's inbox (the handle drains it, or forwards it to the loop's process)
        self._inbox: queue.SimpleQueue[ToLoop] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._state = LoopState(self._stop, label=short(tab))
        self._model: Any = None
        self._model_ready = threading.Event()
        self._sink: InputSink | None = None
        self._sink_lock = threading.Lock()
        self._input_gen = 0  # which input connection is current (guarded by _sink_lock)
        self._failed = False
        self._echo_on = False
        #: the page said its browser draws WebGL in software (input socket's auth message); the
        #: publisher then lights the view for it (View.use_software_lighting, where it has one)
        self.software_gl = False
        self.ended_at: float | None = None
        self.end_reason: str | None = None
        #: Researchers watching this session (app.watch.spectate); they hold no lease, no input
        #: connection and no viser client of this session, and never write to its inbox.
        self.spectators = 0
        name = tab[:6]
        outputs = LoopOutputs(ready=self._take_model, report=self._take_report,
                              echo=self._echo, crashed=self._fail)
        self.loop: LoopHandle = LOOP_HANDLES[self.isolation](make_engine, self._inbox, outputs,
                                                             name=name)
        view_of = None if make_view is None else (lambda: make_view(self.client, self))
        self.publisher = Publisher(make_view=view_of, next_snapshot=self._state.next_after,
                                   send=self._send, settings=settings,
                                   software_gl=lambda: self.software_gl,
                                   stopped=self._stop.is_set, name=name)

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        """Start the loop (at the priority :attr:`realtime` says) and the publisher."""
        nice = 0 if self.realtime else BEST_EFFORT_NICE
        self.loop.start(self._method, self.settings.loop_options(realtime=self.realtime),
                        nice=nice)
        self.publisher.start(nice=nice)

    @property
    def alive(self) -> bool:
        return self.ended_at is None

    @property
    def pid(self) -> int | None:
        """The loop process's id (process isolation), else None."""
        return self.loop.pid

    @property
    def view(self) -> View | None:
        """The tab's view once the publisher built it."""
        return self.publisher.view

    @property
    def publishes(self) -> int:
        return self.publisher.publishes

    def close(self, reason: str) -> None:
        """Stop the loop and the publisher, and join them (idempotent)."""
        if self.ended_at is not None:
            return
        self.end_reason = reason
        self._stop.set()
        self._state.wake()
        self.loop.stop()
        self.publisher.join(5.0)
        self.ended_at = time.time()
        self._send({"type": "ended", "reason": reason})
        log.info("session %s ended (%s) after %d ticks", short(self.tab), reason,
                 self.loop.tick_stats().ticks)

    # ------------------------------------------------------------------ handlers (any thread)
    def submit(self, msg: InputMessage, now: float, *, connection: int | None = None) -> bool:
        """Hand a validated input message received at server time ``now`` [perf_counter s] to
        the loop (a :class:`Ping` is answered here).

        ``connection``: the id :meth:`input_connected` gave the connection it came on; False
        (nothing sent) once a newer connection has replaced that one. The check and the send
        happen under the lock :meth:`input_connected` takes, so no message of a replaced
        connection reaches the loop after the new connection's :class:`InputConnected` (which
        resets the sequence numbers). Another object raises
        :class:`app.session.messages.UnknownMessage` and changes nothing."""
        match msg:
            case DeviceInput():
                loop_msg: ToLoop = InputReading(msg, now)
            case Visibility(hidden=hidden):
                loop_msg = PageVisibility(hidden, now)
            case Ping(seq=seq, t_client=t_client):
                self._send({"type": "pong", "seq": seq, "t": t_client})
                return True
            case _:
                raise refuse(msg, (DeviceInput, Visibility, Ping))
        with self._sink_lock:
            if connection is not None and connection != self._input_gen:
                return False
            self.loop.send(loop_msg)
        return True

    def set_echo(self, on: bool) -> None:
        """Tell the loop whether to echo applied inputs at once (the registry decides)."""
        if on != self._echo_on:
            self._echo_on = on
            self.loop.send(EchoInputs(on, time.perf_counter()))

    def input_connected(self, sink: InputSink) -> int:
        """A new input connection attached: it replaces any older one (whose messages are
        refused from now on) and starts its own sequence numbers. Returns its id."""
        with self._sink_lock:
            self._sink = sink
            self._input_gen += 1
            gen = self._input_gen
            self.loop.send(InputConnected(time.perf_counter()))
        if self._state.error is not None:  # it crashed before this page connected
            self._send({"type": "error", "fatal": True, "error": self._state.error})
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
        self.loop.send(InputDisconnected(time.perf_counter()))

    def request_method(self, method: str) -> None:
        """Switch NA / SA / IAGF-SA (restarts the free-play trial with the new method)."""
        self._method = method
        self.loop.send(SwitchMethod(method, time.perf_counter()))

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
        self.loop.send(SwitchLayout(layout, time.perf_counter()))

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
        layout becomes ``app.session.trial_engine.LAYOUT_3D``; back to 2-D the layout the
        session had). Refuses (:class:`iagf.errors.IAGFError`) a bad ``dims`` or engines
        without modes (study sessions: they stay planar)."""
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
        self.loop.send(SwitchLayout(engines, time.perf_counter()))

    @property
    def dims(self) -> int | None:
        """The free-play mode asked for last: 2 (planar) or 3; None: engines without modes."""
        return getattr(self, "_dims", None) or getattr(self._make_engine, "dims", None)

    def request_reset(self) -> None:
        self.loop.send(Restart(time.perf_counter()))

    @property
    def method(self) -> str:
        return self._method

    @property
    def input_accepted(self) -> int:
        return self._state.input_accepted

    def engine_model(self, timeout: float = 30.0) -> Any:
        """The engine's MuJoCo model (read-only; for drawing the static scene)."""
        self._model_ready.wait(timeout)
        return self._model

    # ------------------------------------------------------------------ reads (any thread)
    def snapshot(self) -> Snapshot | None:
        with self._state.lock:
            return self._state.snapshot

    def lease_events(self) -> list[LeaseEvent]:
        return self._state.lease_events()

    def tick_stats(self) -> TickStats:
        return self.loop.tick_stats()

    def _publish_hz(self) -> float:
        return self.publisher.rate_hz()

    def status_light(self) -> dict[str, Any]:
        """Loop timing and publish rate only (cheap; for the panel)."""
        st = self.tick_stats()
        return {"ticks": st.ticks, "missed": st.missed, "jitter_p50": st.jitter_p50,
                "jitter_p99": st.jitter_p99, "publish_hz": self._publish_hz()}

    def status(self) -> dict[str, Any]:
        """A JSON-able summary for the API (positions in [m], times in [s])."""
        state = self._state
        with state.lock:
            snap, lease, err, applied = state.snapshot, state.lease, state.error, state.applied_seq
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
            "lease_events": [dataclasses.asdict(e) for e in self.lease_events()][-8:],
        }
        if snap is not None:
            out["state"] = snap.to_json()
        describe = getattr(self.view, "describe", None)
        out["scene"] = describe() if describe is not None else None
        return out

    # ------------------------------------------------------------------ spectators (read-only)
    def spectator_joined(self) -> None:
        with self._state.lock:
            self.spectators += 1

    def spectator_left(self) -> None:
        with self._state.lock:
            self.spectators = max(0, self.spectators - 1)

    def wait_snapshot(self, serial: int, timeout: float) -> tuple[Snapshot | None, int]:
        """The latest snapshot and its serial once its serial differs from ``serial``, or after
        ``timeout`` [s], or once the session stops (read-only: for spectators, whose drawing
        runs on their own threads and never delays this session's publisher or loop)."""
        return self._state.wait_newer(serial, timeout)

    # ------------------------------------------------------------------ the loop's outputs
    def _take_model(self, model: Any) -> None:
        self._model = model
        self._model_ready.set()

    def _take_report(self, report: LoopReport) -> None:
        self._state.take(report)

    def _fail(self, error: str, detail: str | None = None) -> None:
        """The loop crashed: record it, tell the page, and let the registry end the session."""
        if self._failed:
            return
        self._failed = True
        log.error("session %s: control loop crashed: %s%s", short(self.tab), error,
                  "\n" + detail if detail else "")
        self._state.fail(f"control loop crashed: {error}")
        self._model_ready.set()
        self._send({"type": "error", "fatal": True, "error": f"simulation stopped: {error}"})
        if self._on_failed is not None:
            self._on_failed(self)

    def _echo(self, msg: dict[str, Any]) -> None:
        """The loop applied a new input: its state message goes to the page now."""
        self.publisher.echoed()
        self._send(msg)

    def _send(self, msg: dict[str, Any]) -> None:
        with self._sink_lock:
            sink = self._sink
        if sink is not None:
            sink(msg)
