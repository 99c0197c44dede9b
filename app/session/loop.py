"""A session's control loop: the fixed-rate clock, the per-tick work, and its own process.

:class:`ControlLoop` is what one session runs every tick (inbox, input lease, engine step,
snapshot at the publish rate); :func:`run_loop_process` runs it in a child process.

``FixedRateClock.wait()`` blocks until the next tick may start — the loop runs in bursts of
ticks a little ahead of their deadlines ``t0 + k·period`` (see the class) — and reports how late
the tick starts. A tick that starts more than one period after its deadline is *missed*; the
clock catches up by running late ticks back to back (so simulated time keeps pace with wall
time) up to ``max_catchup`` ticks, beyond which it drops the backlog and re-anchors. Lateness is
kept in a bounded ring for percentiles. Times are seconds of ``time.perf_counter``.

Why catch up: a trial's times (completion time, time to the switch prompt) are simulated
time, and they must be the times the participant lived. A stall of up to :data:`MAX_CATCHUP`
ticks (50 ms, two scene frames) is caught up — counted as missed ticks — so simulated time stays
on wall time; only a longer one (a suspended machine) is dropped, where catching up would be a
visible jump of the arm.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.session.engine import Engine, EngineFactory, Snapshot
from app.session.input import InputLease, LeasedCommand
from app.session.netstats import NetStats


@dataclass(frozen=True)
class TickStats:
    """Loop timing so far: ticks run, missed ticks, lateness percentiles [s]."""

    ticks: int
    missed: int
    dropped: int  # ticks skipped entirely after a long stall
    jitter_p50: float
    jitter_p99: float
    jitter_max: float


#: Ticks of backlog the clock catches up after a stall; a longer backlog is dropped (see above).
MAX_CATCHUP = 50
#: Ticks may start up to this many periods before their deadlines (see :class:`FixedRateClock`):
#: 24 ms, under one 25 ms scene frame, so no frame shows more than one frame's lead.
LEAD_TICKS = 24
#: A burst wakes this many periods before its first tick's deadline: the margin for the machine
#: to hold the process before a tick is late. The product's 2-core VMs hold *every* process for
#: ~10 ms about every 20 s (an idle 1 ms sleeper sees the same gaps: ``benchmarks/serve.py``'s
#: host probe); 1 served session over 60 s: slack 5 ms → 20 missed ticks, 10 ms → 0–19, 15 ms
#: absorbs those stalls (what remains are the rarer ~75 ms ones).
SLACK_TICKS = 15


class FixedRateClock:
    """Deadlines every ``period`` [s]; ``wait()`` blocks until the next tick may start.

    The loop runs in bursts. A tick may start up to ``lead_ticks`` = L periods before its
    deadline; when the next tick is earlier than that, the burst ends and the clock sleeps until
    ``slack_ticks`` = S periods before that tick's deadline, then runs the ticks now within the
    lead back to back: about L − S + 1 ticks per wake-up (10 with the defaults), one wake-up
    every 10 ms. Simulated time so follows wall time — a tick never starts more than L periods
    early, nor later than its deadline unless the machine held the process for more than S
    periods — and the thread wakes a tenth as often as one tick per sleep.

    Why bursts: on this product's VMs the first tick after a sleep costs ~5× a warm one
    (measured: 350 µs vs 55–70 µs for the whole trial tick; caches and branch predictors go cold
    across the wake-up), so with one tick per sleep a served session took ~0.35 core; in bursts
    of 10 it takes ~0.15. With L = S = 0 every tick sleeps until its own deadline.

    :meth:`poke` (any thread: a new input arrived) ends the sleep early: the ticks now within
    the lead run at once, so an input waits for no burst (up to 10 ms) before it is applied and
    echoed. The lead bound holds all the same.

    Lateness is measured against each tick's own deadline and kept in a ring of the last
    ``keep`` ticks for percentiles; ``wakeups`` counts the sleeps, ``poked`` those cut short.
    """

    def __init__(self, period: float, *, max_catchup: int | None = None, keep: int = 20_000,
                 lead_ticks: int = LEAD_TICKS, slack_ticks: int = SLACK_TICKS) -> None:
        if not period > 0:
            raise ValueError(f"period must be > 0 s, got {period!r}")
        if lead_ticks < 0:
            raise ValueError(f"lead_ticks must be >= 0, got {lead_ticks!r}")
        if not 0 <= slack_ticks <= lead_ticks:
            raise ValueError(f"slack_ticks must be in [0, lead_ticks={lead_ticks}], "
                             f"got {slack_ticks!r}")
        self.period = period
        self.lead = lead_ticks * period
        self.slack = slack_ticks * period
        self.max_catchup = MAX_CATCHUP if max_catchup is None else max_catchup
        self._t0 = time.perf_counter()
        self._k = 0
        self._late = np.zeros(keep)
        self._n_late = 0
        self.ticks = 0
        self.missed = 0
        self.dropped = 0
        self.wakeups = 0
        self.poked = 0
        self._poke = threading.Event()

    def poke(self) -> None:
        """Wake the clock's sleep now (thread-safe); a poke while it runs ends its next sleep."""
        self._poke.set()

    def start(self, *, ticked: bool = False) -> None:
        """Anchor the deadlines: the next tick is due the slack plus one period from now.

        The slack gives the first ticks the margin a burst's first tick has (started at now
        they had one period: a session's first ticks, cold and on a machine busy building its
        page, missed whenever the process was held for more than 1 ms).
        ``ticked``: a tick just ran without :meth:`wait` (it is counted, with no lateness).
        """
        self._t0 = time.perf_counter() + self.slack
        self._k = 1
        if ticked:
            self.ticks += 1

    def wait(self) -> float:
        """Block until the next tick may start; return its lateness [s] (≥ 0)."""
        deadline = self._t0 + self._k * self.period
        now = time.perf_counter()
        if now < deadline - self.lead:
            # End of a burst. Sleep (no spin: a spinning thread would hold the GIL from the
            # process's other threads) until the slack before this tick's deadline, or a poke.
            if self._poke.wait(deadline - self.slack - now):
                self._poke.clear()
                self.poked += 1
            self.wakeups += 1
            now = time.perf_counter()
            if now < deadline - self.lead:  # poked before this tick may start: not long
                time.sleep(deadline - self.lead - now)
                now = time.perf_counter()
        late = now - deadline
        if late < 0.0:
            late = 0.0
        elif late > self.period:
            self.missed += 1
            behind = int(late / self.period)
            if behind > self.max_catchup:
                # A long stall (GC, machine busy): skip the backlog and re-anchor at now.
                self.dropped += behind
                self._t0, self._k = now, 0
        self._late[self._n_late % len(self._late)] = late
        self._n_late += 1
        self._k += 1
        self.ticks += 1
        return late

    def stats(self) -> TickStats:
        late = self._late[:min(self._n_late, len(self._late))].copy()
        if not len(late):
            late = np.zeros(1)
        return TickStats(
            ticks=self.ticks,
            missed=self.missed,
            dropped=self.dropped,
            jitter_p50=float(np.percentile(late, 50)),
            jitter_p99=float(np.percentile(late, 99)),
            jitter_max=float(late.max()),
        )


@dataclass(frozen=True)
class LeaseEvent:
    """A lapse of the input lease as the loop saw it (server perf_counter seconds)."""

    reason: str
    last_input_at: float | None  # when the last fresh input arrived
    expired_at: float | None  # when the lease lapsed by rule (last input + lease_s)
    observed_at: float  # the tick that first executed the zero command
    seq: int


@dataclass(frozen=True)
class LoopReport:
    """What the loop hands out at the publish rate: the snapshot and the lease it ran under."""

    snapshot: Snapshot
    lease: LeasedCommand
    ticks: int
    missed: int
    dropped: int
    input_accepted: int
    lease_events: tuple[LeaseEvent, ...]  # the last few lapses (newest last)


Inbox = Callable[[], Iterable[tuple[str, Any, float]]]


class ControlLoop:
    """One session's per-tick work: drain the inbox, read the input lease, step the engine.

    Each tick (``1/physics_hz`` s, paced by :class:`FixedRateClock`): apply the queued messages
    (``("input", DeviceInput, t)``, ``("visibility", hidden, t)``, ``("connect"|"disconnect",
    None, t)``, ``("method", name, t)``, ``("layout", name, t)`` (free play: the desk layout, restarting the
    trial), ``("reset", None, t)``, ``("echo", on, t)``; ``t`` the
    server time it arrived [perf_counter s]), read the lease at the tick's time, hand the engine
    ``v_h = u · max_speed`` [m/s] and step it once; every ``physics_hz / publish_hz`` ticks hand
    a :class:`LoopReport` to ``publish``. The same code runs in a session's loop thread or in its
    own process (:func:`run_loop_process`). It owns the engine: nothing else touches it.

    :attr:`net` (:class:`app.session.netstats.NetStats`) sees every accepted input's receipt time and
    every live → not-live transition of the lease (and back) at the tick that executes it; an
    engine with an ``attach_network(net)`` method (a study trial) is handed it when built, and
    one with ``attach_input(lease)`` the :class:`app.session.input.InputLease` (it restricts the lease
    to its device and reads which device drove each tick).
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
        #: echo applied inputs at once (``("echo", True, t)``; the session's registry decides)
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

    def handle(self, kind: str, arg: Any, t: float) -> None:
        if kind == "input":
            if self.lease.grant(arg, t):
                self._last_input_at = t
                self.input_accepted += 1
                self.net.arrival(t, arg.t_client, getattr(arg, "rtt_ms", None))
        elif kind == "visibility":
            self.lease.set_hidden(arg, t)
        elif kind == "connect":
            self.lease.connect()
        elif kind == "disconnect":
            self.lease.disconnect(t)
        elif kind == "echo":
            self.echo_inputs = bool(arg)
        elif kind == "method":
            self.method = arg
            self.engine = self._attached(self._make_engine(arg))
        elif kind == "layout":
            relayout = getattr(self._make_engine, "with_layout", None)
            if relayout is None:
                raise ValueError("this session's engines have no layouts to switch")
            self._make_engine = relayout(arg)
            self.engine = self._attached(self._make_engine(self.method))
        elif kind == "reset":
            self.engine = self._attached(self._make_engine(self.method))
        else:
            raise ValueError(f"unknown loop message {kind!r}")

    def run(self, *, inbox: Inbox, publish: Callable[[LoopReport], None],
            stopped: Callable[[], bool], echo: Callable[[dict[str, Any]], None] | None = None) -> None:
        """Tick until ``stopped()`` or a ``("stop", …)`` message; exceptions propagate.

        The clock's deadlines are anchored after the first tick of each engine (the loop's
        first, and the first after a method change or a restart): building an engine and its
        first tick (cold caches, the policies' first call: ~2.5 ms) are set-up, not lateness.

        ``echo``: while :attr:`echo_inputs`, called with the input websocket's state message
        (:meth:`app.session.engine.Snapshot.input_feedback`) right after the first tick that applies a
        new live input, so the page hears that its input was applied (and the rumble its
        resistance) without waiting for the next publish (up to 1/publish_hz later). ~30 µs per
        input (60 per second).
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
            for kind, arg, t in inbox():
                if kind == "stop":
                    return
                self.handle(kind, arg, t)
                renewed = renewed or kind in ("method", "reset", "layout")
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


#: How often a loop process sends its tick statistics (percentiles) [s].
STATS_EVERY_S = 0.25


def run_loop_process(conn: Any, make_engine: EngineFactory, method: str, options: dict, *,
                     nice: int = 0) -> None:
    """A session's control loop in its own process (the target of ``multiprocessing``).

    Talks to its session over one duplex pipe ``conn``: receives loop messages (see
    :class:`ControlLoop`; ``("stop", None, t)`` ends it); sends ``("ready", model)`` once (the
    MuJoCo model, for drawing the static scene), then ``("report", LoopReport)`` at the publish
    rate and ``("echo", state message)`` when a new input is applied (each latest wins: a
    slow reader never stalls the loop — a sender thread does the pickling and the writing),
    ``("stats", TickStats)`` every :data:`STATS_EVERY_S`, and
    ``("error", text)`` before it exits on an exception. Running each loop in its own process
    gives it its own interpreter lock: no other session, publisher or proxy can delay its ticks.
    ``nice`` > 0 lowers the process's priority (a best-effort session, :mod:`app.session.priority`).
    """
    import gc
    import signal
    import sys

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C goes to the server, which stops us
    from app.session.priority import lower_thread_priority, one_blas_thread

    one_blas_thread()  # no BLAS worker threads to wait for (see there)
    if nice:
        lower_thread_priority(nice)  # a best-effort session (before its threads: they inherit)
    sys.setswitchinterval(5e-4)
    send_lock = threading.Lock()

    def send(msg: tuple) -> None:
        with send_lock:
            conn.send(msg)

    slot: list[LoopReport | None] = [None]
    echo_slot: list[dict | None] = [None]
    ready = threading.Condition()
    done = threading.Event()

    def publish(report: LoopReport) -> None:
        with ready:
            slot[0] = report
            ready.notify()

    def echo(msg: dict) -> None:
        with ready:
            echo_slot[0] = msg
            ready.notify()

    def sender(loop: ControlLoop) -> None:
        last_stats = 0.0
        try:
            while not done.is_set():
                with ready:
                    while slot[0] is None and echo_slot[0] is None and not done.is_set():
                        ready.wait(0.1)
                    report, slot[0] = slot[0], None
                    echoed, echo_slot[0] = echo_slot[0], None
                if echoed is not None:
                    send(("echo", echoed))
                if report is not None:
                    send(("report", report))
                now = time.perf_counter()
                if now - last_stats >= STATS_EVERY_S:
                    last_stats = now
                    send(("stats", loop.clock.stats()))
        except (OSError, EOFError):
            done.set()  # the session went away

    # A reader thread blocks on the pipe and queues what arrives, so a tick drains a deque
    # (no system call: a poll of the pipe every tick cost ~6 % of the loop process's CPU).
    received: deque[tuple[str, Any, float]] = deque()

    def reader(clock: FixedRateClock) -> None:
        try:
            while not done.is_set():
                msg = conn.recv()
                received.append(msg)
                if msg[0] in ("input", "stop"):
                    clock.poke()  # apply (or stop) now, not at the next burst
        except (OSError, EOFError):
            received.append(("stop", None, time.perf_counter()))  # the session went away
            clock.poke()

    def inbox() -> Iterable[tuple[str, Any, float]]:
        msgs = []
        while received:
            msgs.append(received.popleft())
        return msgs

    try:
        loop = ControlLoop(make_engine, method, **options)
        # What exists now (modules, the model, the policies) lives as long as the process: keep
        # it out of the cyclic collector, so a full collection scans only what ticks allocate.
        gc.collect()
        gc.freeze()
        send(("ready", loop.engine.model))
        out = threading.Thread(target=sender, args=(loop,), name="loop-sender", daemon=True)
        out.start()
        threading.Thread(target=reader, args=(loop.clock,), name="loop-reader", daemon=True).start()
        loop.run(inbox=inbox, publish=publish, stopped=done.is_set, echo=echo)
    except (EOFError, OSError):
        pass  # the session's end of the pipe closed: nobody to tell
    except BaseException as exc:  # noqa: BLE001 - reported to the session, then we exit
        import traceback

        with contextlib.suppress(OSError, EOFError):
            send(("error", f"{exc!r}", traceback.format_exc()))
    finally:
        done.set()
        with ready:
            ready.notify_all()
