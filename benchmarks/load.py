"""Loopback load test: N concurrent browser-like clients against ``iagf-sa serve``.

    python -m benchmarks.load [--clients 8] [--seconds 60] [--isolation process|thread]

Starts ``iagf-sa serve`` as a subprocess on a free port. Each client is what a browser tab
does on the wire: a headless viser client through our proxy (:mod:`app.web.viser_wire`: the
subprotocol, the first camera message, then it reads every scene frame) and an input
websocket sending a circling stick at 60 Hz and reading the state echoes. Over a measurement
window of ``--seconds`` (after every session is up) it prints, per session and overall:

* the loop's tick rate over the window [Hz] (ticks run / wall time: 1000 when simulated time
  keeps pace with wall time), missed ticks (started > 1 ms late, caught up) and dropped ticks
  (a backlog skipped after a stall) in the window, tick lateness p99 [ms];
* scene updates per second per client (frames moving ``panda_link7``), input-to-state latency
  p50 / p95 [ms];
* whether the server stayed up (``/healthz`` polled every 0.5 s).

A session *holds its 1 kHz loop* when its tick rate over the window is at least
:data:`HOLD_HZ` and it dropped no ticks. Exit status 0 when the server stayed up, every session
lived through the window, and at least ``--need`` sessions (default: half) held their loop.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import secrets
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field

import httpx
import numpy as np
import websockets

from app.web.viser_wire import (SUBPROTOCOL, auth_message, camera_message_bytes, frame_names,
                             free_play_tab)

WATCH = "/world/panda_link7"
#: A loop holds 1 kHz when it runs at least this many ticks per wall-clock second [Hz].
HOLD_HZ = 990.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class ClientStats:
    tab: str
    updates: list[float] = field(default_factory=list)  # perf_counter of frames moving WATCH
    frames: int = 0  # viser frames received (all of them)
    frame_bytes: int = 0  # their bytes on the wire
    states: int = 0
    #: (perf_counter when sent, input-to-state latency [ms]) of every input whose state came
    latency: list[tuple[float, float]] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    ended: str | None = None

    def latency_ms(self, t0: float = -math.inf, t1: float = math.inf) -> list[float]:
        """Latencies [ms] of the inputs sent in [t0, t1] (perf_counter s): a window's steady
        state, without the inputs a tab sends while its session is still starting."""
        return [ms for sent, ms in self.latency if t0 <= sent <= t1]


@dataclass
class SessionWindow:
    tab: str
    tick_hz: float
    missed: int
    dropped: int
    jitter_p99_ms: float
    alive: bool
    error: str | None
    priority: str = "realtime"

    @property
    def holds(self) -> bool:
        return self.alive and self.error is None and self.tick_hz >= HOLD_HZ and self.dropped == 0


@dataclass
class LoadResult:
    clients: list[ClientStats]
    sessions: list[SessionWindow]
    window_s: float
    health_ok: int
    health_failed: int
    t0: float = 0.0
    t1: float = math.inf
    server_log: str = ""

    @property
    def server_up(self) -> bool:
        return self.health_failed == 0 and self.health_ok > 0

    def updates_per_s(self) -> list[float]:
        return [len([u for u in c.updates if u >= self.t0]) / self.window_s for c in self.clients]


async def _client(base: str, stop: asyncio.Event, st: ClientStats, delay: float) -> None:
    await asyncio.sleep(delay)
    # the server makes the tab id and its input key (the free-play page carries both)
    st.tab, key = await asyncio.to_thread(free_play_tab, f"http://{base}")
    async with websockets.connect(f"ws://{base}/session/{st.tab}", subprotocols=[SUBPROTOCOL],
                                  max_size=None, compression=None) as vws:
        await vws.send(camera_message_bytes())

        async def read_viser() -> None:
            async for f in vws:
                if isinstance(f, bytes):
                    st.frames += 1
                    st.frame_bytes += len(f)
                    if WATCH in frame_names(f):
                        st.updates.append(time.perf_counter())

        reader = asyncio.create_task(read_viser())
        try:
            async with websockets.connect(f"ws://{base}/ws/input?tab={st.tab}") as iws:
                await iws.send(auth_message(key))
                hello = json.loads(await iws.recv())
                if hello.get("type") != "hello":
                    st.errors.append(f"no hello: {hello}")
                    return
                sent: dict[int, float] = {}
                last_seen = -1

                async def read_input() -> None:
                    nonlocal last_seen
                    async for raw in iws:
                        m = json.loads(raw)
                        kind = m.get("type")
                        if kind == "state":
                            st.states += 1
                            if m["seq"] > last_seen and m.get("live"):
                                # the first state naming seq s tells the page that every input
                                # up to s was applied: each of them is measured, echoed or not
                                last_seen = m["seq"]
                                now_ms = time.time() * 1e3
                                for s_ in [s_ for s_ in sent if s_ <= last_seen]:
                                    t_ms, t_perf = sent.pop(s_)
                                    st.latency.append((t_perf, now_ms - t_ms))
                        elif kind == "error":
                            st.errors.append(m.get("error", ""))
                        elif kind == "ended":
                            st.ended = m.get("reason")

                rin = asyncio.create_task(read_input())
                seq, t0 = 0, time.perf_counter()
                while not stop.is_set():
                    seq += 1
                    ph = 2 * math.pi * (time.perf_counter() - t0) / 4.0
                    t_ms = time.time() * 1e3
                    sent[seq] = (t_ms, time.perf_counter())
                    if len(sent) > 600:
                        sent.pop(next(iter(sent)))
                    await iws.send(json.dumps({"type": "input", "seq": seq, "t": t_ms,
                                               "v": [0.6 * math.cos(ph), 0.6 * math.sin(ph)],
                                               "grasp": False, "device": "gamepad"}))
                    await asyncio.sleep(1 / 60)
                rin.cancel()
        finally:
            reader.cancel()


async def _run(base: str, n: int, seconds: float, credential: str) -> LoadResult:
    stop = asyncio.Event()
    clients = [ClientStats(secrets.token_urlsafe(16)) for _ in range(n)]
    async def guarded(c: ClientStats, delay: float) -> None:
        try:
            await _client(base, stop, c, delay)
        except Exception as exc:  # recorded: the report shows it, run_load's caller checks it
            c.errors.append(f"client failed: {exc!r}")

    tasks = [asyncio.create_task(guarded(c, 0.3 * i)) for i, c in enumerate(clients)]
    health = [0, 0]
    headers = {"Authorization": f"Bearer {credential}"}
    async with httpx.AsyncClient(base_url=f"http://{base}", headers=headers, timeout=10) as http:

        async def poll_health() -> None:
            while not stop.is_set():
                try:
                    ok = (await http.get("/healthz")).status_code == 200
                except httpx.HTTPError:
                    ok = False
                health[0 if ok else 1] += 1
                await asyncio.sleep(0.5)

        async def window_status() -> dict[str, dict]:
            live = (await http.get("/api/sessions")).json()["live"]
            return {s["id"]: s for s in live if s["id"] in {c.tab for c in clients}}

        hp = asyncio.create_task(poll_health())
        deadline = time.monotonic() + 180
        while True:  # every session up, its scene sent, and its page receiving states
            st = await window_status()
            if (len(st) == n and all((s.get("scene") or {}).get("built") for s in st.values())
                    and all(c.states > 0 for c in clients)):
                break
            if time.monotonic() > deadline:
                ready = sum(1 for s in st.values() if (s.get("scene") or {}).get("built"))
                raise RuntimeError(f"after 180 s: {len(st)} of {n} sessions live, {ready} with their "
                                   f"scene built, {sum(c.states > 0 for c in clients)} clients receiving states")
            await asyncio.sleep(0.25)
        await asyncio.sleep(1.0)
        before, t0 = await window_status(), time.perf_counter()
        await asyncio.sleep(seconds)
        after, t1 = await window_status(), time.perf_counter()
        stop.set()
        await asyncio.gather(*tasks, return_exceptions=True)
        hp.cancel()
    sessions = []
    for c in clients:
        a, b = after.get(c.tab), before.get(c.tab)
        if a is None or b is None:
            sessions.append(SessionWindow(c.tab, 0.0, 0, 0, math.nan, False, "session gone", "?"))
            continue
        sessions.append(SessionWindow(
            c.tab, (a["ticks"] - b["ticks"]) / (t1 - t0), a["missed_ticks"] - b["missed_ticks"],
            a["dropped_ticks"] - b["dropped_ticks"], a["tick_jitter_p99_s"] * 1e3, a["alive"],
            a["error"], a.get("priority", "realtime")))
    return LoadResult(clients, sessions, t1 - t0, health[0], health[1], t0=t0, t1=t1)


class Server:
    """``iagf-sa serve`` in a subprocess on a free loopback port."""

    def __init__(self, *, isolation: str = "process", max_sessions: int = 16) -> None:
        self.credential = secrets.token_urlsafe(24)
        self.port = free_port()
        self.base = f"127.0.0.1:{self.port}"
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        env = dict(os.environ, PYTHONPATH=root, IAGF_SA_RESEARCHER_TOKEN=self.credential)
        import tempfile

        self.log = tempfile.NamedTemporaryFile(prefix="iagf-load-", suffix=".log", delete=False)
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "serve", "--port", str(self.port), "--log-level",
             "warning", "--isolation", isolation, "--max-sessions", str(max_sessions)],
            env=env, cwd=root, stdout=self.log, stderr=subprocess.STDOUT)

    def log_tail(self, n: int = 4000) -> str:
        with open(self.log.name, encoding="utf-8", errors="replace") as f:
            return f.read()[-n:]

    def __enter__(self) -> Server:
        deadline = time.monotonic() + 60
        while True:
            try:
                if httpx.get(f"http://{self.base}/healthz").status_code == 200:
                    return self
            except httpx.HTTPError:
                pass
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"server did not start: {self.log_tail()}")
            time.sleep(0.2)

    def __exit__(self, *exc) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None


#: The load generator's nice value once the server runs: remote browsers take none of the
#: server's CPU, so the clients on loopback take what the server leaves over.
CLIENT_NICE = 10


def run_load(*, clients: int = 8, seconds: float = 60.0, isolation: str = "process",
             client_nice: int = CLIENT_NICE) -> LoadResult:
    """Run the load against a fresh server; the result of the measurement window.

    The server starts at this process's priority; then this process (the clients) lowers its
    own by ``client_nice`` (it stays lowered: a benchmark process runs one load)."""
    with Server(isolation=isolation, max_sessions=max(16, clients)) as server:
        if client_nice > 0:
            os.nice(client_nice)
        result = asyncio.run(_run(server.base, clients, seconds, server.credential))
        if not server.alive:
            result.health_failed += 1
        result.server_log = server.log_tail()
    return result


def report(r: LoadResult) -> str:
    lines = [f"{'session':<8} {'tick Hz':>8} {'missed':>7} {'dropped':>8} {'p99 ms':>7} "
             f"{'updates/s':>9} {'lat p50':>8} {'p95':>6} {'holds':>5} priority"]
    ups = r.updates_per_s()
    for s, c, u in zip(r.sessions, r.clients, ups):
        lat = np.asarray(c.latency_ms(r.t0, r.t1) or [math.inf])
        lines.append(f"{s.tab[:6]:<8} {s.tick_hz:>8.1f} {s.missed:>7d} {s.dropped:>8d} "
                     f"{s.jitter_p99_ms:>7.2f} {u:>9.1f} {np.percentile(lat, 50):>8.1f} "
                     f"{np.percentile(lat, 95):>6.1f} {'yes' if s.holds else 'no':>5} "
                     f"{s.priority}")
    held = sum(s.holds for s in r.sessions)
    rt = [s for s in r.sessions if s.priority == "realtime"]
    p99 = max(s.jitter_p99_ms for s in r.sessions)
    lines.append(f"window {r.window_s:.1f} s; server up: {r.server_up} ({r.health_ok} health "
                 f"checks ok, {r.health_failed} failed); sessions holding 1 kHz: {held} of "
                 f"{len(r.sessions)} ({sum(s.holds for s in rt)} of the {len(rt)} realtime); "
                 f"tick p99 (worst) {p99:.2f} ms; missed ticks "
                 f"{sum(s.missed for s in r.sessions)}; dropped {sum(s.dropped for s in r.sessions)}; "
                 f"updates/s/client median {np.median(ups):.1f}")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--clients", type=int, default=8)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--isolation", choices=("process", "thread"), default="process")
    ap.add_argument("--client-nice", type=int, default=CLIENT_NICE,
                    help="the clients' nice value once the server runs [default: %(default)s]")
    ap.add_argument("--need", type=int, default=None,
                    help="sessions that must hold 1 kHz for exit status 0 [default: clients/2]")
    a = ap.parse_args()
    print(f"load: {a.clients} clients, {a.seconds:.0f} s window, loops in a {a.isolation}; "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}", flush=True)
    r = run_load(clients=a.clients, seconds=a.seconds, isolation=a.isolation,
                 client_nice=a.client_nice)
    print(report(r))
    need = a.clients // 2 if a.need is None else a.need
    ok = (r.server_up and all(s.alive and s.error is None for s in r.sessions)
          and sum(s.holds for s in r.sessions) >= need)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
