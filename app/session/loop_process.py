"""A session's control loop in its own process: :func:`run_loop_process`, the child's side.

The session's side of the pipe is :class:`app.session.handle.ProcessLoop`; the messages are
:mod:`app.session.messages`. Running each loop in its own process gives it its own interpreter
lock: no other session, publisher or proxy can delay its ticks, and a crash — even a segfault
or a kill — ends only its own session.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections import deque
from collections.abc import Iterable
from typing import Any

from app.session.clock import FixedRateClock
from app.session.engine import EngineFactory
from app.session.loop import ControlLoop
from app.session.messages import (TO_LOOP, FromLoop, InputEcho, InputReading, LoopCrashed,
                                  LoopReady, LoopReport, StopLoop, ToLoop, refuse)

log = logging.getLogger("iagf.app.session.loop_process")

#: How often a loop process sends its tick statistics (percentiles) [s].
STATS_EVERY_S = 0.25
#: The loop process's interpreter switch interval [s]: its reader and sender threads hand the
#: interpreter lock back to the 1 kHz loop within half a tick.
LOOP_SWITCH_S = 5e-4


def run_loop_process(conn: Any, make_engine: EngineFactory, method: str, options: dict, *,
                     nice: int = 0) -> None:
    """A session's control loop in its own process (the target of ``multiprocessing``).

    Talks to its session over one duplex pipe ``conn``: receives
    :data:`app.session.messages.ToLoop` messages (:class:`StopLoop` ends it; any other object is
    refused with a logged error and changes nothing); sends :class:`LoopReady` once, then
    :class:`LoopReport` at the publish rate and :class:`InputEcho` when a new input is applied
    (each latest wins: a slow reader never stalls the loop — a sender thread does the pickling
    and the writing), :class:`app.session.clock.TickStats` every :data:`STATS_EVERY_S`, and
    :class:`LoopCrashed` before it exits on an exception. ``nice`` > 0 lowers the process's
    priority (a best-effort session, :mod:`app.session.priority`).
    """
    import gc
    import signal
    import sys

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C goes to the server, which stops us
    from app.session.priority import lower_thread_priority, one_blas_thread

    one_blas_thread()  # no BLAS worker threads to wait for (see there)
    if nice:
        lower_thread_priority(nice)  # a best-effort session (before its threads: they inherit)
    sys.setswitchinterval(LOOP_SWITCH_S)
    send_lock = threading.Lock()

    def send(msg: FromLoop) -> None:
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
                    send(InputEcho(echoed))
                if report is not None:
                    send(report)
                now = time.perf_counter()
                if now - last_stats >= STATS_EVERY_S:
                    last_stats = now
                    send(loop.clock.stats())
        except (OSError, EOFError):
            done.set()  # the session went away

    # A reader thread blocks on the pipe and queues what arrives, so a tick drains a deque
    # (no system call per tick).
    received: deque[ToLoop] = deque()

    def reader(clock: FixedRateClock) -> None:
        try:
            while not done.is_set():
                msg = conn.recv()
                if not isinstance(msg, TO_LOOP):
                    log.error("%s", refuse(msg, TO_LOOP))
                    continue
                received.append(msg)
                if isinstance(msg, (InputReading, StopLoop)):
                    clock.poke()  # apply (or stop) now, not at the next burst
        except (OSError, EOFError):
            received.append(StopLoop(time.perf_counter()))  # the session went away
            clock.poke()

    def inbox() -> Iterable[ToLoop]:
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
        send(LoopReady(loop.engine.model))
        out = threading.Thread(target=sender, args=(loop,), name="loop-sender", daemon=True)
        out.start()
        threading.Thread(target=reader, args=(loop.clock,), name="loop-reader", daemon=True).start()
        loop.run(inbox=inbox, publish=publish, stopped=done.is_set, echo=echo)
    except (EOFError, OSError):
        pass  # the session's end of the pipe closed: nobody to tell
    except BaseException as exc:  # noqa: BLE001 - reported to the session, then we exit
        import traceback

        with contextlib.suppress(OSError, EOFError):
            send(LoopCrashed(f"{exc!r}", traceback.format_exc()))
    finally:
        done.set()
        with ready:
            ready.notify_all()
