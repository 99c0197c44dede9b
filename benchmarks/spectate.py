"""Benchmark of live spectating: one participant's session with 0 and with 2 spectators.

    python -m benchmarks.spectate [--seconds 10] [--spectators 2] [--json FILE]

Starts ``iagf-sa serve`` in study mode (a fresh SQLite study, analytic policies, free play
opened) as a subprocess on a free loopback port. One participant tab — a headless viser client
through the proxy and an input websocket sending a circling stick at 60 Hz
(``benchmarks.load``'s client) — runs throughout. Two windows of ``--seconds`` each are
measured: first with no spectator, then after ``--spectators`` researchers opened the session's
read-only live view (``POST /study/api/researcher/live/{id}/spectate``, headless viser clients
reading every frame). Per window:

* the session's loop: ticks and missed ticks in the window (counter deltas of
  ``/api/sessions``), tick jitter p99 / max [ms] as the loop last reported them;
* the participant's scene rate: frames carrying ``panda_link7``'s pose per second, as the
  participant's client received them, and the session's own publish rate;
* each spectator's scene rate (frames carrying the same pose per second).

Loopback, headless clients, this process at a lower priority (the browsers are remote); the
figures are printed and written as JSON, never asserted (a shared 2-core machine varies).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import secrets
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import websockets

from app.web.viser_wire import SUBPROTOCOL, camera_message_bytes, frame_names
from benchmarks.load import CLIENT_NICE, WATCH, ClientStats, _client, free_port

CREDENTIAL = secrets.token_urlsafe(24)
RESEARCHER = {"Authorization": f"Bearer {CREDENTIAL}"}


async def _spectator(ws_url: str, stop: asyncio.Event, updates: list[float]) -> None:
    async with websockets.connect(ws_url, subprotocols=[SUBPROTOCOL], max_size=None,
                                  compression=None) as ws:
        await ws.send(camera_message_bytes())
        while not stop.is_set():
            try:
                f = await asyncio.wait_for(ws.recv(), 0.2)
            except TimeoutError:
                continue
            if isinstance(f, bytes) and WATCH in frame_names(f):
                updates.append(time.perf_counter())


def _window(before: dict, after: dict, participant: list[float], t0: float, t1: float,
            spectators: list[list[float]]) -> dict:
    dt = t1 - t0
    rate = lambda ups: sum(t0 <= u <= t1 for u in ups) / dt  # noqa: E731
    return {
        "seconds": dt,
        "ticks": after["ticks"] - before["ticks"],
        "missed_ticks": after["missed_ticks"] - before["missed_ticks"],
        "dropped_ticks": after["dropped_ticks"] - before["dropped_ticks"],
        "tick_jitter_p99_ms": after["tick_jitter_p99_s"] * 1e3,
        "tick_jitter_max_ms": after["tick_jitter_max_s"] * 1e3,
        "participant_updates_per_s": rate(participant),
        "session_publish_hz": after["publish_hz"],
        "spectators": after.get("spectators", 0),
        "spectator_updates_per_s": [rate(s) for s in spectators],
    }


async def measure(base: str, seconds: float, n_spectators: int) -> dict:
    st = ClientStats(secrets.token_urlsafe(16))
    stop = asyncio.Event()
    client = asyncio.create_task(_client(base, stop, st, 0.0))
    async with httpx.AsyncClient(base_url=f"http://{base}", headers=RESEARCHER, timeout=30) as http:
        while st.states == 0 and not client.done():  # the participant's scene is built
            await asyncio.sleep(0.05)
        if client.done():
            await client  # raises what went wrong
        await asyncio.sleep(2.0)

        async def status() -> dict:
            return (await http.get(f"/api/sessions/{st.tab}")).json()

        b0, t0 = await status(), time.perf_counter()
        await asyncio.sleep(seconds)
        a0, t1 = await status(), time.perf_counter()
        alone = _window(b0, a0, st.updates, t0, t1, [])

        spec_updates: list[list[float]] = [[] for _ in range(n_spectators)]
        spec_stop = asyncio.Event()
        specs = []
        for ups in spec_updates:
            r = await http.post(f"/study/api/researcher/live/{st.tab}/spectate")
            r.raise_for_status()
            specs.append(asyncio.create_task(
                _spectator(f"ws://{base}{r.json()['url']}", spec_stop, ups)))
        deadline = time.monotonic() + 60
        while not all(spec_updates) and time.monotonic() < deadline:
            await asyncio.sleep(0.1)
        await asyncio.sleep(2.0)
        b1, t2 = await status(), time.perf_counter()
        await asyncio.sleep(seconds)
        a1, t3 = await status(), time.perf_counter()
        watched = _window(b1, a1, st.updates, t2, t3, spec_updates)
        spec_stop.set()
        stop.set()
        await asyncio.gather(client, *specs, return_exceptions=True)
    return {"spectators_0": alone, f"spectators_{n_spectators}": watched,
            "participant_errors": st.errors[:5]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="length of each window [s]")
    ap.add_argument("--spectators", type=int, default=2)
    ap.add_argument("--json", default=None, help="write the figures to this JSON file")
    ap.add_argument("--client-nice", type=int, default=CLIENT_NICE)
    a = ap.parse_args(argv)
    port = free_port()
    with tempfile.TemporaryDirectory() as tmp:
        tok = Path(tmp) / "token"
        tok.write_text(CREDENTIAL)
        env = dict(os.environ, PYTHONPATH=os.getcwd())
        proc = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "serve", "--port", str(port), "--log-level", "warning",
             "--db", str(Path(tmp) / "study.sqlite"), "--study-out", str(Path(tmp) / "out"),
             "--researcher-token-file", str(tok), "--policy", "analytic", "--free-play"],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        base = f"127.0.0.1:{port}"
        try:
            deadline = time.monotonic() + 120
            while True:
                try:
                    if httpx.get(f"http://{base}/healthz", timeout=2).status_code == 200:
                        break
                except httpx.HTTPError:
                    pass
                if proc.poll() is not None or time.monotonic() > deadline:
                    print("the server did not start", file=sys.stderr)
                    return 1
                time.sleep(0.2)
            if a.client_nice:
                os.nice(a.client_nice)
            res = asyncio.run(measure(base, a.seconds, a.spectators))
        finally:
            proc.terminate()
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                proc.kill()
    res["seconds"] = a.seconds
    res["loadavg_end"] = os.getloadavg()  # 2 cores: above 1, other jobs shared the machine
    print(f"live spectating, one participant session, {a.seconds:.0f} s per window (loopback):")
    for key in ("spectators_0", f"spectators_{a.spectators}"):
        w = res[key]
        spec = ", ".join(f"{u:.1f}" for u in w["spectator_updates_per_s"]) or "—"
        print(f"  {key.replace('_', ' ')}: ticks {w['ticks']}, missed {w['missed_ticks']}, "
              f"dropped {w['dropped_ticks']}, jitter p99 {w['tick_jitter_p99_ms']:.3f} ms "
              f"(max {w['tick_jitter_max_ms']:.2f}); participant scene "
              f"{w['participant_updates_per_s']:.1f}/s (publish {w['session_publish_hz']:.1f} Hz); "
              f"spectators' scenes {spec}/s")
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
