"""A delaying, jittering, stalling TCP proxy on loopback: a participant's network, reproduced.

    with NetProxy(target_port, delay_s=0.075, jitter_s=0.015) as proxy:
        url = f"http://127.0.0.1:{proxy.port}"      # everything through it: HTTP, websockets
        proxy.stall(0.3)                             # hold both directions for 300 ms from now

Each direction of each connection is a FIFO: a chunk read at time ``t_r`` is written at
``max(t_r + delay_s + U(−jitter_s, +jitter_s), previous chunk's write time, end of a stall)``,
so the one-way delay is ``delay_s ± jitter_s`` and **order is preserved** (TCP never reorders
what it delivers; jitter only stretches or squeezes the gaps between chunks). A stall holds
every chunk of every connection until it ends, as a radio link or a congested router does.
``stall_every_s`` adds stalls of ``stall_s`` at exponentially distributed times (mean
``stall_every_s``), from a seeded generator, so a run is repeatable in its schedule.

Bounds: it listens on 127.0.0.1 only and connects only to 127.0.0.1; at most
``max_connections`` at a time (more are closed at once); each direction holds at most
``max_queued`` chunks (then stops reading: TCP back-pressure reaches the sender); a
proxy lives as long as its ``with`` block (its thread and loop end with it).
Counters: ``connections``, ``chunks`` (delivered), ``stalls``. :class:`NetProxyProcess` runs
the same proxy in a child process (for a test process that is itself busy: a browser, a server).
"""

from __future__ import annotations

import asyncio
import contextlib
import random
import threading
import time

LOOPBACK = "127.0.0.1"
#: Most delivery times :attr:`NetProxy.delivered_up` keeps (an hour of 60 Hz input).
KEEP_DELIVERIES = 216_000


class NetProxy:
    """The proxy in its own thread and asyncio loop (see the module)."""

    def __init__(self, target_port: int, *, delay_s: float = 0.075, jitter_s: float = 0.0,
                 stall_every_s: float | None = None, stall_s: float = 0.3, seed: int = 0,
                 max_connections: int = 32, max_queued: int = 4096) -> None:
        if not (0.0 <= jitter_s <= delay_s <= 5.0):
            raise ValueError(f"need 0 <= jitter_s <= delay_s <= 5 s, got {jitter_s!r}, {delay_s!r}")
        if stall_every_s is not None and not stall_every_s > 0:
            raise ValueError(f"stall_every_s must be > 0 s or None, got {stall_every_s!r}")
        if not 0.0 <= stall_s <= 10.0:
            raise ValueError(f"stall_s must be in [0, 10] s, got {stall_s!r}")
        self.target_port = int(target_port)
        self.delay_s, self.jitter_s = float(delay_s), float(jitter_s)
        self.stall_every_s, self.stall_s = stall_every_s, float(stall_s)
        self.max_connections, self.max_queued = max_connections, max_queued
        self._rng = random.Random(seed)
        self._hold_until = 0.0  # loop.time() until which nothing is delivered
        self.port = 0
        self.connections = 0
        self.chunks = 0
        self.stalls = 0
        #: (``time.perf_counter()`` when written, how late [s]) of each chunk written toward the
        #: target (the server), at most :data:`KEEP_DELIVERIES`: what the server was handed and
        #: when, and by how much this proxy missed the chunk's own time (its host's doing)
        self.delivered_up: list[tuple[float, float]] = []
        self._open = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server: asyncio.base_events.Server | None = None
        self._tasks: set[asyncio.Task] = set()
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._stop: asyncio.Event | None = None

    # ------------------------------------------------------------------ control (any thread)
    def __enter__(self) -> NetProxy:
        self._thread = threading.Thread(target=self._run, name="netproxy", daemon=True)
        self._thread.start()
        if not self._ready.wait(10.0) or not self.port:
            raise RuntimeError("the proxy did not start")
        return self

    def __exit__(self, *exc) -> None:
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        if self._thread is not None:
            self._thread.join(timeout=10.0)

    def stall(self, seconds: float) -> None:
        """Hold both directions of every connection for ``seconds`` from now."""
        if self._loop is None:
            raise RuntimeError("the proxy is not running")
        self._loop.call_soon_threadsafe(self._start_stall, float(seconds))

    # ------------------------------------------------------------------ the loop's side
    def _start_stall(self, seconds: float) -> None:
        assert self._loop is not None
        self._hold_until = max(self._hold_until, self._loop.time() + seconds)
        self.stalls += 1

    def _run(self) -> None:
        asyncio.run(self._main())

    async def _main(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        self._server = await asyncio.start_server(self._accept, LOOPBACK, 0)
        self.port = self._server.sockets[0].getsockname()[1]
        self._ready.set()
        stalls = asyncio.create_task(self._stall_schedule()) if self.stall_every_s else None
        try:
            await self._stop.wait()
        finally:
            if stalls is not None:
                stalls.cancel()
            self._server.close()
            for t in list(self._tasks):
                t.cancel()
            await asyncio.gather(*self._tasks, return_exceptions=True)
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self._server.wait_closed(), 2.0)

    async def _stall_schedule(self) -> None:
        assert self.stall_every_s is not None
        while True:
            await asyncio.sleep(self._rng.expovariate(1.0 / self.stall_every_s))
            self._start_stall(self.stall_s)

    async def _accept(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        if self._open >= self.max_connections:
            writer.close()
            return
        self._open += 1
        self.connections += 1
        try:
            up_r, up_w = await asyncio.open_connection(LOOPBACK, self.target_port)
        except OSError:
            self._open -= 1
            writer.close()
            return
        pipes = [asyncio.create_task(self._pipe(reader, up_w, self.delivered_up)),
                 asyncio.create_task(self._pipe(up_r, writer))]
        self._tasks.update(pipes)
        try:
            await asyncio.wait(pipes, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for t in pipes:
                t.cancel()
            await asyncio.gather(*pipes, return_exceptions=True)
            self._tasks.difference_update(pipes)
            for w in (writer, up_w):
                w.close()
            self._open -= 1

    async def _pipe(self, src: asyncio.StreamReader, dst: asyncio.StreamWriter,
                    log: list[tuple[float, float]] | None = None) -> None:
        """One direction: read chunks, deliver each at its time, in order (see the module)."""
        assert self._loop is not None
        q: asyncio.Queue[tuple[float, bytes]] = asyncio.Queue(maxsize=self.max_queued)

        async def read() -> None:
            last = 0.0
            while True:
                data = await src.read(65536)
                now = self._loop.time()
                at = now + self.delay_s + self._rng.uniform(-self.jitter_s, self.jitter_s)
                last = max(at, last)
                await q.put((last, data))
                if not data:
                    return

        reader = asyncio.create_task(read())
        try:
            while True:
                at, data = await q.get()
                while True:  # a stall may begin while this chunk waits: it is held too
                    due = max(at, self._hold_until)
                    wait = due - self._loop.time()
                    if wait <= 0:
                        break
                    await asyncio.sleep(wait)
                if not data:
                    with contextlib.suppress(OSError):
                        dst.write_eof()
                    return
                dst.write(data)
                if log is not None and len(log) < KEEP_DELIVERIES:
                    log.append((time.perf_counter(), max(0.0, self._loop.time() - due)))
                await dst.drain()
                self.chunks += 1
        finally:
            reader.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await reader


def wait_until(pred, timeout_s: float, every_s: float = 0.02) -> bool:
    """Poll ``pred()`` until true or ``timeout_s`` passed (a bound on a hang, not a speed)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(every_s)
    return bool(pred())


class NetProxyProcess:
    """:class:`NetProxy` in a child process of its own (its own interpreter lock: a busy test
    process — a server thread, a browser driver — cannot delay its deliveries). Same arguments
    and ``with`` use; :meth:`stall` holds both directions for ``stall_s`` from now (SIGUSR1).
    The child exits when this object's ``with`` block ends or this process dies (it watches its
    stdin)."""

    def __init__(self, target_port: int, *, delay_s: float = 0.075, jitter_s: float = 0.0,
                 stall_s: float = 0.3, seed: int = 0) -> None:
        NetProxy(target_port, delay_s=delay_s, jitter_s=jitter_s, stall_s=stall_s)  # validates
        self._args = [str(int(target_port)), repr(float(delay_s)), repr(float(jitter_s)),
                      repr(float(stall_s)), str(int(seed))]
        self.port = 0
        self._proc = None

    def __enter__(self) -> NetProxyProcess:
        import os
        import subprocess
        import sys

        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        self._proc = subprocess.Popen([sys.executable, "-m", "tests.netproxy", *self._args],
                                      cwd=root, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                      env=dict(os.environ, PYTHONPATH=root), text=True)
        line = self._proc.stdout.readline()
        if not line.startswith("port "):
            self._proc.kill()
            raise RuntimeError(f"the proxy process did not start: {line!r}")
        self.port = int(line.split()[1])
        return self

    def stall(self) -> None:
        import signal

        self._proc.send_signal(signal.SIGUSR1)

    def __exit__(self, *exc) -> None:
        import subprocess

        if self._proc is not None:
            self._proc.stdin.close()  # the child's cue to stop
            try:
                self._proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()


def _child(argv: list[str]) -> None:
    """``python -m tests.netproxy TARGET_PORT DELAY_S JITTER_S STALL_S SEED``: print the port,
    stall on SIGUSR1, stop at EOF on stdin."""
    import signal
    import sys

    port, delay, jitter, stall, seed = int(argv[0]), *map(float, argv[1:4]), int(argv[4])
    with NetProxy(port, delay_s=delay, jitter_s=jitter, stall_s=stall, seed=seed) as proxy:
        signal.signal(signal.SIGUSR1, lambda *_: proxy.stall(stall))
        print(f"port {proxy.port}", flush=True)
        sys.stdin.read()


if __name__ == "__main__":
    import sys

    _child(sys.argv[1:])
