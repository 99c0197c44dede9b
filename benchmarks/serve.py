"""Benchmark of the browser app's server: 1 and 4 concurrent clients on loopback.

    python -m benchmarks.serve [--seconds 10] [--clients 1 4] [--repeat 3]

Starts ``iagf-sa serve`` as a subprocess on a free port, then for each client count opens that
many tabs' worth of connections — a headless viser client through our proxy (it speaks viser's
wire protocol, :mod:`app.web.viser_wire`) and an input websocket sending a circling stick at
60 Hz — and prints, per client count:

* scene updates per second per client (frames carrying the pose of ``panda_link7``),
* input-to-state latency p50 / p95 [ms]: from sending an input to receiving the first live
  state message whose sequence number covers it (the loop applied it: its own echo, or a later
  input's, or the state sent with a scene frame) — every input sent in the window is counted
  (those a tab sends while its session is still starting are not steady state),
* the control loop's tick jitter p50 / p99 / max [ms] and missed ticks (the server's own counts),
* the machine's own stalls over the same run (:mod:`benchmarks.hostprobe`): a VM whose host
  holds every process for > 10 ms makes the loop miss ticks that no code of ours can keep.
* where the CPU goes over the same window (Linux ``/proc``): the server process's CPU [% of a
  core] and per scene update delivered [µs], split by its threads (the sessions' publishers
  ``pub-…``, receivers ``recv-…`` and forwarders ``fwd-…``, viser's event loop ``viser``, the
  server's event loop — HTTP, the viser proxy, the input websockets — and the rest; threads
  are named in the OS by :func:`app.session.priority.name_os_thread`), the loop processes' CPU, and the
  bytes per scene frame on the wire.

Each figure is printed with its target and the CPU model; with ``--repeat N`` each
client count runs N times and the medians are reported (a shared machine is noisy: the
end-to-end figures are judged on medians, the CPU figures say where the time goes).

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


#: The served targets, per figure: (text, test).
TARGETS = {
    "updates": ("≥ 30/s", lambda v: v >= 30.0),
    "p95": ("≤ 30 ms", lambda v: v <= 30.0),
    "missed_1": ("0", lambda v: v == 0),
    "jitter_p99_1": ("< 1 ms", lambda v: v < 1.0),
    "rss_per_session": ("≤ 300 MB", lambda v: v <= 300.0),
}

#: How long the server may take to listen [s] (it settles its heap first; longer on a busy host).
START_TIMEOUT_S = 180.0

TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def _cpu_s(stat_path: str) -> float:
    """utime + stime [s] from a /proc stat file (0 when it is gone)."""
    try:
        with open(stat_path) as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / TCK
    except (OSError, IndexError, ValueError):
        return 0.0


def _thread_group(pid: int, tid: int) -> str:
    """A server thread's group by its OS name (``app.session.priority.name_os_thread``)."""
    if tid == pid:
        return "event loop (HTTP, proxy, input)"
    try:
        with open(f"/proc/{pid}/task/{tid}/comm") as f:
            name = f.read().strip()
    except OSError:
        return "other"
    for prefix, group in (("pub-", "publishers"), ("recv-", "receivers"), ("fwd-", "forwarders"),
                          ("viser", "viser (encode + send)"), ("loop-", "loops (thread)")):
        if name.startswith(prefix):
            return group
    return "other"


def cpu_sample(pid: int) -> dict:
    """CPU [s] so far of the server ``pid`` by thread group, and of each loop process."""
    threads: dict[int, tuple[str, float]] = {}
    try:
        tids = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
    except OSError:
        tids = []
    for tid in tids:
        threads[tid] = (_thread_group(pid, tid), _cpu_s(f"/proc/{pid}/task/{tid}/stat"))
    loops = {p: _cpu_s(f"/proc/{p}/stat") for p in _loop_pids(pid)}
    return {"server": _cpu_s(f"/proc/{pid}/stat"), "threads": threads, "loops": loops,
            "t": time.perf_counter()}


def _loop_pids(pid: int) -> list[int]:
    """The server's grandchildren: the loop processes the fork server forked."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
                children.setdefault(ppid, []).append(int(entry))
            except (OSError, IndexError, ValueError):
                pass
    return [g for c in children.get(pid, []) for g in children.get(c, [])]


def cpu_window(a: dict, b: dict, updates: int) -> dict:
    """CPU over the window between samples ``a`` and ``b``: % of a core and µs per update."""
    dt = b["t"] - a["t"]
    per = max(1, updates)
    groups: dict[str, float] = {}
    for tid, (g, v) in b["threads"].items():  # threads that ended meanwhile are left out
        groups[g] = groups.get(g, 0.0) + v - a["threads"].get(tid, (g, 0.0))[1]
    loops = [b["loops"][p] - a["loops"][p] for p in b["loops"] if p in a["loops"]]
    server = b["server"] - a["server"]
    return {
        "server_core_pct": 100 * server / dt, "server_us_per_update": 1e6 * server / per,
        "threads_core_pct": {g: 100 * v / dt for g, v in sorted(groups.items(), key=lambda kv: -kv[1])},
        "threads_us_per_update": {g: 1e6 * v / per for g, v in groups.items()},
        "loop_core_pct": [100 * v / dt for v in loops],
        "updates_in_window": updates, "window_s": dt,
    }


async def one_client(base: str, seconds: float, out: dict, delay: float = 0.0,
                     live: list | None = None) -> None:
    """One tab (``benchmarks.load``'s client: viser through the proxy + a 60 Hz input stream),
    measured for ``seconds`` after its first state and one more second; its stats are appended
    to ``live`` at once (for the CPU window)."""
    st = ClientStats(secrets.token_urlsafe(16))
    if live is not None:
        live.append(st)
    stop = asyncio.Event()
    task = asyncio.create_task(_client(base, stop, st, delay))
    while st.states == 0 and not task.done():  # wait for the first state (scene built)
        await asyncio.sleep(0.05)
    await asyncio.sleep(1.0)
    t0 = time.perf_counter()
    await asyncio.sleep(seconds)
    elapsed = time.perf_counter() - t0
    stop.set()
    try:
        await task
    except Exception as exc:  # noqa: BLE001 - e.g. its session ended on an overloaded host
        st.errors.append(f"client failed: {exc!r}")
    out[st.tab] = {"ups": sum(u >= t0 for u in st.updates) / elapsed,
                   "lat": st.latency_ms(t0, t0 + elapsed), "errors": list(st.errors)}


async def run(base: str, n: int, seconds: float, rss=None, pid: int | None = None) -> dict:
    """One measurement with ``n`` clients, the machine's own stalls probed alongside."""
    probe = HostProbe.start()
    try:
        result = await _run(base, n, seconds, rss, pid)
    finally:
        host = summary(probe.stop())
    return {**result, "host": host}


async def _run(base: str, n: int, seconds: float, rss, pid: int | None) -> dict:
    out: dict = {}
    stats: list[ClientStats] = []
    async with httpx.AsyncClient(base_url=f"http://{base}", headers=RESEARCHER) as http:
        tasks = [asyncio.create_task(one_client(base, seconds, out, delay=0.5 * i, live=stats))
                 for i in range(n)]
        while len((await http.get("/api/sessions")).json()["live"]) < n:
            await asyncio.sleep(0.2)
        while sum(st.states > 0 for st in stats) < n:  # every scene built, states flowing
            await asyncio.sleep(0.1)
        await asyncio.sleep(1.0)
        a = cpu_sample(pid) if pid else None
        u0 = sum(len(st.updates) for st in stats)
        f0 = [(st.frames, st.frame_bytes) for st in stats]
        await asyncio.sleep(seconds * 0.4)
        rss_mb = rss() if rss else None
        await asyncio.sleep(seconds * 0.4)
        b = cpu_sample(pid) if pid else None
        cpu = cpu_window(a, b, sum(len(st.updates) for st in stats) - u0) if a and b else None
        frames = sum(st.frames - n0 for st, (n0, _) in zip(stats, f0))
        sent = sum(st.frame_bytes - b0 for st, (_, b0) in zip(stats, f0))
        if cpu is not None:
            cpu["bytes_per_frame"] = sent / max(1, frames)  # in the window: no initial scene
        live = (await http.get("/api/sessions")).json()["live"]  # before any client ends
        await asyncio.gather(*tasks)
    ticks = [s for s in live if s["id"] in out]
    return {"clients": out, "sessions": ticks, "rss_mb": rss_mb, "cpu": cpu}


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


def figures(r: dict, n: int) -> dict:
    """The figures of one run (what the JSON and the table hold)."""
    ups = [c["ups"] for c in r["clients"].values()]
    lat = np.concatenate([c["lat"] for c in r["clients"].values()] or [[np.nan]])
    ss = r["sessions"]
    cpu = r.get("cpu") or {}
    return {
        "clients": n, "updates_per_s_median": float(np.median(ups)),
        "updates_per_s_min": float(min(ups)),
        "latency_p50_ms": float(np.percentile(lat, 50)),
        "latency_p95_ms": float(np.percentile(lat, 95)),
        "tick_jitter_p50_ms": float(np.median([s["tick_jitter_p50_s"] for s in ss]) * 1e3),
        "tick_jitter_p99_ms": float(max(s["tick_jitter_p99_s"] for s in ss) * 1e3),
        "tick_jitter_max_ms": float(max(s["tick_jitter_max_s"] for s in ss) * 1e3),
        "missed_ticks": int(sum(s["missed_ticks"] for s in ss)),
        "dropped_ticks": int(sum(s["dropped_ticks"] for s in ss)),
        "ticks": int(sum(s["ticks"] for s in ss)), "rss_mb": r.get("rss_mb"),
        "bytes_per_frame": cpu.get("bytes_per_frame"),
        "server_core_pct": cpu.get("server_core_pct"),
        "server_us_per_update": cpu.get("server_us_per_update"),
        "server_threads_us_per_update": cpu.get("threads_us_per_update"),
        "loop_core_pct": cpu.get("loop_core_pct"),
        **r["host"],
    }


def median_run(runs: list[dict]) -> dict:
    """The medians of repeated runs of one client count (per figure; lists and dicts too)."""
    out: dict = {"repeats": len(runs)}
    for k, v in runs[0].items():
        vals = [r[k] for r in runs if r.get(k) is not None]
        if not vals:
            out[k] = None
        elif isinstance(v, dict):
            out[k] = {g: float(np.median([x.get(g, 0.0) for x in vals])) for g in v}
        elif isinstance(v, list):
            out[k] = float(np.median([np.median(x) for x in vals if x]))
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            m = float(np.median(vals))
            out[k] = int(round(m)) if isinstance(v, int) else m
        else:
            out[k] = v
    return out


def _verdict(key: str, value: float) -> str:
    text, ok = TARGETS[key]
    return f"(target {text}: {'met' if ok(value) else 'MISSED'})"


def print_targets(res: dict) -> None:
    """Each served figure next to its target (medians over the repeats)."""
    print(f"\nagainst the targets, median of {res['repeat']} run(s) each, "
          f"CPU {res['cpu_model']}:")
    for r in res["runs"]:
        n = r["clients"]
        print(f"  {n} session(s): scene updates/s per client {r['updates_per_s_median']:.1f} "
              f"(min {r['updates_per_s_min']:.1f}) {_verdict('updates', r['updates_per_s_min'])}; "
              f"input→state p95 {r['latency_p95_ms']:.1f} ms {_verdict('p95', r['latency_p95_ms'])}"
              f" (p50 {r['latency_p50_ms']:.1f} ms)")
        if n == 1:
            print(f"    missed ticks {r['missed_ticks']} {_verdict('missed_1', r['missed_ticks'])}; "
                  f"tick jitter p99 {r['tick_jitter_p99_ms']:.2f} ms "
                  f"{_verdict('jitter_p99_1', r['tick_jitter_p99_ms'])}")
        else:
            frac = (r["missed_ticks"] + r["dropped_ticks"]) / max(1, r["ticks"])
            print(f"    missed + dropped ticks {100 * frac:.2f} % of {r['ticks']}")
        if r.get("rss_mb") is not None and n > 1:
            per = (r["rss_mb"] - res["rss_idle_mb"]) / n
            print(f"    RSS per served session {per:.0f} MB {_verdict('rss_per_session', per)}")
        if r.get("server_core_pct") is not None:
            th = r["server_threads_us_per_update"] or {}
            print(f"    where the CPU goes: server process {r['server_core_pct']:.0f} % of a core, "
                  f"{r['server_us_per_update']:.0f} µs per scene update: "
                  + ", ".join(f"{g} {v:.0f}" for g, v in sorted(th.items(), key=lambda kv: -kv[1])
                              if v >= 1)
                  + f"; each loop process {r['loop_core_pct']:.0f} % of a core; "
                  f"{r['bytes_per_frame']:.0f} bytes per scene frame")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--clients", type=int, nargs="+", default=[1, 4])
    ap.add_argument("--repeat", type=int, default=1,
                    help="runs per client count; the medians are reported [default: %(default)s]")
    ap.add_argument("--isolation", choices=("process", "thread"), default="process",
                    help="where the sessions' loops run (iagf-sa serve --isolation)")
    ap.add_argument("--json", default=None, help="write the figures to this JSON file")
    ap.add_argument("--client-nice", type=int, default=CLIENT_NICE,
                    help="the clients' nice value once the server runs (remote browsers take none "
                         "of the server's CPU) [default: %(default)s]")
    a = ap.parse_args(argv)
    if a.repeat < 1:
        ap.error(f"--repeat must be >= 1, got {a.repeat}")
    from benchmarks.tick import cpu_model

    results: dict = {"seconds": a.seconds, "isolation": a.isolation, "runs": [],
                     "repeat": a.repeat, "cpu_model": cpu_model(), "cpus": os.cpu_count(),
                     "load_average_start": os.getloadavg()[0], "repeats": []}
    port = free_port()
    env = dict(os.environ, PYTHONPATH=os.getcwd(), IAGF_SA_RESEARCHER_TOKEN=CREDENTIAL)
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "serve", "--port", str(port),
                             "--log-level", "warning", "--isolation", a.isolation], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        base = f"127.0.0.1:{port}"
        deadline = time.monotonic() + START_TIMEOUT_S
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
              f"loops in a {a.isolation}; CPU {results['cpu_model']} ({os.cpu_count()} logical), "
              f"load average {results['load_average_start']:.2f}")
        print(f"{'clients':>7} {'updates/s/client':>17} {'latency p50':>12} {'p95':>8} "
              f"{'tick jitter p50':>16} {'p99':>8} {'max':>8} {'missed':>8} {'dropped':>8} {'ticks':>8}"
              f" {'host stalls >10 ms':>19} {'max':>8} {'server CPU':>11} {'µs/update':>10}")
        for n in a.clients:
            runs = []
            for _ in range(a.repeat):
                r = asyncio.run(run(base, n, a.seconds, rss=lambda: tree_rss_mb(proc.pid),
                                    pid=proc.pid))
                f = figures(r, n)
                runs.append(f)
                cpu = (f"{f['server_core_pct']:>9.0f} % {f['server_us_per_update']:>10.0f}"
                       if f["server_core_pct"] is not None else "")
                print(f"{n:>7} {f['updates_per_s_median']:>13.1f} (min {f['updates_per_s_min']:.0f}) "
                      f"{f['latency_p50_ms']:>7.1f} ms {f['latency_p95_ms']:>5.1f} ms "
                      f"{f['tick_jitter_p50_ms']:>12.3f} ms {f['tick_jitter_p99_ms']:>5.2f} ms "
                      f"{f['tick_jitter_max_ms']:>5.1f} ms {f['missed_ticks']:>8d} "
                      f"{f['dropped_ticks']:>8d} {f['ticks']:>8d}"
                      f" {f['host_stalls_over_10ms']:>19d} {f['host_stall_max_ms']:>5.1f} ms {cpu}",
                      flush=True)
                time.sleep(2.0)
            results["repeats"].append(runs)
            results["runs"].append(median_run(runs))
        results["load_average_end"] = os.getloadavg()[0]
        print_targets(results)
        if a.json:
            with open(a.json, "w") as f:
                json.dump(results, f, indent=2)
    finally:
        proc.terminate()
        proc.wait(timeout=20)
    return 0


if __name__ == "__main__":
    sys.exit(main())
