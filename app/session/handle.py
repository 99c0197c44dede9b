"""Where a session's control loop runs: one :class:`LoopHandle` protocol, two implementations.

* :class:`ProcessLoop` (:attr:`app.session.settings.Isolation.PROCESS`): the loop runs in its
  own process (:func:`app.session.loop_process.run_loop_process`). A *forwarder* thread hands
  the queued messages to the pipe (so no event loop ever blocks on it), a *receiver* thread
  takes the loop's :data:`app.session.messages.FromLoop` messages and calls the session's
  :class:`LoopOutputs`; a death without :class:`StopLoop` is a crash.
* :class:`ThreadLoop` (:attr:`app.session.settings.Isolation.THREAD`): the loop runs in a
  thread of the server and calls the same outputs directly (for engine factories that cannot
  be pickled).

Either way the session queues :data:`app.session.messages.ToLoop` messages with
:meth:`LoopHandle.send` (anything else is refused before it is queued) into the one inbox it
gave the handle, and the loop is the only code that touches the engine.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
import traceback
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

from app.session.clock import TickStats
from app.session.engine import EngineFactory
from app.session.loop import ControlLoop
from app.session.loop_process import run_loop_process
from app.session.messages import (TO_LOOP, InputEcho, InputReading, LoopCrashed, LoopReady,
                                  LoopReport, StopLoop, ToLoop, refuse)
from app.session.priority import lower_thread_priority, name_os_thread
from app.session.process_context import mp_context
from app.session.settings import Isolation

log = logging.getLogger("iagf.app.session.handle")

#: A session's inbox: the messages it queued for its loop, oldest first.
LoopInbox = queue.SimpleQueue


@dataclass(frozen=True)
class LoopOutputs:
    """What a loop hands its session (called on the loop's thread or the receiver thread)."""

    ready: Callable[[Any], None]  # the engine's MuJoCo model, once the loop is built
    report: Callable[[LoopReport], None]  # at the publish rate
    echo: Callable[[dict[str, Any]], None]  # the state message after a new input is applied
    crashed: Callable[[str, str | None], None]  # (error, traceback): the loop has ended


@runtime_checkable
class LoopHandle(Protocol):
    """A session's running control loop, wherever it runs."""

    @property
    def pid(self) -> int | None:
        """The loop's process id (None: it runs in this process)."""
        ...

    @property
    def threads(self) -> tuple[threading.Thread, ...]:
        """The server threads that run or serve the loop (``loop-…``, or ``recv-…`` and ``fwd-…``)."""
        ...

    def start(self, method: str, options: Mapping[str, float], *, nice: int) -> None:
        """Build the loop (``ControlLoop(make_engine, method, **options)``) and start it;
        ``nice`` > 0: it runs that much lower in priority."""
        ...

    def send(self, msg: ToLoop) -> None:
        """Queue ``msg`` for the loop (any thread, before or after start); raises
        :class:`app.session.messages.UnknownMessage`, queueing nothing, for another object."""
        ...

    def tick_stats(self) -> TickStats:
        """The loop's ticks, missed and dropped ticks and lateness percentiles as last known."""
        ...

    def stop(self) -> None:
        """Stop the loop and join what runs it (idempotent; also before :meth:`start`)."""
        ...


def _checked(msg: object) -> ToLoop:
    if not isinstance(msg, TO_LOOP):
        raise refuse(msg, TO_LOOP)
    return msg


def _join(t: threading.Thread, timeout: float) -> None:
    if t.ident is not None and t.is_alive() and t is not threading.current_thread():
        t.join(timeout=timeout)


class ThreadLoop:
    """The loop in a thread of this process (see the module)."""

    def __init__(self, make_engine: EngineFactory, inbox: LoopInbox, outputs: LoopOutputs, *,
                 name: str) -> None:
        self._make_engine = make_engine
        self._inbox = inbox
        self._out = outputs
        self._core: ControlLoop | None = None
        self._stopping = threading.Event()
        self._start_args: tuple[str, Mapping[str, float], int] | None = None
        self._thread = threading.Thread(target=self._run, name=f"loop-{name}", daemon=True)

    pid = None

    @property
    def threads(self) -> tuple[threading.Thread, ...]:
        return (self._thread,)

    def start(self, method: str, options: Mapping[str, float], *, nice: int) -> None:
        self._start_args = (method, options, nice)
        self._thread.start()

    def send(self, msg: ToLoop) -> None:
        self._inbox.put(_checked(msg))
        core = self._core
        if core is not None and isinstance(msg, InputReading):
            core.clock.poke()  # apply it now, not at the next burst

    def tick_stats(self) -> TickStats:
        core = self._core
        return core.clock.stats() if core is not None else TickStats(0, 0, 0, 0.0, 0.0, 0.0)

    def stop(self) -> None:
        self._stopping.set()
        self._inbox.put(StopLoop(time.perf_counter()))
        _join(self._thread, 5.0)

    def _drain(self) -> list[ToLoop]:
        msgs = []
        while True:
            try:
                msgs.append(self._inbox.get_nowait())
            except queue.Empty:
                return msgs

    def _run(self) -> None:
        assert self._start_args is not None
        method, options, nice = self._start_args
        name_os_thread()
        if nice:
            lower_thread_priority(nice)
        try:
            core = ControlLoop(self._make_engine, method, **options)
            self._core = core
            self._out.ready(core.engine.model)
            core.run(inbox=self._drain, publish=self._out.report, stopped=self._stopping.is_set,
                     echo=self._out.echo)
        except Exception as exc:  # a crash ends this session only, and tells its page
            self._out.crashed(repr(exc), traceback.format_exc())


class ProcessLoop:
    """The loop in its own process, over a duplex pipe (see the module)."""

    def __init__(self, make_engine: EngineFactory, inbox: LoopInbox, outputs: LoopOutputs, *,
                 name: str) -> None:
        self._make_engine = make_engine
        self._inbox = inbox
        self._out = outputs
        self._name = name
        self._stopping = threading.Event()
        self._process: Any = None
        self._conn: Any = None
        self._pid: int | None = None
        self._counts = (0, 0, 0)  # ticks, missed, dropped of the latest report
        self._stats: TickStats | None = None  # the process's latest percentiles
        self._threads = (
            threading.Thread(target=self._run_receiver, name=f"recv-{name}", daemon=True),
            threading.Thread(target=self._run_forwarder, name=f"fwd-{name}", daemon=True))

    @property
    def pid(self) -> int | None:
        return self._pid

    @property
    def threads(self) -> tuple[threading.Thread, ...]:
        return self._threads

    def start(self, method: str, options: Mapping[str, float], *, nice: int) -> None:
        ctx = mp_context()
        self._conn, child = ctx.Pipe(duplex=True)
        self._process = ctx.Process(
            target=run_loop_process, name=f"iagf-loop-{self._name}", daemon=True,
            args=(child, self._make_engine, method, dict(options)), kwargs={"nice": nice})
        self._process.start()
        self._pid = self._process.pid
        child.close()
        for t in self._threads:
            t.start()

    def send(self, msg: ToLoop) -> None:
        self._inbox.put(_checked(msg))  # the loop process's reader pokes its clock

    def tick_stats(self) -> TickStats:
        ticks, missed, dropped = self._counts
        st = self._stats
        if st is None:
            return TickStats(ticks, missed, dropped, 0.0, 0.0, 0.0)
        return TickStats(ticks, missed, dropped, st.jitter_p50, st.jitter_p99, st.jitter_max)

    def stop(self) -> None:
        self._stopping.set()
        self._inbox.put(StopLoop(time.perf_counter()))
        process = self._process
        if process is not None and process.pid is not None:
            process.join(timeout=3.0)
            if process.is_alive():
                log.warning("session %s…: loop process did not stop; killing it", self._name)
                process.kill()
                process.join(timeout=3.0)
        for t in self._threads:
            _join(t, 5.0)
        if self._conn is not None:
            self._conn.close()
        if process is not None and process.pid is not None and not process.is_alive():
            process.close()  # its sentinel pipe: otherwise one open file per ended session

    def _run_forwarder(self) -> None:
        """Hand queued messages to the loop process (never blocks an event loop)."""
        name_os_thread()
        while True:
            msg = self._inbox.get()
            try:
                self._conn.send(msg)
            except (OSError, ValueError):
                return  # the process is gone; the receiver reports it
            if isinstance(msg, StopLoop):
                return

    def _run_receiver(self) -> None:
        """Take the loop process's messages until it ends; a death without stop is a crash."""
        name_os_thread()
        conn = self._conn
        try:
            while self._take(conn.recv()):
                pass
            return
        except (EOFError, OSError):
            pass
        if not self._stopping.is_set():
            try:
                self._process.join(timeout=1.0)
                code = self._process.exitcode
            except ValueError:  # closed by a concurrent stop: the session ended anyway
                return
            self._out.crashed(f"the simulation process exited (code {code})", None)

    def _take(self, msg: object) -> bool:
        """Hand one message of the loop process to the outputs; False once it crashed. Any other
        object is refused (logged) and changes nothing."""
        match msg:
            case LoopReport(ticks=ticks, missed=missed, dropped=dropped):
                self._counts = (ticks, missed, dropped)
                self._out.report(msg)
            case InputEcho(state=state):
                self._out.echo(state)
            case TickStats():
                self._stats = msg
            case LoopReady(model=model):
                self._out.ready(model)
            case LoopCrashed(error=error, detail=detail):
                self._out.crashed(error, detail)
                return False
            case _:
                log.error("session %s…: %s", self._name,
                          refuse(msg, (LoopReady, LoopReport, InputEcho, TickStats, LoopCrashed)))
        return True


#: The handle of each isolation.
LOOP_HANDLES: Mapping[Isolation, type[ThreadLoop] | type[ProcessLoop]] = {
    Isolation.PROCESS: ProcessLoop, Isolation.THREAD: ThreadLoop}
