"""Lease lapses over a participant's network: a browser-like tab behind a delaying proxy.

    python -m benchmarks.network [--seconds 60] [--quick] [--json out.json]

Starts ``iagf-sa serve`` on a loopback port (:class:`benchmarks.load.Server`) and, for each
network profile (one-way delay ± jitter, optional stalls), opens one free-play tab whose
*input websocket* goes through :class:`tests.netproxy.NetProxy` (its viser scene socket and the
researcher's status polls go direct: the figure is about the input lease). The tab sends a
circling stick at 60 Hz like ``web_assets/iagf_input.js`` (with its measured round trip in
``rtt``), and the server's lease lapses are counted from ``/api/sessions/{tab}`` (``stale``
events, deduplicated by the tick that observed them) while it sends.

Figures per profile: stale lease lapses per minute, each attributed to its cause
(:meth:`TabRun.cause`: the emulated network held the input; or the host did — the load
generator did not send, or the proxy wrote late (on a shared 2-core machine either is sometimes
not scheduled for longer than the lease, which a remote browser and a real network would not
do) —; or the server did not read what it was handed);
target 0 network lapses at RTT ≤ 200 ms and jitter < 30 ms without stalls; the input→state round trip p50/p95 the client measured [ms]; the client's longest gap
between two sends [ms]. Printed, never asserted on (``tests/test_network.py`` asserts the
causal facts).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import sys
import time
from dataclasses import dataclass, field

import httpx
import numpy as np
import websockets

from app.web.viser_wire import SUBPROTOCOL, auth_message, camera_message_bytes, free_play_tab
from tests.netproxy import NetProxy

#: (name, one-way delay [s], jitter [s], mean time between stalls [s] or None, stall [s])
PROFILES = (
    ("lan 1 ms", 0.001, 0.0, None, 0.0),
    ("75±15 ms (150 RTT)", 0.075, 0.015, None, 0.0),
    ("100±29 ms (200 RTT)", 0.100, 0.029, None, 0.0),
    ("150±30 ms (300 RTT)", 0.150, 0.030, None, 0.0),
    ("75±15 ms, 300 ms stall / 10 s", 0.075, 0.015, 10.0, 0.3),
)
SEND_HZ = 60.0


@dataclass
class TabRun:
    """What one browser-like tab saw, and the server's lease lapses while it sent."""

    tab: str = ""
    sent: int = 0
    states: int = 0
    rtt_ms: list[float] = field(default_factory=list)
    lapses: dict[float, dict] = field(default_factory=dict)  # observed_at → event
    send_s: float = 0.0
    send_gap_max_ms: float = 0.0  # the client's own longest gap between two sends
    send_times: list[float] = field(default_factory=list)  # perf_counter of each send [s]
    final: dict = field(default_factory=dict)  # the tab's status right after its last input

    def stale_lapses(self) -> list[dict]:
        return [e for e in self.lapses.values() if e["reason"] == "stale"]

    def cause(self, ev: dict, delay_s: float, jitter_s: float,
              delivered: list[tuple[float, float]]) -> str:
        """Why the server saw no input from ``last_input_at`` to ``expired_at`` (one clock: the
        server is a process on this host, and ``perf_counter`` is CLOCK_MONOTONIC for all):

        * ``"client"`` — this client sent nothing that, delayed by ``delay_s ± jitter_s``,
          would have arrived inside the window: the load generator was not scheduled (a remote
          browser's machine is not this one);
        * ``"proxy"`` — else, if a chunk was due inside the window but the proxy wrote it only
          after it: the proxy's thread was not scheduled (the host's doing, not the network's);
        * ``"server"`` — else, if the proxy handed the server a chunk inside the window
          (``delivered``: its (delivery time, lateness) pairs): the server did not read it in time;
        * ``"network"`` — else: the emulated network (its delay, jitter, a stall) held it.
        """
        lo, hi = ev["last_input_at"], ev["expired_at"]
        # the first link of the chain that failed: the client, then the proxy, then the server
        if not any(lo - delay_s + jitter_s < t < hi - delay_s - jitter_s for t in self.send_times):
            return "client"
        if any(lo + 0.002 < t - late < hi <= t for t, late in delivered):
            return "proxy"
        if any(lo + 0.002 < t < hi for t, _ in delivered):
            return "server"
        return "network"


async def drive_tab(base: str, input_base: str, credential: str, *, inputs: int,
                    stall=None, stall_after: int | None = None,
                    during_stall=None) -> TabRun:
    """One free-play tab on ``base`` (``host:port``) whose input socket connects to
    ``input_base``; sends ``inputs`` inputs at 60 Hz, polling the tab's lease events.

    ``stall()`` is called once after ``stall_after`` inputs; ``during_stall(status)`` (async
    or not) is handed each status polled from then on until it returns True."""
    run = TabRun()
    run.tab, key = await asyncio.to_thread(free_play_tab, f"http://{base}")
    headers = {"Authorization": f"Bearer {credential}"}
    async with httpx.AsyncClient(base_url=f"http://{base}", headers=headers, timeout=10) as http, \
            websockets.connect(f"ws://{base}/session/{run.tab}", subprotocols=[SUBPROTOCOL],
                               max_size=None, compression=None) as vws:
        await vws.send(camera_message_bytes())

        async def drain() -> None:
            async for _ in vws:
                pass

        drainer = asyncio.create_task(drain())
        try:
            async with websockets.connect(f"ws://{input_base}/ws/input?tab={run.tab}") as iws:
                await iws.send(auth_message(key))
                hello = json.loads(await iws.recv())
                if hello.get("type") != "hello":
                    raise RuntimeError(f"no hello: {hello}")
                last_seen = -1
                rtt: list[float | None] = [None]

                async def read() -> None:
                    nonlocal last_seen
                    async for raw in iws:
                        m = json.loads(raw)
                        if m.get("type") == "state":
                            run.states += 1
                            if m["seq"] > last_seen and m.get("t", 0) > 0:
                                last_seen = m["seq"]
                                rtt[0] = time.time() * 1e3 - m["t"]
                                run.rtt_ms.append(rtt[0])

                stalled = [False]
                watching = [during_stall is not None]

                async def poll() -> None:
                    while True:
                        r = await http.get(f"/api/sessions/{run.tab}")
                        if r.status_code == 200:
                            st = r.json()
                            for e in st.get("lease_events", []):
                                run.lapses[e["observed_at"]] = e
                            if stalled[0] and watching[0]:
                                done = during_stall(st)
                                if asyncio.iscoroutine(done):
                                    done = await done
                                watching[0] = not done
                        await asyncio.sleep(0.05 if stalled[0] and watching[0] else 0.4)

                reader = asyncio.create_task(read())
                poller = asyncio.create_task(poll())
                t0 = last_send = time.perf_counter()
                period = 1.0 / SEND_HZ
                for seq in range(1, inputs + 1):
                    ph = 2 * math.pi * (time.perf_counter() - t0) / 4.0
                    msg = {"type": "input", "seq": seq, "t": time.time() * 1e3,
                           "v": [0.6 * math.cos(ph), 0.6 * math.sin(ph)], "grasp": False,
                           "device": "gamepad"}
                    if rtt[0] is not None:
                        msg["rtt"] = round(min(max(rtt[0], 0.0), 60_000.0), 1)
                    await iws.send(json.dumps(msg))
                    now = time.perf_counter()
                    run.send_times.append(now)
                    if seq > 1:
                        run.send_gap_max_ms = max(run.send_gap_max_ms, (now - last_send) * 1e3)
                    last_send = now
                    run.sent = seq
                    if stall is not None and seq == stall_after:
                        stall()
                        stalled[0] = True
                    # a fixed-rate schedule (as setInterval): a late send does not shift the rest
                    await asyncio.sleep(max(0.0, t0 + seq * period - time.perf_counter()))
                run.send_s = time.perf_counter() - t0
                # the last polls while the lease is still live (the last input is < 150 ms old)
                st = run.final = (await http.get(f"/api/sessions/{run.tab}")).json()
                for e in st.get("lease_events", []):
                    run.lapses[e["observed_at"]] = e
                poller.cancel()
                reader.cancel()
        finally:
            drainer.cancel()
    return run


def measure(seconds: float, profiles=PROFILES) -> list[dict]:
    """Each profile against one fresh ``iagf-sa serve`` (a new tab each), in order."""
    from benchmarks.load import Server

    out = []
    with Server(isolation="process", max_sessions=4) as server:
        port = int(server.base.rsplit(":", 1)[1])
        for name, delay, jitter, every, stall in profiles:
            with NetProxy(port, delay_s=delay, jitter_s=jitter, stall_every_s=every, stall_s=stall,
                          seed=7) as proxy:
                run = asyncio.run(drive_tab(server.base, f"127.0.0.1:{proxy.port}",
                                            server.credential, inputs=int(seconds * SEND_HZ)))
                stalls = proxy.stalls
                delivered = list(proxy.delivered_up)
            rtt = np.asarray(run.rtt_ms or [math.nan])
            minutes = run.send_s / 60.0
            stale = run.stale_lapses()
            causes = [run.cause(e, delay, jitter, delivered) for e in stale]
            by = {c: causes.count(c) for c in ("network", "client", "proxy", "server")}
            out.append({"profile": name, "one_way_ms": delay * 1e3, "jitter_ms": jitter * 1e3,
                        "stalls": stalls, "sent": run.sent, "seconds": run.send_s,
                        "stale_lapses": len(stale), "lapses_by_cause": by,
                        "lapses_per_min": len(stale) / minutes if minutes else math.nan,
                        "network_lapses_per_min": by["network"] / minutes if minutes else math.nan,
                        "rtt_p50_ms": float(np.percentile(rtt, 50)),
                        "rtt_p95_ms": float(np.percentile(rtt, 95)),
                        "client_send_gap_max_ms": run.send_gap_max_ms,
                        "stale_events": stale})
            r = out[-1]
            print(f"{name:<32} sent {r['sent']:>5}  stalls {stalls:>2}  stale lapses {r['stale_lapses']:>3} "
                  f"({r['lapses_per_min']:.2f}/min; by cause {by})  rtt p50 {r['rtt_p50_ms']:.0f} ms  "
                  f"p95 {r['rtt_p95_ms']:.0f} ms  client send gap max {run.send_gap_max_ms:.0f} ms", flush=True)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="per profile [default: %(default)s]")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    print(f"network: {a.seconds:.0f} s per profile, input socket through a loopback proxy", flush=True)
    res = {"seconds": a.seconds, "profiles": measure(a.seconds)}
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
