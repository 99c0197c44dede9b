"""Benchmark of the page's frame gaps in headless Chromium rendering in software (no GPU).

    python -m benchmarks.frame_gaps [--seconds 20] [--warmup 5] [--no-plots] [--json FILE]
                                    [--variant shipped|no-canvas-fix|both] [--chromium-arg ARG ...]

Starts ``iagf-sa serve`` (thread isolation, analytic policy) as a subprocess on a free loopback
port and opens the free-play page in headless Debian Chromium with the test suite's software
WebGL flags (``--use-angle=swiftshader``: what a laptop without a GPU does). A faked gamepad
circles its stick, so the arm moves and the researcher panel's live plots (``app.panel``,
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
  WebGL renderer string the page reports.

``--no-plots`` collapses the panel's plot folders first (the scene alone). ``--variant
no-canvas-fix`` undoes the input script's CPU-backed 2-D canvases (an init script makes its
assignment to ``HTMLCanvasElement.prototype.getContext`` a no-op): the page as it was before;
``both`` measures the two one after the other on one server. The target is a max gap < 100 ms
with the plots on. Figures are printed and written as JSON, never asserted; on a shared machine
compare only variants of one run, next to the load average printed with them.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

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


def measure(*, seconds: float, warmup: float, plots: bool, chromium_args: list[str],
            variants: tuple[str, ...] = ("shipped",)) -> list[dict]:
    from playwright.sync_api import sync_playwright

    root = Path(__file__).resolve().parent.parent
    port = free_port()
    log = tempfile.NamedTemporaryFile("w+", suffix=".log", delete=False)
    env = dict(os.environ, PYTHONPATH=str(root))
    proc = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--port", str(port), "--log-level", "warning",
         "--isolation", "thread", "--policy", "analytic"],
        env=env, cwd=root, stdout=log, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    try:
        import httpx

        deadline = time.monotonic() + 60
        while True:
            try:
                httpx.get(url + "/healthz", timeout=1.0)
                break
            except httpx.HTTPError:
                if time.monotonic() > deadline or proc.poll() is not None:
                    log.seek(0)
                    raise RuntimeError("the server did not start:\n" + log.read()[-3000:])
                time.sleep(0.2)
        out = []
        with sync_playwright() as p:
            for variant in variants:
                browser = p.chromium.launch(executable_path=CHROMIUM, headless=True,
                                            args=SOFTWARE_GL_ARGS + chromium_args)
                out.append(_page(browser, url, variant=variant, seconds=seconds, warmup=warmup,
                                 plots=plots, chromium_args=chromium_args))
                browser.close()
        return out
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()


def _page(browser, url: str, *, variant: str, seconds: float, warmup: float, plots: bool,
          chromium_args: list[str]) -> dict:
    """One page's window: its figures (see the module docstring)."""
    ctx = browser.new_context(viewport={"width": 1400, "height": 900})
    ctx.add_init_script(CIRCLING_PAD)
    ctx.add_init_script(SEND_TIMES)
    if variant == "no-canvas-fix":
        ctx.add_init_script(NO_CANVAS_FIX)
    load0 = os.getloadavg()[0]
    page = ctx.new_page()
    page.goto(url + "/")
    page.get_by_text("Goal inference").first.wait_for(timeout=180_000)
    if not plots:
        for name in ("Goal inference", "Manipulability"):
            page.get_by_text(name, exact=True).first.click()
    time.sleep(warmup)
    page.evaluate(f"window.__gapsMs = {seconds * 1000.0}")
    rec = page.evaluate(RECORDER)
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
        **info,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="measured window [s]")
    ap.add_argument("--warmup", type=float, default=5.0, help="wait after the GUI is built [s]")
    ap.add_argument("--no-plots", action="store_true", help="collapse the plot folders first")
    ap.add_argument("--chromium-arg", action="append", default=[],
                    help="extra Chromium flag, e.g. --disable-accelerated-2d-canvas")
    ap.add_argument("--variant", choices=("shipped", "no-canvas-fix", "both"), default="shipped")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    if a.seconds <= 0 or a.warmup < 0:
        ap.error("--seconds must be > 0 and --warmup >= 0")
    variants = ("no-canvas-fix", "shipped") if a.variant == "both" else (a.variant,)
    results = measure(seconds=a.seconds, warmup=a.warmup, plots=not a.no_plots,
                      chromium_args=a.chromium_arg, variants=variants)
    print(f"CPU: {_cpu_model()}")
    for r in results:
        _print(r)
    if a.json:
        a.json.write_text(json.dumps(results, indent=2))
    return 0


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
    print(f"--- {r['variant']} (load average {r['load_avg_1min'][0]:.1f} -> {r['load_avg_1min'][1]:.1f})")
    print(f"renderer: {r['renderer']} (software: {r['software']}); plots {'on' if r['plots'] else 'off'};"
          f" uPlot creations {r['uplots']}; {r['canvases']} canvases")
    print(f"rAF gap  [ms]: median {g['median']:.1f}  p95 {g['p95']:.1f}  max {g['max']:.1f}  (n={g['n']})")
    print(f"long tasks   : {lt['count']} in {r['seconds']:.0f} s, total {lt['total_ms']:.0f} ms, "
          f"longest {lt['max_ms']:.0f} ms")
    print(f"send gap [ms]: median {s['median']:.1f}  p95 {s['p95']:.1f}  max {s['max']:.1f}; "
          f"{r['send_gaps_over_lease']} over the 150 ms lease")
    print(f"target max rAF gap < 100 ms: {'met' if g['max'] < 100 else 'missed'}")


if __name__ == "__main__":
    sys.exit(main())
