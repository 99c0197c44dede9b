"""Benchmark of the page's frame gaps in headless Chromium rendering in software (no GPU).

    python -m benchmarks.frame_gaps [--seconds 20] [--warmup 5] [--no-plots] [--json FILE]
                                    [--variant shipped|no-canvas-fix|no-msaa|no-msaa-dpr|both ...]
                                    [--baseline-rev REV] [--rounds N] [--chromium-arg ARG ...]

Starts ``iagf-sa serve`` (thread isolation, analytic policy) as a subprocess on a free loopback
port and opens the free-play page in headless Debian Chromium with the test suite's software
WebGL flags (``--use-angle=swiftshader``: what a laptop without a GPU does). A faked gamepad
circles its stick, so the arm moves and the researcher panel's live plots (``app.view.panel``,
``build_plots``) scroll. After ``--warmup`` seconds from the scene's first frame, the page
records for ``--seconds``:

* the gaps between ``requestAnimationFrame`` callbacks [ms]: median, p95, max — a gap is a
  time the page could not draw (nor run the input script's 60 Hz timer);
* long tasks (``PerformanceObserver`` type ``longtask``, > 50 ms each): count, total and
  longest [ms];
* the gaps between the input script's input messages as its websocket sent them
  (``WebSocket.prototype.send`` timestamped by an init script): how often the 150 ms input
  lease could have lapsed — the script's 60 Hz timer runs between frames, so a main thread
  free of long tasks keeps sending while the 3-D scene's frames are slow;
* how often viser rebuilt a uPlot chart (``__viserTestpoints.uplots[*].createCount``) and the
  WebGL renderer string the page reports;
* the CPU time [ms] Chromium's GPU process (where SwiftShader rasterises) and its renderers
  spent per frame (``/proc``, this benchmark's own Chromium only): the cost of a frame, which
  on a shared machine varies less with the load than the gaps do.

``--no-plots`` collapses the panel's plot folders first (the scene alone). ``--variant
no-canvas-fix`` undoes the input script's CPU-backed 2-D canvases (an init script makes its
assignment to ``HTMLCanvasElement.prototype.getContext`` a no-op): the page as it was before;
``both`` measures the two one after the other on one server (the no-op assignment also undoes
the script's WebGL contexts without multisampling). ``no-msaa`` and ``no-msaa-dpr`` apply, by
init script, WebGL contexts without multisampling and (``-dpr``) ``devicePixelRatio`` at 2/3, so
viser's adaptive floor (0.75) draws the canvas at half the CSS resolution: what the shipped
page's own script does for a software-rendering page (``web_assets/iagf_input.js``), so against
a ``--baseline-rev`` from before that they measure the script's part. ``--baseline-rev REV``
also serves the code of git revision REV (``git archive`` into a temporary folder) and
measures each variant on both servers, alternating, ``--rounds`` times: old and new in one run.
The target is a median gap < 100 ms with the plots on (the max is printed too). Figures are
printed and written as JSON, never asserted; on a shared machine compare only variants of one
run, next to the load average printed with them.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

CHROMIUM = "/usr/bin/chromium"
SOFTWARE_GL_ARGS = [
    "--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
    "--disable-gpu-sandbox", "--disable-background-networking", "--disable-component-update",
    "--no-first-run", "--disable-sync",
]

#: A standard-mapping gamepad whose left stick circles once per 4 s at 0.8 deflection.
CIRCLING_PAD = """
Object.defineProperty(Navigator.prototype, 'getGamepads', {configurable: true, value: () => {
  const a = performance.now() / 4000 * 2 * Math.PI;
  return [{id: 'Circling pad (STANDARD GAMEPAD)', index: 0, connected: true, mapping: 'standard',
           timestamp: performance.now(), axes: [0.8 * Math.cos(a), 0.8 * Math.sin(a), 0, 0],
           buttons: Array.from({length: 17}, () => ({pressed: false, touched: false, value: 0}))},
          null, null, null];
}});
"""

#: Keeps the browser's own getContext: the input script's software-rendering patch is ignored.
NO_CANVAS_FIX = """
(() => { const orig = HTMLCanvasElement.prototype.getContext;
  Object.defineProperty(HTMLCanvasElement.prototype, 'getContext', {configurable: true,
    get: () => orig, set: () => {}}); })();
"""

#: WebGL contexts without MSAA (viser's canvas asks for antialias: true).
NO_MSAA = """
(() => { const g = HTMLCanvasElement.prototype.getContext;
  HTMLCanvasElement.prototype.getContext = function (t, o) {
    if (t === 'webgl2' || t === 'webgl') o = Object.assign({}, o || {}, {antialias: false});
    return g.call(this, t, o); }; })();
"""

#: devicePixelRatio 2/3: viser's adaptive DPR floor (0.75 x) then draws at 0.5 x CSS pixels.
LOW_DPR = "Object.defineProperty(window, 'devicePixelRatio', {get: () => 2 / 3});"

#: Init scripts of each variant (after the pad and the send timestamps).
VARIANT_SCRIPTS = {"shipped": [], "no-canvas-fix": ["NO_CANVAS_FIX"], "no-msaa": ["NO_MSAA"],
                   "no-msaa-dpr": ["NO_MSAA", "LOW_DPR"]}

#: Timestamps [ms] of every input message the page's websocket sends.
SEND_TIMES = """
window.__sendTimes = [];
(() => { const send = WebSocket.prototype.send;
  WebSocket.prototype.send = function (m) {
    if (typeof m === 'string' && m.indexOf('"type":"input"') >= 0) window.__sendTimes.push(performance.now());
    return send.call(this, m); }; })();
"""

#: Records rAF gaps, long tasks and send gaps for window.__gapsMs.
RECORDER = """
() => new Promise((resolve) => {
  const out = {raf: [], longtasks: [], sends: []};
  const obs = new PerformanceObserver((list) => {
    for (const e of list.getEntries()) out.longtasks.push(e.duration);
  });
  try { obs.observe({type: "longtask", buffered: false}); } catch (e) { out.noLongtask = String(e); }
  let last = performance.now();
  const t0 = last;
  function frame(t) {
    out.raf.push(t - last); last = t;
    if (t - t0 < window.__gapsMs) requestAnimationFrame(frame);
    else {
      obs.disconnect();
      const s = window.__sendTimes.filter((x) => x >= t0 && x <= t);
      for (let i = 1; i < s.length; i++) out.sends.push(s[i] - s[i - 1]);
      resolve(out);
    }
  }
  requestAnimationFrame(frame);
})
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def pct(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    s = sorted(values)
    return s[min(len(s) - 1, int(q * len(s)))]


def summary(values: list[float]) -> dict:
    return {"n": len(values), "median": pct(values, 0.5), "p95": pct(values, 0.95),
            "max": max(values) if values else float("nan")}


def _serve(root: Path, label: str) -> tuple[subprocess.Popen, str, Any]:
    """``iagf-sa serve`` of the code at ``root`` on a free port; (process, url, log file)."""
    import httpx

    port = free_port()
    log = tempfile.NamedTemporaryFile("w+", suffix=f"-{label}.log", delete=False)
    env = dict(os.environ, PYTHONPATH=str(root))
    proc = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--port", str(port), "--log-level", "warning",
         "--isolation", "thread", "--policy", "analytic"],
        env=env, cwd=root, stdout=log, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 90
    while True:
        try:
            httpx.get(url + "/healthz", timeout=1.0)
            return proc, url, log
        except httpx.HTTPError:
            if time.monotonic() > deadline or proc.poll() is not None:
                proc.kill()
                log.seek(0)
                raise RuntimeError(f"the {label} server did not start:\n" + log.read()[-3000:])
            time.sleep(0.2)


def _checkout(rev: str, root: Path) -> Path:
    """The tracked files of git revision ``rev`` in a new temporary folder."""
    out = Path(tempfile.mkdtemp(prefix="frame-gaps-"))
    archive = subprocess.run(["git", "archive", rev], cwd=root, check=True, capture_output=True)
    subprocess.run(["tar", "-x", "-C", str(out)], input=archive.stdout, check=True)
    return out


def measure(*, seconds: float, warmup: float, plots: bool, chromium_args: list[str],
            variants: tuple[str, ...] = ("shipped",), baseline_rev: str | None = None,
            rounds: int = 1) -> list[dict]:
    from playwright.sync_api import sync_playwright

    root = Path(__file__).resolve().parent.parent
    servers: list[tuple[str, subprocess.Popen, str]] = []
    old: Path | None = None
    try:
        if baseline_rev is not None:
            old = _checkout(baseline_rev, root)
            proc, url, _ = _serve(old, baseline_rev)
            servers.append((baseline_rev, proc, url))
        proc, url, _ = _serve(root, "work tree")
        servers.append(("work tree", proc, url))
        out = []
        with sync_playwright() as p:
            for r in range(rounds):
                for variant in variants:
                    for code, proc, url in servers:
                        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True,
                                                    args=SOFTWARE_GL_ARGS + chromium_args)
                        res = _page(browser, url, variant=variant, seconds=seconds,
                                    warmup=warmup, plots=plots, chromium_args=chromium_args)
                        browser.close()
                        res.update(code=code, round=r)
                        out.append(res)
                        _print(res)
        return out
    finally:
        for _, proc, _ in servers:
            proc.terminate()
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


_TCK = os.sysconf("SC_CLK_TCK")


def chromium_cpu_s() -> dict[str, float]:
    """CPU seconds used so far by this process's Chromium descendants, by kind (``gpu``: the
    GPU process, where SwiftShader draws; ``renderer``; ``other``); servers not included."""
    procs: dict[int, tuple[int, float, str]] = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            stat = Path(f"/proc/{d}/stat").read_text()
            cmd = Path(f"/proc/{d}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        rest = stat[stat.rindex(")") + 2:].split()
        procs[int(d)] = (int(rest[1]), (int(rest[11]) + int(rest[12])) / _TCK, cmd)
    mine = {os.getpid()}
    grew = True
    while grew:
        grew = False
        for pid, (ppid, _, _) in procs.items():
            if ppid in mine and pid not in mine:
                mine.add(pid)
                grew = True
    out = {"gpu": 0.0, "renderer": 0.0, "other": 0.0}
    for pid in mine - {os.getpid()}:
        _, cpu, cmd = procs[pid]
        if "chrom" not in cmd.split(" ", 1)[0]:
            continue
        kind = ("gpu" if "--type=gpu-process" in cmd else
                "renderer" if "--type=renderer" in cmd else "other")
        out[kind] += cpu
    return out


def _page(browser, url: str, *, variant: str, seconds: float, warmup: float, plots: bool,
          chromium_args: list[str]) -> dict:
    """One page's window: its figures (see the module docstring)."""
    ctx = browser.new_context(viewport={"width": 1400, "height": 900})
    ctx.add_init_script(CIRCLING_PAD)
    ctx.add_init_script(SEND_TIMES)
    for name in VARIANT_SCRIPTS[variant]:
        ctx.add_init_script(globals()[name])
    load0 = os.getloadavg()[0]
    page = ctx.new_page()
    page.goto(url + "/")
    page.get_by_text("Goal inference").first.wait_for(timeout=180_000)
    if not plots:
        for name in ("Goal inference", "Manipulability"):
            page.get_by_text(name, exact=True).first.click()
    time.sleep(warmup)
    page.evaluate(f"window.__gapsMs = {seconds * 1000.0}")
    cpu0 = chromium_cpu_s()
    rec = page.evaluate(RECORDER)
    cpu1 = chromium_cpu_s()
    frames = max(1, len(rec["raf"]))
    info = page.evaluate("""() => ({
      renderer: (window.iagfInput.render || {}).renderer || null,
      software: (window.iagfInput.render || {}).software,
      uplots: Object.values((window.__viserTestpoints || {}).uplots || {}).map(u => u.createCount),
      canvases: document.querySelectorAll('canvas').length,
    })""")
    ctx.close()
    lt = rec["longtasks"]
    return {
        "variant": variant, "load_avg_1min": [load0, os.getloadavg()[0]], "plots": plots,
        "seconds": seconds, "chromium_args": chromium_args,
        "raf_gap_ms": summary(rec["raf"]),
        "longtasks": {"count": len(lt), "total_ms": sum(lt), "max_ms": max(lt) if lt else 0.0},
        "send_gap_ms": summary(rec["sends"]),
        "send_gaps_over_lease": sum(1 for g in rec["sends"] if g > 150.0),
        "cpu_ms_per_frame": {k: (cpu1[k] - cpu0[k]) * 1000.0 / frames for k in cpu0},
        **info,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="measured window [s]")
    ap.add_argument("--warmup", type=float, default=5.0, help="wait after the GUI is built [s]")
    ap.add_argument("--no-plots", action="store_true", help="collapse the plot folders first")
    ap.add_argument("--chromium-arg", action="append", default=[],
                    help="extra Chromium flag, e.g. --disable-accelerated-2d-canvas")
    ap.add_argument("--variant", action="append", choices=(*VARIANT_SCRIPTS, "both"),
                    help="page variant (repeatable; default shipped; both = no-canvas-fix, shipped)")
    ap.add_argument("--baseline-rev", default=None,
                    help="also serve this git revision's code and measure it alternately")
    ap.add_argument("--rounds", type=int, default=1, help="repetitions of every variant")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    if a.seconds <= 0 or a.warmup < 0 or a.rounds < 1:
        ap.error("--seconds must be > 0, --warmup >= 0 and --rounds >= 1")
    variants: list[str] = []
    for v in a.variant or ["shipped"]:
        variants += ["no-canvas-fix", "shipped"] if v == "both" else [v]
    results = measure(seconds=a.seconds, warmup=a.warmup, plots=not a.no_plots,
                      chromium_args=a.chromium_arg, variants=tuple(dict.fromkeys(variants)),
                      baseline_rev=a.baseline_rev, rounds=a.rounds)
    print(f"CPU: {_cpu_model()}")
    _print_medians(results)
    if a.json:
        a.json.write_text(json.dumps(results, indent=2))
    return 0


def _print_medians(results: list[dict]) -> None:
    """Per (code, variant): the median over rounds of each window's median gap and CPU/frame."""
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in results:
        groups.setdefault((r["code"], r["variant"]), []).append(r)
    print("summary (median over rounds): code | variant | rAF gap median [ms] | GPU-process CPU"
          " per frame [ms] | load")
    for (code, variant), rs in groups.items():
        gaps = [r["raf_gap_ms"]["median"] for r in rs]
        cpu = [r["cpu_ms_per_frame"]["gpu"] for r in rs]
        loads = [x for r in rs for x in r["load_avg_1min"]]
        print(f"  {code:12s} {variant:14s} {statistics.median(gaps):7.1f}  "
              f"{statistics.median(cpu):7.1f}"
              f"   load {min(loads):.1f}-{max(loads):.1f}   windows {[round(g) for g in gaps]}")


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown"


def _print(r: dict) -> None:
    g, s, lt = r["raf_gap_ms"], r["send_gap_ms"], r["longtasks"]
    print(f"--- {r.get('code', 'work tree')}: {r['variant']} (load average {r['load_avg_1min'][0]:.1f} -> {r['load_avg_1min'][1]:.1f})")
    print(f"renderer: {r['renderer']} (software: {r['software']}); plots {'on' if r['plots'] else 'off'};"
          f" uPlot creations {r['uplots']}; {r['canvases']} canvases")
    print(f"rAF gap  [ms]: median {g['median']:.1f}  p95 {g['p95']:.1f}  max {g['max']:.1f}  (n={g['n']})")
    print(f"long tasks   : {lt['count']} in {r['seconds']:.0f} s, total {lt['total_ms']:.0f} ms, "
          f"longest {lt['max_ms']:.0f} ms")
    print(f"send gap [ms]: median {s['median']:.1f}  p95 {s['p95']:.1f}  max {s['max']:.1f}; "
          f"{r['send_gaps_over_lease']} over the 150 ms lease")
    c = r.get("cpu_ms_per_frame", {})
    print(f"CPU per frame [ms]: GPU process {c.get('gpu', float('nan')):.0f}, renderers "
          f"{c.get('renderer', float('nan')):.0f}, other {c.get('other', float('nan')):.0f}")
    print(f"target median rAF gap < 100 ms: {'met' if g['median'] < 100 else 'missed'}"
          f" (max {g['max']:.0f} ms)", flush=True)


if __name__ == "__main__":
    sys.exit(main())
