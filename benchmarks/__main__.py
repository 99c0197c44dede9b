"""``make bench``: every benchmark under ``benchmarks/``, one table, one JSON file.

    python -m benchmarks [--quick] [--json runs/bench.json] [--skip NAME ...]

Runs each benchmark in its own subprocess with a time limit (a benchmark that fails or runs
out of time is reported as such; the peer never fails the run), then prints one table — each
figure next to its target with met / missed — and writes all raw figures to one JSON
file. Full mode takes about 8–10 minutes on the 2-core machine, ``--quick`` about 3.

Machines of this kind differ by 2× and more, so the CPU model is printed, and every time of a
tick is shown next to its ratio to the physics floor (the bare ``mj_step1 + mj_step2`` of the
same scene measured in the same run, column ``× floor``); targets on the tick are judged on that
ratio, not on the absolute time (figures and machines: ``benchmarks/README.md``).

Clocks: tick parts use ``perf_counter`` medians; the headless real-time factor is judged on the
process's CPU time (= one core's time, robust to other jobs on a shared machine) and its wall
time is shown beside it. The machine's load average at the start and end is recorded: served
figures (jitter, latency) are only meaningful on an otherwise idle machine.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: name → (module args full, module args quick, timeout full [s], timeout quick [s])
PLAN: dict[str, tuple[list[str], list[str], float, float]] = {
    "tick": (["benchmarks.tick", "--ticks", "5000", "--decisions", "300"],
             ["benchmarks.tick", "--ticks", "2000", "--decisions", "100"], 120, 60),
    "headless": (["benchmarks.headless", "--repeats", "2"],
                 ["benchmarks.headless", "--repeats", "1", "--policies", "act"], 240, 120),
    "memory": (["benchmarks.memory"], ["benchmarks.memory"], 90, 90),
    "serve1": (["benchmarks.serve", "--clients", "1", "--seconds", "60"],
               ["benchmarks.serve", "--clients", "1", "--seconds", "10"], 150, 60),
    "serve4": (["benchmarks.serve", "--clients", "4", "--seconds", "20"],
               ["benchmarks.serve", "--clients", "4", "--seconds", "8"], 120, 60),
    "sweep": (["benchmarks.headless", "--policies", "--sweep"],
              ["benchmarks.headless", "--policies", "--sweep", "--sweep-participants", "2"], 600, 180),
    "spectate": (["benchmarks.spectate", "--seconds", "15"],
                 ["benchmarks.spectate", "--seconds", "6"], 150, 90),
    "network": (["benchmarks.network", "--seconds", "60"], ["benchmarks.network", "--seconds", "12"],
                480, 150),
    "overlay3d": (["benchmarks.overlay3d", "--updates", "300"],
                  ["benchmarks.overlay3d", "--updates", "120"], 240, 120),
    "peer": (["benchmarks.peer_robosuite"],
             ["benchmarks.peer_robosuite", "--seconds", "5", "--peer-seconds", "5", "--rounds", "3"], 600, 400),
}


def _run(name: str, args: list[str], timeout: float, tmp: Path) -> dict:
    out = tmp / f"{name}.json"
    env = dict(os.environ, PYTHONPATH=os.getcwd(), OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    t0 = time.perf_counter()
    try:
        p = subprocess.run([sys.executable, "-m", *args, "--json", str(out)], env=env, timeout=timeout,
                           capture_output=True, text=True)
    except subprocess.TimeoutExpired as exc:
        return {"error": f"did not finish within {timeout:.0f} s", "stdout": (exc.stdout or b"")[-2000:].decode(errors="replace")
                if isinstance(exc.stdout, bytes) else (exc.stdout or "")[-2000:]}
    wall = time.perf_counter() - t0
    sys.stdout.write(p.stdout)
    if p.returncode != 0 or not out.exists():
        return {"error": f"exit status {p.returncode}", "stderr": p.stderr[-3000:], "wall_s": wall}
    r = json.loads(out.read_text())
    r["bench_wall_s"] = wall
    return r


def _row(rows: list, figure: str, value, unit: str, target: str, ok: bool | None, ratio: float | None = None) -> None:
    """One summary row; ``ratio``: the value as a multiple of the physics floor of its run."""
    rows.append((figure, value, unit, ratio, target, "met" if ok is True else "MISSED" if ok is False else "—"))


def _fmt(v) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, str):
        return v
    if isinstance(v, int):
        return str(v)
    return f"{v:.3g}" if abs(v) < 100 else f"{v:.0f}"


def table(res: dict) -> list[tuple]:
    """The summary rows (figure, value, unit, target, met/missed)."""
    rows: list[tuple] = []
    t = res.get("tick", {})
    if "amortized_per_tick" in t:
        a = t["amortized_per_tick"]
        floor = a["physics_us"]
        for k, label in (("physics_us", "tick: physics (mj_step1+2), the floor"),
                         ("controller_us", "tick: controller (checks+OSC)"),
                         ("kinematics_us", "tick: kinematics m(q), amortized"), ("field_us", "tick: field, amortized"),
                         ("decision_us", "tick: decision step, amortized")):
            _row(rows, label, a[k], "µs", "", None, a[k] / floor)
        _row(rows, "tick: sum of the parts", a["sum_us"], "µs", "", None, a["sum_us"] / floor)
        whole = t.get("whole_tick") or {}
        for key, label, judged in (("run", "tick: IAGF-SA Trial.run (headless), decision amortised", True),
                                   ("tick", "tick: IAGF-SA Trial.tick per call (served loop)", False)):
            w = whole.get(key)
            if not w:
                continue
            _row(rows, label, w["tick_us"], "µs", "≤ 1.6× floor" if judged else "",
                 (w["ratio"] <= 1.6) if judged else None, w["ratio"])
            if "ratio_cpu" in w:
                _row(rows, "  the same on thread CPU time (shared machine)", w["ratio_cpu"], "×", "", None,
                     w["ratio_cpu"])
            if "decision_ratio" in w:
                _row(rows, "  of which its decision steps (in the trial)", w["decision_us"], "µs", "", None,
                     w["decision_ratio"])
        d = t["per_call"]["decision"]
        _row(rows, "decision step (ACT) median", d["median_us"] / 1e3, "ms", "≤ 2 ms", d["median_us"] <= 2000,
             d["median_us"] / floor)
    else:
        _row(rows, "tick split", t.get("error", "not run"), "", "", None)
    h = res.get("headless", {})
    for r in h.get("rtf", []):
        is_target = r["method"] == "IAGF-SA" and r["policy"] == "act"
        _row(rows, f"headless RTF {r['method']} ({r['policy']}), CPU", r["rtf_cpu_median"], "×",
             "≥ 20×" if is_target else "", (r["rtf_cpu_median"] >= 20) if is_target else None)
        _row(rows, f"headless RTF {r['method']} ({r['policy']}), wall", r["rtf_median"], "×", "", None)
        if r.get("cpu_ratio_to_physics") is not None:
            _row(rows, f"headless {r['method']} ({r['policy']}): CPU per tick, operator incl.",
                 r["cpu_us_per_tick_median"], "µs", "", None, r["cpu_ratio_to_physics"])
    if "error" in h:
        _row(rows, "headless RTF", h["error"], "", "≥ 20×", False)
    for key, n in (("serve1", 1), ("serve4", 4)):
        s = res.get(key, {})
        runs = s.get("runs", [])
        if not runs:
            _row(rows, f"served, {n} session(s)", s.get("error", "not run"), "", "", None)
            continue
        r = runs[0]
        secs = s.get("seconds")
        if n == 1:
            _row(rows, f"served 1 session {secs:.0f} s: missed ticks", r["missed_ticks"], "", "0", r["missed_ticks"] == 0)
            _row(rows, "served 1 session: tick jitter p99", r["tick_jitter_p99_ms"], "ms", "< 1 ms", r["tick_jitter_p99_ms"] < 1.0)
        else:
            frac = (r["missed_ticks"] + r["dropped_ticks"]) / max(1, r["ticks"])
            _row(rows, "served 4 sessions: missed+dropped / ticks", frac * 100, "%", "real time: dropped 0, missed ≤ 1 %",
                 r["dropped_ticks"] == 0 and frac <= 0.01)
            _row(rows, "served 4 sessions: tick jitter p99", r["tick_jitter_p99_ms"], "ms", "", None)
        if "host_stalls_over_10ms" in r:  # the machine's own stalls over the run (benchmarks.hostprobe)
            _row(rows, f"served {n}: host stalls > 10 ms / longest", f"{r['host_stalls_over_10ms']} / "
                 f"{r['host_stall_max_ms']:.0f} ms", "", "", None)
        _row(rows, f"served {n}: scene updates/s per client (min)", r["updates_per_s_min"], "/s", "≥ 30", r["updates_per_s_min"] >= 30)
        _row(rows, f"served {n}: input→state latency p50", r["latency_p50_ms"], "ms", "", None)
        _row(rows, f"served {n}: input→state latency p95", r["latency_p95_ms"], "ms", "≤ 30 ms", r["latency_p95_ms"] <= 30)
        if r.get("rss_mb") is not None and s.get("rss_idle_mb") is not None:
            per = (r["rss_mb"] - s["rss_idle_mb"]) / n
            if n == 1:  # includes the one-time lazy imports (MuJoCo, pinocchio, viser) of the first session
                _row(rows, "served 1: RSS growth, first session (incl. one-time imports)", per, "MB", "", None)
            else:
                _row(rows, f"served {n}: RSS growth per session", per, "MB", "≤ 300 MB", per <= 300)
            _row(rows, f"served {n}: server RSS total", r["rss_mb"], "MB", "", None)
    sp = res.get("spectate", {})
    if "spectators_0" in sp:  # live spectating: the participant's session alone, then watched
        for key in sorted(k for k in sp if k.startswith("spectators_")):
            w, n = sp[key], key.split("_")[1]
            _row(rows, f"spectate, {n} spectators: missed ticks / ticks", f"{w['missed_ticks']} / {w['ticks']}",
                 "", "", None)
            _row(rows, f"spectate, {n} spectators: tick jitter p99", w["tick_jitter_p99_ms"], "ms", "", None)
            _row(rows, f"spectate, {n} spectators: participant scene updates/s",
                 w["participant_updates_per_s"], "/s", "", None)
            if w["spectator_updates_per_s"]:
                _row(rows, f"spectate, {n} spectators: spectator scene updates/s (min)",
                     min(w["spectator_updates_per_s"]), "/s", "", None)
    elif "spectate" in res:
        _row(rows, "spectate", sp.get("error", "not run"), "", "", None)
    nw = res.get("network", {})
    for r in nw.get("profiles", []):  # lease lapses behind a delaying proxy (benchmarks.network)
        target = 2 * r["one_way_ms"] <= 200 and r["jitter_ms"] < 30 and not r["stalls"]
        by = r.get("lapses_by_cause", {})
        _row(rows, f"network {r['profile']}: stale lease lapses, all", r["lapses_per_min"], "/min", "", None)
        _row(rows, f"network {r['profile']}: ... by the network", r["network_lapses_per_min"], "/min",
             "0" if target else "", (by.get("network", 0) == 0) if target else None)
        _row(rows, f"network {r['profile']}: ... by load generator / proxy late / server (counts)",
             f"{by.get('client', 0)} / {by.get('proxy', 0)} / {by.get('server', 0)}", "", "", None)
        _row(rows, f"network {r['profile']}: input→state RTT p50 / p95",
             f"{r['rtt_p50_ms']:.0f} / {r['rtt_p95_ms']:.0f}", "ms", "", None)
    if "error" in nw:
        _row(rows, "network (lease behind a proxy)", nw["error"], "", "", None)
    m = res.get("memory", {})
    if "trial_process_rss_mb" in m:
        _row(rows, "RSS of one headless trial process", m["trial_process_rss_mb"], "MB", "≤ 300 MB",
             m["trial_process_rss_mb"] <= 300)
        if "anonymous_mb" in m:  # the file-backed part follows the page cache (benchmarks.memory)
            _row(rows, "  of it anonymous / file-backed (shared libraries)",
                 f"{m['anonymous_mb']:.0f} / {m['file_backed_mb']:.0f}", "MB", "", None)
            for name, mb in m.get("largest_files_mb", [])[:1]:  # after pip install: libllvmlite.so
                _row(rows, f"  largest file-backed: {name}", mb, "MB", "", None)
    sw = res.get("sweep", {}).get("sweep")
    if sw:
        _row(rows, f"{sw['participants']}-participant evaluation wall ({sw['workers']} workers)", sw["wall_s"], "s",
             "", None)
        _row(rows, "  its trials / simulated s", f"{sw['trials']} / {sw['sim_s']:.0f}", "", "", None)
    elif "sweep" in res:
        _row(rows, "12-participant evaluation", res["sweep"].get("error", "not run"), "", "", None)
    o = res.get("overlay3d", {})
    if "dims3" in o:  # the 3-D field mode's overlay, same run as the planar one
        o2, o3 = o["dims2"], o["dims3"]
        _row(rows, "scene update CPU median, 2-D overlay", o2["update_median_us"], "µs", "", None)
        _row(rows, "scene update CPU median, 3-D overlay (surface)", o3["update_median_us"], "µs", "",
             None)
        _row(rows, "  3-D / 2-D", o3["update_median_us"] / o2["update_median_us"], "×", "", None)
        _row(rows, "  bytes per update 2-D / 3-D", f"{o2['bytes_per_update']:.0f} / "
             f"{o3['bytes_per_update']:.0f}", "", "", None)
    elif "overlay3d" in res:
        _row(rows, "3-D overlay per scene update", o.get("error", "not run"), "", "", None)
    p = res.get("peer", {})
    if "ratio_wall" in p:
        _row(rows, "peer: robosuite Lift OSC_POSE wall / ours (per sim s)", p["ratio_wall"], "×", "≥ 5×",
             p["ratio_wall"] >= 5)
    elif "peer" in res:
        _row(rows, "peer: robosuite", p.get("error") or p.get("unavailable") or "not run", "", "", None)
    return rows


def print_table(rows: list[tuple]) -> None:
    w = max(len(r[0]) for r in rows)
    print()
    print(f"{'figure':<{w}}  {'value':>9} {'unit':<3}  {'× floor':>7}  {'target':<34} result")
    print("-" * (w + 67))
    for fig, v, unit, ratio, target, ok in rows:
        rt = f"{ratio:6.2f}×" if ratio is not None else ""
        print(f"{fig:<{w}}  {_fmt(v):>9} {unit:<3}  {rt:>7}  {target:<34} {ok}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="short runs (about 3 min)")
    ap.add_argument("--json", default="runs/bench.json", help="where to write all figures")
    ap.add_argument("--skip", nargs="*", default=[], choices=sorted(PLAN), help="benchmarks to leave out")
    a = ap.parse_args(argv)
    from benchmarks.tick import cpu_model

    res: dict = {"meta": {"quick": a.quick, "python": platform.python_version(), "cpus": os.cpu_count(),
                          "cpu_model": cpu_model(),
                          "loadavg_start": os.getloadavg(), "started": time.strftime("%Y-%m-%dT%H:%M:%S")}}
    print(f"CPU: {res['meta']['cpu_model']} ({res['meta']['cpus']} logical cores)", flush=True)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for name, (full, quick, tf, tq) in PLAN.items():
            if name in a.skip:
                continue
            print(f"== {name} ==", flush=True)
            res[name] = _run(name, quick if a.quick else full, tq if a.quick else tf, Path(tmp))
            if "error" in res[name]:
                print(f"   {name}: {res[name]['error']}")
    res["meta"]["loadavg_end"] = os.getloadavg()
    res["meta"]["total_wall_s"] = time.perf_counter() - t0
    rows = table(res)
    res["table"] = [dict(zip(("figure", "value", "unit", "ratio_to_physics", "target", "result"), r)) for r in rows]
    print(f"\nCPU: {res['meta']['cpu_model']}; × floor = the figure / the physics step (mj_step1+2) of its run")
    print_table(rows)
    print(f"\ntotal {res['meta']['total_wall_s']:.0f} s; load average start {res['meta']['loadavg_start'][0]:.1f}, "
          f"end {res['meta']['loadavg_end'][0]:.1f} (2 cores: > 1 means other jobs shared the machine)")
    out = Path(a.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2, default=str))
    print(f"figures written to {out}")
    failed = [n for n in PLAN if n in res and n != "peer" and "error" in res[n]]
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
