"""The 3-D overlay's cost per scene update, next to the planar overlay's.

    python -m benchmarks.overlay3d [--updates 300] [--policy analytic] [--json out.json]

For each mode (2: the paper's planar curves on the desk; 3: the radial surfaces about the TCP)
snapshots come from the real free-play engine (``app.session.trial_engine.TrialEngine``, IAGF-SA, a
circling stick — in 3-D also rising and sinking — one snapshot every 25 ticks: the 40 Hz
publish rate) on the mode's default layout ("default" in 2-D, "shelf" in 3-D). Each is drawn by
the real :class:`app.view.scene.SceneView` (the whole scene update: bodies, aids, overlay) into a
real viser server with one real websocket client on loopback, inside ``client.atomic()`` +
``client.flush()`` as a session's publisher does. Figures per scene update:

* ``update``: CPU time [µs] of the publisher thread (``time.thread_time``), median and p95;
  also the median over the updates whose fields changed shape (the overlay re-sends its curves
  or vertices: the decision rate) and over the others (poses only);
* ``viser``: CPU [µs] of viser's event-loop thread encoding and sending (mean per update);
* bytes and messages per update as the browser receives them.

Both modes run in the same process one after the other; the policy is the same for both
(default "analytic": the 3-D ACT weights need not be trained to run this), so the difference is
the overlay's (and the 3-D aids').
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time
from typing import Any

import numpy as np

from app.session.input import InputDevice, LeasedCommand
from benchmarks.publish import WireClient, _thread_cpu
from benchmarks.tick import cpu_model

TICKS_PER_UPDATE = 25  # 1 kHz / 40 Hz


def snapshots(n: int, dims: int, policy: str) -> tuple[list[Any], Any, str]:
    """``n`` snapshots, the model and the layout of a free-play engine in ``dims`` under a
    circling stick."""
    from app.session.trial_engine import TrialEngine, free_play_engines

    layout = free_play_engines(None, dims).layout
    eng = TrialEngine("IAGF-SA", policy=policy, layout=layout, dims=dims)
    out = []
    seq = 0
    for k in range(n * TICKS_PER_UPDATE):
        if k % 17 == 0:
            seq += 1
        ph = 2 * math.pi * k * 1e-3 / 4.0
        u: tuple[float, ...] = (0.6 * math.cos(ph), 0.6 * math.sin(ph))
        if dims == 3:
            u = u + (0.4 * math.sin(2 * ph),)
        eng.command(np.array(u) * 0.12, False)
        eng.tick()
        if (k + 1) % TICKS_PER_UPDATE == 0:
            lease = LeasedCommand(u, False, True, "live", seq, 1e12 + k, None, InputDevice.GAMEPAD)
            out.append(eng.observe(method="IAGF-SA", lease=lease))
    return out, eng.model, layout


def measure(n: int, dims: int, policy: str) -> dict[str, Any]:
    import viser

    from app.view.field_geometry import field_shape_key
    from app.view.flags import OverlayFlags
    from app.view.scene import SceneView

    snaps, model, layout = snapshots(n + 10, dims, policy)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    got: list[Any] = []
    ready = threading.Event()
    server.on_client_connect(lambda c: (got.append(c), ready.set()))
    wire = WireClient(server.get_port())
    if not ready.wait(30):
        raise RuntimeError("the wire client did not connect")
    client = got[0]
    scene = SceneView(client, model=model, flags=OverlayFlags())
    with client.atomic():
        scene.build(snaps[0])
    client.flush()
    for s in snaps[1:10]:  # warm
        with client.atomic():
            scene.update(s, labels=True)
        client.flush()
    time.sleep(0.5)

    def others() -> float:
        return time.process_time() - time.thread_time() - _thread_cpu(wire.ident)

    wire.counting = True
    costs, reshaped = [], []
    last_shape = None
    v0 = others()
    for k, s in enumerate(snaps[10:]):
        f = s.overlay_fields.get("fused")
        shape = None if f is None else field_shape_key(f)
        reshaped.append(shape != last_shape)
        last_shape = shape
        t = time.thread_time()
        with client.atomic():
            scene.update(s, labels=k % 4 == 0)
        client.flush()
        costs.append(time.thread_time() - t)
        time.sleep(0.004)  # let viser's thread send each window, as at 40 Hz
    time.sleep(0.3)
    v1 = others()
    wire.counting = False
    wire.stop()
    server.stop()
    c = np.array(costs) * 1e6
    r = np.array(reshaped)
    d = scene.describe()
    return {
        "dims": dims, "updates": n, "layout": layout,
        "update_median_us": float(np.median(c)), "update_p95_us": float(np.percentile(c, 95)),
        "update_reshaped_median_us": float(np.median(c[r])) if r.any() else None,
        "update_poses_median_us": float(np.median(c[~r])) if (~r).any() else None,
        "reshaped_share": float(r.mean()),
        "viser_us": (v1 - v0) / n * 1e6,
        "bytes_per_update": wire.bytes / n, "messages_per_update": sum(wire.kinds.values()) / n,
        "surface": d.get("surface"),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--updates", type=int, default=300)
    ap.add_argument("--policy", default="analytic", choices=("act", "analytic"))
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    from app.web.heap import warm_session_modules

    warm_session_modules()
    res: dict[str, Any] = {"cpu": cpu_model(), "policy": a.policy}
    for dims in (2, 3):
        res[f"dims{dims}"] = measure(a.updates, dims, a.policy)
    print(f"CPU: {res['cpu']}; {a.updates} scene updates per mode (IAGF-SA, {a.policy} policies)")
    print(f"{'':34}{'2-D curves':>12}{'3-D surface':>13}{'3-D / 2-D':>11}")
    for key, label in (("update_median_us", "scene update, median [µs CPU]"),
                       ("update_p95_us", "scene update, p95 [µs CPU]"),
                       ("update_reshaped_median_us", "  updates re-sending the field"),
                       ("update_poses_median_us", "  updates of poses only"),
                       ("viser_us", "viser encode + send [µs CPU]"),
                       ("bytes_per_update", "bytes per update on the wire"),
                       ("messages_per_update", "messages per update")):
        a2, a3 = res["dims2"][key], res["dims3"][key]
        ratio = f"{a3 / a2:10.2f}×" if a2 and a3 is not None else f"{'—':>11}"
        print(f"{label:34}{_f(a2):>12}{_f(a3):>13}{ratio}")
    print(f"share of updates re-sending the field: 2-D {res['dims2']['reshaped_share']:.2f}, "
          f"3-D {res['dims3']['reshaped_share']:.2f}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=2, default=str)
    return 0


def _f(v: float | None) -> str:
    return "—" if v is None else f"{v:.0f}" if v >= 10 else f"{v:.2f}"


if __name__ == "__main__":
    sys.exit(main())
