"""A session's control loop: the per-tick work of one session, wherever it runs.

:class:`ControlLoop` is what one session runs every tick (inbox, input lease, engine step,
snapshot at the publish rate). It runs in a thread of the server or in its own process
(:mod:`app.session.handle`, :func:`app.session.loop_process.run_loop_process`); the same code
either way. Its inbox holds :data:`app.session.messages.ToLoop` messages, applied with ``match``.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from app.session.clock import FixedRateClock
from app.session.engine import Engine, EngineFactory
from app.session.input import InputLease
from app.session.messages import (TO_LOOP, EchoInputs, InputConnected, InputDisconnected,
                                  InputReading, LeaseEvent, LoopReport, PageVisibility, Restart,
                                  StopLoop, SwitchLayout, SwitchMethod, ToLoop, refuse)
from app.session.netstats import NetStats

#: ``inbox()``: the messages that arrived since the last call, oldest first.
Inbox = Callable[[], Iterable[ToLoop]]


class ControlLoop:
    """One session's per-tick work: drain the inbox, read the input lease, step the engine.

    Each tick (``1/physics_hz`` s, paced by :class:`app.session.clock.FixedRateClock`): apply
    the queued :data:`app.session.messages.ToLoop` messages (:meth:`handle`), read the lease at
    the tick's time, hand the engine ``v_h = u · max_speed`` [m/s] and step it once; every
    ``physics_hz / publish_hz`` ticks hand a :class:`app.session.messages.LoopReport` to
    ``publish``. It owns the engine: nothing else touches it.

    :attr:`net` (:class:`app.session.netstats.NetStats`) sees every accepted input's receipt
    time and every live → not-live transition of the lease (and back) at the tick that executes
    it; an engine with an ``attach_network(net)`` method (a study trial) is handed it when
    built, and one with ``attach_input(lease)`` the :class:`app.session.input.InputLease` (it
    restricts the lease to its device and reads which device drove each tick).
    """

    def __init__(self, make_engine: EngineFactory, method: str, *, physics_hz: float,
                 publish_hz: float, lease_s: float, max_speed: float) -> None:
        self._make_engine = make_engine
        self.method = method
        self.net = NetStats()
        self.lease = InputLease(lease_s=lease_s)
        self.engine: Engine = self._attached(make_engine(method))
        self.max_speed = max_speed
        self.clock = FixedRateClock(1.0 / physics_hz)
        self.period_ticks = max(1, round(physics_hz / publish_hz))
        #: echo applied inputs at once (:class:`app.session.messages.EchoInputs`)
        self.echo_inputs = False
        self.input_accepted = 0
        self.lease_events: deque[LeaseEvent] = deque(maxlen=16)
        self._last_input_at: float | None = None
        self._was_live = False

    def _attached(self, engine: Engine) -> Engine:
        hook = getattr(engine, "attach_network", None)
        if hook is not None:
            hook(self.net)
        # A study trial restricts the lease to its block's device (attach_input); any other
        # engine lets every device drive.
        hook = getattr(engine, "attach_input", None)
        if hook is not None:
            hook(self.lease)
        else:
            self.lease.restrict(None)
        return engine

    def handle(self, msg: ToLoop) -> None:
        """Apply one message (``t``: when it arrived [perf_counter s]). Raises
        :class:`app.session.messages.UnknownMessage` for anything else, before any change;
        a :class:`StopLoop` is :meth:`run`'s to act on and changes nothing here."""
        match msg:
            case InputReading(reading=reading, t=t):
                if self.lease.grant(reading, t):
                    self._last_input_at = t
                    self.input_accepted += 1
                    self.net.arrival(t, reading.t_client, getattr(reading, "rtt_ms", None))
            case PageVisibility(hidden=hidden, t=t):
                self.lease.set_hidden(hidden, t)
            case InputConnected():
                self.lease.connect()
            case InputDisconnected(t=t):
                self.lease.disconnect(t)
            case EchoInputs(on=on):
                self.echo_inputs = bool(on)
            case SwitchMethod(method=method):
                self.method = method
                self.engine = self._attached(self._make_engine(method))
            case SwitchLayout(layout=layout):
                relayout = getattr(self._make_engine, "with_layout", None)
                if relayout is None:
                    raise ValueError("this session's engines have no layouts to switch")
                self._make_engine = relayout(layout)
                self.engine = self._attached(self._make_engine(self.method))
            case Restart():
                self.engine = self._attached(self._make_engine(self.method))
            case StopLoop():
                pass
            case _:
                raise refuse(msg, TO_LOOP)

    def run(self, *, inbox: Inbox, publish: Callable[[LoopReport], None],
            stopped: Callable[[], bool],
            echo: Callable[[dict[str, Any]], None] | None = None) -> None:
        """Tick until ``stopped()`` or a :class:`StopLoop` message; exceptions propagate.

        The clock's deadlines are anchored after the first tick of each engine (the loop's
        first, and the first after a method change or a restart): building an engine and its
        first tick (cold caches, the policies' first call) are set-up, not lateness.

        ``echo``: while :attr:`echo_inputs`, called with the input websocket's state message
        (:meth:`app.session.engine.Snapshot.input_feedback`) right after the first tick that
        applies a new live input, so the page hears that its input was applied (and the rumble
        its resistance) without waiting for the next publish (up to 1/publish_hz later).
        """
        fresh = True
        echoed = -1
        # A study trial pauses while the lease is not live (hidden tab, lost input socket): it
        # is told the lease at every tick that is not live and at the first live one after
        # (``lease_changed(cmd, now)``, before its tick), and itself decides the pause.
        lease_hook = getattr(self.engine, "lease_changed", None)
        while not stopped():
            if not fresh:
                self.clock.wait()
            now = time.perf_counter()
            renewed = False
            for msg in inbox():
                match msg:
                    case StopLoop():
                        return
                    case SwitchMethod() | SwitchLayout() | Restart():
                        self.handle(msg)
                        renewed = True
                    case _:
                        self.handle(msg)
            cmd = self.lease.command(now)
            if renewed:
                lease_hook = getattr(self.engine, "lease_changed", None)
            if lease_hook is not None and not (cmd.live and self._was_live):
                lease_hook(cmd, now)
            self.engine.command(np.asarray(cmd.u, dtype=float) * self.max_speed, cmd.grasp)
            self.engine.tick()
            if fresh or renewed:
                self.clock.start(ticked=fresh)
                fresh = False
            if self._was_live and not cmd.live:
                self.lease_events.append(
                    LeaseEvent(cmd.reason, self._last_input_at, cmd.expired_at, now, cmd.seq))
                self.net.lapse(now, cmd.reason)
            elif cmd.live and not self._was_live:
                self.net.resume(now)
            self._was_live = cmd.live
            publishing = self.clock.ticks % self.period_ticks == 0
            snap = self.engine.observe(method=self.method, lease=cmd) if publishing else None
            if echo is not None and self.echo_inputs and cmd.live and cmd.seq != echoed:
                echoed = cmd.seq
                if snap is None:
                    snap = self.engine.observe(method=self.method, lease=cmd)
                echo(snap.input_feedback(t_echo=cmd.t_client))
            if publishing:
                c = self.clock
                publish(LoopReport(snap, cmd, c.ticks, c.missed, c.dropped, self.input_accepted,
                                   tuple(self.lease_events)))
