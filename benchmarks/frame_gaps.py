"""Benchmark of the page's frame gaps in headless Chromium rendering in software (no GPU).

    python -m benchmarks.frame_gaps [--seconds 20] [--warmup 5] [--no-plots] [--json FILE]
                                    [--chromium-arg ARG ...]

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
* the gaps between the input script's sends (``iagfInput.state.sent`` sampled each frame) as
  the page made them: how often the 150 ms input lease could have lapsed;
* how often viser rebuilt a uPlot chart (``__viserTestpoints.uplots[*].createCount``) and the
  WebGL renderer string the page reports.

``--no-plots`` collapses the panel's plot folders first (the scene alone). The target is a max
gap < 100 ms with the plots on. Figures are printed and written as JSON, never asserted.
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

#: Records rAF gaps, long tasks and send gaps into window.__gaps until window.__gapsStop.
RECORDER = """
() => new Promise((resolve) => {
  const out = {raf: [], longtasks: [], sends: []};
  const obs = new PerformanceObserver((list) => {
    for (const e of list.getEntries()) out.longtasks.push(e.duration);
  });
  try { obs.observe({type: "longtask", buffered: false}); } catch (e) { out.noLongtask = String(e); }
  let last = performance.now(), lastSent = window.iagfInput.state.sent, lastSendT = last;
  const t0 = last;
  function frame(t) {
    out.raf.push(t - last); last = t;
    const s = window.iagfInput.state.sent;
    if (s !== lastSent) { out.sends.push(t - lastSendT); lastSent = s; lastSendT = t; }
    if (t - t0 < window.__gapsMs) requestAnimationFrame(frame);
    else { obs.disconnect(); resolve(out); }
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


def measure(*, seconds: float, warmup: float, plots: bool, chromium_args: list[str]) -> dict:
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
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True,
                                        args=SOFTWARE_GL_ARGS + chromium_args)
            ctx = browser.new_context(viewport={"width": 1400, "height": 900})
            ctx.add_init_script(CIRCLING_PAD)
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
            browser.close()
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
    lt = rec["longtasks"]
    return {
        "plots": plots, "seconds": seconds, "chromium_args": chromium_args,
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
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    if a.seconds <= 0 or a.warmup < 0:
        ap.error("--seconds must be > 0 and --warmup >= 0")
    r = measure(seconds=a.seconds, warmup=a.warmup, plots=not a.no_plots,
                chromium_args=a.chromium_arg)
    g, s, lt = r["raf_gap_ms"], r["send_gap_ms"], r["longtasks"]
    print(f"renderer: {r['renderer']} (software: {r['software']}); plots {'on' if r['plots'] else 'off'};"
          f" uPlot creations {r['uplots']}; {r['canvases']} canvases")
    print(f"rAF gap  [ms]: median {g['median']:.1f}  p95 {g['p95']:.1f}  max {g['max']:.1f}  (n={g['n']})")
    print(f"long tasks   : {lt['count']} in {r['seconds']:.0f} s, total {lt['total_ms']:.0f} ms, "
          f"longest {lt['max_ms']:.0f} ms")
    print(f"send gap [ms]: median {s['median']:.1f}  p95 {s['p95']:.1f}  max {s['max']:.1f}; "
          f"{r['send_gaps_over_lease']} over the 150 ms lease")
    print(f"target max rAF gap < 100 ms: {'met' if g['max'] < 100 else 'missed'}")
    if a.json:
        a.json.write_text(json.dumps(r, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
