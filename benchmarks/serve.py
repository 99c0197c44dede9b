"""Benchmark of the browser app's server: 1 and 4 concurrent clients on loopback.

    python -m benchmarks.serve [--seconds 10] [--clients 1 4]

Starts ``iagf-sa serve`` as a subprocess on a free port, then for each client count opens that
many tabs' worth of connections — a headless viser client through our proxy (it speaks viser's
wire protocol, :mod:`app.viser_wire`) and an input websocket sending a circling stick at
60 Hz — and prints, per client count:

* scene updates per second per client (frames carrying the pose of ``panda_link7``),
* input-to-state latency p50 / p95 [ms]: from sending an input to receiving the first live
  state message whose sequence number covers it (the loop applied it: its own echo, or a later
  input's, or the state sent with a scene frame) — every input sent in the window is counted
  (those a tab sends while its session is still starting are not steady state),
* the control loop's tick jitter p50 / p99 / max [ms] and missed ticks (the server's own counts),
* the machine's own stalls over the same run (:mod:`benchmarks.hostprobe`): a VM whose host
  holds every process for > 10 ms makes the loop miss ticks that no code of ours can keep.

Once the server runs, this process (the clients) lowers its priority by ``--client-nice``, as
``benchmarks.load`` does: the participants' browsers are remote and take none of the server's CPU.

Loopback only, no browser rendering: this measures the server, not WebGL.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import secrets
import subprocess
import sys
import time

import httpx
import numpy as np

from benchmarks.hostprobe import HostProbe, summary
from benchmarks.load import CLIENT_NICE, ClientStats, _client, free_port

#: The researcher credential the benchmark's server gets (its /api/sessions is researcher-only).
CREDENTIAL = secrets.token_urlsafe(24)
RESEARCHER = {"Authorization": f"Bearer {CREDENTIAL}"}


async def one_client(base: str, seconds: float, out: dict, delay: float = 0.0) -> None:
    """One tab (``benchmarks.load``'s client: viser through the proxy + a 60 Hz input stream),
    measured for ``seconds`` after its first state and one more second."""
    st = ClientStats(secrets.token_urlsafe(16))
    stop = asyncio.Event()
    task = asyncio.create_task(_client(base, stop, st, delay))
    while st.states == 0 and not task.done():  # wait for the first state (scene built)
        await asyncio.sleep(0.05)
    await asyncio.sleep(1.0)
    t0 = time.perf_counter()
    await asyncio.sleep(seconds)
    elapsed = time.perf_counter() - t0
    stop.set()
    await task
    out[st.tab] = {"ups": sum(u >= t0 for u in st.updates) / elapsed,
                   "lat": st.latency_ms(t0, t0 + elapsed)}


async def run(base: str, n: int, seconds: float, rss=None) -> dict:
    """One measurement with ``n`` clients, the machine's own stalls probed alongside."""
    probe = HostProbe.start()
    try:
        result = await _run(base, n, seconds, rss)
    finally:
        host = summary(probe.stop())
    return {**result, "host": host}


async def _run(base: str, n: int, seconds: float, rss) -> dict:
    out: dict = {}
    async with httpx.AsyncClient(base_url=f"http://{base}", headers=RESEARCHER) as http:
        tasks = [asyncio.create_task(one_client(base, seconds, out, delay=0.5 * i))
                 for i in range(n)]
        while len((await http.get("/api/sessions")).json()["live"]) < n:
            await asyncio.sleep(0.2)
        await asyncio.sleep(seconds * 0.5)
        rss_mb = rss() if rss else None
        await asyncio.sleep(seconds * 0.3 + 2.5)
        live = (await http.get("/api/sessions")).json()["live"]
        await asyncio.gather(*tasks)
    ticks = [s for s in live if s["id"] in out]
    return {"clients": out, "sessions": ticks, "rss_mb": rss_mb}


def tree_rss_mb(pid: int) -> float:
    """Resident memory [MB] of ``pid`` and all its descendants (Linux /proc)."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
                children.setdefault(ppid, []).append(int(entry))
            except (OSError, IndexError, ValueError):
                pass
    total, todo = 0, [pid]
    while todo:
        p = todo.pop()
        todo.extend(children.get(p, []))
        try:
            with open(f"/proc/{p}/status") as f:
                total += next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))
        except (OSError, StopIteration):
            pass
    return total / 1024.0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--clients", type=int, nargs="+", default=[1, 4])
    ap.add_argument("--isolation", choices=("process", "thread"), default="process",
                    help="where the sessions' loops run (iagf-sa serve --isolation)")
    ap.add_argument("--json", default=None, help="write the figures to this JSON file")
    ap.add_argument("--client-nice", type=int, default=CLIENT_NICE,
                    help="the clients' nice value once the server runs (remote browsers take none "
                         "of the server's CPU) [default: %(default)s]")
    a = ap.parse_args(argv)
    results: dict = {"seconds": a.seconds, "isolation": a.isolation, "runs": []}
    port = free_port()
    env = dict(os.environ, PYTHONPATH=os.getcwd(), IAGF_SA_RESEARCHER_TOKEN=CREDENTIAL)
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "serve", "--port", str(port),
                             "--log-level", "warning", "--isolation", a.isolation], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        base = f"127.0.0.1:{port}"
        deadline = time.monotonic() + 60
        while True:
            try:
                if httpx.get(f"http://{base}/healthz").status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError("server did not start")
            time.sleep(0.2)
        time.sleep(1.0)
        if a.client_nice > 0:  # the server started at the caller's priority; the clients yield to it
            os.nice(a.client_nice)
        results["client_nice"] = a.client_nice
        results["rss_idle_mb"] = tree_rss_mb(proc.pid)
        print(f"iagf-sa serve on {base}; {a.seconds:.0f} s per run; loopback, headless clients; "
              f"loops in a {a.isolation}")
        print(f"{'clients':>7} {'updates/s/client':>17} {'latency p50':>12} {'p95':>8} "
              f"{'tick jitter p50':>16} {'p99':>8} {'max':>8} {'missed':>8} {'dropped':>8} {'ticks':>8}"
              f" {'host stalls >10 ms':>19} {'max':>8}")
        for n in a.clients:
            r = asyncio.run(run(base, n, a.seconds, rss=lambda: tree_rss_mb(proc.pid)))
            ups = [c["ups"] for c in r["clients"].values()]
            lat = np.concatenate([c["lat"] for c in r["clients"].values()] or [[np.nan]])
            ss = r["sessions"]
            j50 = np.median([s["tick_jitter_p50_s"] for s in ss]) * 1e3
            j99 = max(s["tick_jitter_p99_s"] for s in ss) * 1e3
            jmax = max(s["tick_jitter_max_s"] for s in ss) * 1e3  # the latest tick of the ring
            missed = sum(s["missed_ticks"] for s in ss)
            ticks = sum(s["ticks"] for s in ss)
            dropped = sum(s["dropped_ticks"] for s in ss)
            print(f"{n:>7} {np.median(ups):>13.1f} (min {min(ups):.0f}) "
                  f"{np.percentile(lat, 50):>7.1f} ms {np.percentile(lat, 95):>5.1f} ms "
                  f"{j50:>12.3f} ms {j99:>5.2f} ms {jmax:>5.1f} ms {missed:>8d} {dropped:>8d} {ticks:>8d}"
                  f" {r['host']['host_stalls_over_10ms']:>19d} {r['host']['host_stall_max_ms']:>5.1f} ms")
            results["runs"].append({
                "clients": n, "updates_per_s_median": float(np.median(ups)), "updates_per_s_min": float(min(ups)),
                "latency_p50_ms": float(np.percentile(lat, 50)), "latency_p95_ms": float(np.percentile(lat, 95)),
                "tick_jitter_p50_ms": float(j50), "tick_jitter_p99_ms": float(j99),
                "tick_jitter_max_ms": float(jmax), "missed_ticks": int(missed),
                "dropped_ticks": int(dropped), "ticks": int(ticks), "rss_mb": r.get("rss_mb"),
                **r["host"],
            })
            time.sleep(2.0)
        if a.json:
            with open(a.json, "w") as f:
                json.dump(results, f, indent=2)
    finally:
        proc.terminate()
        proc.wait(timeout=20)
    return 0


if __name__ == "__main__":
    sys.exit(main())
