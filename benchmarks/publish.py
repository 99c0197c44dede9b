"""Where a served session's scene update spends the server's CPU, in one process, per update.

    python -m benchmarks.publish [--updates 400] [--profile 20]

Snapshots come from the real free-play engine (``app.session.trial_engine``, IAGF-SA, a circling stick,
one snapshot every 25 ticks: the 40 Hz publish rate). They are rendered by the real
:class:`app.view.session_view.SessionView` into a real viser server with one real websocket client on
loopback, as a session's publisher does, and the figures are CPU time [µs] per scene update of
the thread that does each part (``time.thread_time`` and the thread CPU clocks; other jobs on a
shared machine do not inflate them):

* ``publisher``: the session's publisher thread, ``SessionView.update`` (building viser's
  messages, the panel, the aids), inside ``client.atomic()`` + ``client.flush()``;
* ``viser encode+send``: viser's event-loop thread (each window's ``as_serializable_dict``,
  msgpack, zstd and the websocket write);
* ``report pickle`` / ``unpickle``: a :class:`app.session.messages.LoopReport` crossing the loop process's
  pipe (the loop process pickles, the server's receiver thread unpickles);
* ``echo``: the input-echo message the loop sends per applied input (60/s while the stick is
  held): encoding in the loop process, decoding in the server;
* bytes and messages per update on the wire (viser's frames as the browser receives them).

This is the CPU that ``benchmarks/serve.py``'s end-to-end figures are made of; it says nothing
about latency (scheduling on a shared machine), which only the served benchmark measures.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import pickle
import sys
import threading
import time
from collections import Counter
from typing import Any

import numpy as np

from app.session.input import InputDevice, LeasedCommand
from app.session.messages import InputEcho, LoopReport
from benchmarks.tick import cpu_model

TICKS_PER_UPDATE = 25  # 1 kHz / 40 Hz


def snapshots(n: int, method: str = "IAGF-SA") -> list[Any]:
    """``n`` snapshots of the real engine under a circling stick, one per 25 ticks."""
    from app.session.trial_engine import make_trial_engine

    eng = make_trial_engine(method)
    out = []
    seq = 0
    for k in range(n * TICKS_PER_UPDATE):
        if k % 17 == 0:
            seq += 1
        ph = 2 * math.pi * k * 1e-3 / 4.0
        u = (0.6 * math.cos(ph), 0.6 * math.sin(ph))
        eng.command(np.array(u) * 0.12, False)
        eng.tick()
        if (k + 1) % TICKS_PER_UPDATE == 0:
            lease = LeasedCommand(u, False, True, "live", seq, 1e12 + k, None, InputDevice.GAMEPAD)
            out.append(eng.observe(method=method, lease=lease))
    return out


class _Session:
    """What :class:`app.view.session_view.SessionView` reads of a session (nothing else runs here)."""

    alive = True
    method = "IAGF-SA"
    layout = "default"

    def __init__(self, first: Any, model: Any) -> None:
        self._first, self._model = first, model

    def snapshot(self) -> Any:
        return self._first

    def engine_model(self, timeout: float = 30.0) -> Any:
        return self._model

    def status_light(self) -> dict[str, Any]:
        return {"ticks": 0, "missed": 0, "jitter_p50": 0.0, "jitter_p99": 0.0, "publish_hz": 40.0}

    def request_method(self, m: str) -> None: ...
    def request_layout(self, m: str) -> None: ...
    def request_reset(self) -> None: ...


class WireClient:
    """A viser websocket client on its own thread: counts frames, bytes and messages."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.frames = 0
        self.bytes = 0
        self.kinds: Counter[str] = Counter()
        self.counting = False
        self.seen: set[str] = set()  # names of the scene nodes any message touched
        self._stop = threading.Event()
        self._thread = threading.Thread(target=lambda: asyncio.run(self._run()), daemon=True)
        self._thread.start()
        self.ident = self._thread.ident

    async def _run(self) -> None:
        import websockets

        from app.web.viser_wire import SUBPROTOCOL, camera_message_bytes, decode_frame

        async with websockets.connect(f"ws://127.0.0.1:{self.port}", subprotocols=[SUBPROTOCOL],
                                      max_size=None, compression=None) as ws:
            await ws.send(camera_message_bytes())
            while not self._stop.is_set():
                try:
                    frame = await asyncio.wait_for(ws.recv(), 0.1)
                except TimeoutError:
                    continue
                if not isinstance(frame, bytes):
                    continue
                msgs = decode_frame(frame)
                if self.counting:
                    self.frames += 1
                    self.bytes += len(frame)
                    self.kinds.update(m.get("type", "?") for m in msgs)
                self.seen.update(m["name"] for m in msgs if isinstance(m.get("name"), str))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)


def _thread_cpu(ident: int) -> float:
    """CPU time [s] of the thread ``ident`` (``threading`` ident) so far."""
    return time.clock_gettime(time.pthread_getcpuclockid(ident))


def measure(n: int, *, profile: int = 0) -> dict[str, Any]:
    import viser

    from app.view.session_view import SessionView

    from app.web.heap import warm_session_modules

    warm_session_modules()  # what the server loads (and marks missing) before it listens
    snaps = snapshots(n + 10)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    got: list[Any] = []
    ready = threading.Event()
    server.on_client_connect(lambda c: (got.append(c), ready.set()))
    client = WireClient(server.get_port())
    if not ready.wait(30):
        raise RuntimeError("the wire client did not connect")
    import mujoco  # noqa: F401

    from app.session.trial_engine import make_trial_engine

    model = make_trial_engine("IAGF-SA").model
    view = SessionView(got[0], _Session(snaps[0], model))
    view.build()
    for s in snaps[:10]:  # warm
        view.update(s, plots=True)
    time.sleep(0.5)
    client.counting = True
    # viser's threads (its event loop): the process's CPU less this thread's and the client's
    def others() -> float:
        return time.process_time() - time.thread_time() - _thread_cpu(client.ident)

    v0, p0, w0 = others(), time.thread_time(), time.perf_counter()
    for k, s in enumerate(snaps[10:]):
        view.update(s, plots=k % 4 == 0)
        time.sleep(0.004)  # let viser's thread send each window, as at 40 Hz
    time.sleep(0.3)
    p1, v1 = time.thread_time(), others()
    client.counting = False
    wall = time.perf_counter() - w0
    prof_text = None
    if profile:
        import cProfile  # noqa: I001
        import io
        import pstats

        pr = cProfile.Profile()
        pr.enable()
        for k, s in enumerate(snaps[10:]):
            view.update(s, plots=k % 4 == 0)
        pr.disable()
        buf = io.StringIO()
        pstats.Stats(pr, stream=buf).sort_stats("tottime").print_stats(profile)
        prof_text = buf.getvalue()
    client.stop()
    server.stop()

    reports = [LoopReport(s, s.lease, 1000, 0, 0, 100, ()) for s in snaps[10:]]
    t = time.thread_time()
    blobs = [pickle.dumps(r, protocol=pickle.HIGHEST_PROTOCOL) for r in reports]
    t_pickle = (time.thread_time() - t) / n
    t = time.thread_time()
    for b in blobs:
        pickle.loads(b)
    t_unpickle = (time.thread_time() - t) / n
    echoes = [s.input_feedback(t_echo=s.lease.t_client) for s in snaps[10:]]
    t = time.thread_time()
    eb = [pickle.dumps(InputEcho(e)) for e in echoes]
    for b in eb:
        json.dumps(pickle.loads(b).state)
    t_echo = (time.thread_time() - t) / n
    return {
        "cpu": cpu_model(), "updates": n,
        "publisher_us": (p1 - p0) / n * 1e6, "viser_us": (v1 - v0) / n * 1e6,
        "report_pickle_us": t_pickle * 1e6, "report_unpickle_us": t_unpickle * 1e6,
        "report_bytes": float(np.mean([len(b) for b in blobs])),
        "echo_us": t_echo * 1e6, "echo_bytes": float(np.mean([len(b) for b in eb])),
        "frames": client.frames, "bytes_per_update": client.bytes / n,
        "messages_per_update": sum(client.kinds.values()) / n,
        "messages": {k: v / n for k, v in client.kinds.most_common()},
        "wall_s": wall, "profile": prof_text,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--updates", type=int, default=400)
    ap.add_argument("--profile", type=int, default=0,
                    help="also print the publisher's N costliest functions (cProfile)")
    ap.add_argument("--viser-pose-messages", action="store_true",
                    help="send viser's own pose message classes (the cost before "
                         "app.web.viser_wire's direct serialisation), for comparison")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    if a.viser_pose_messages:
        from viser import _messages

        from app.web import viser_wire

        viser_wire.SetPositionMessage = _messages.SetPositionMessage
        viser_wire.SetOrientationMessage = _messages.SetOrientationMessage
    r = measure(a.updates, profile=a.profile)
    print(f"CPU: {r['cpu']}; {r['updates']} scene updates of one free-play session (IAGF-SA)")
    print(f"  publisher (SessionView.update)   {r['publisher_us']:8.0f} µs CPU per update")
    print(f"  viser encode + send              {r['viser_us']:8.0f} µs CPU per update")
    print(f"  LoopReport pickle / unpickle     {r['report_pickle_us']:8.0f} / "
          f"{r['report_unpickle_us']:.0f} µs, {r['report_bytes']:.0f} bytes")
    print(f"  input echo (encode + decode)     {r['echo_us']:8.0f} µs, {r['echo_bytes']:.0f} bytes")
    print(f"  on the wire: {r['bytes_per_update']:.0f} bytes and {r['messages_per_update']:.1f} "
          f"messages per update: " + ", ".join(f"{k} {v:.2f}" for k, v in r["messages"].items()))
    if r["profile"]:
        print(r["profile"])
    if a.json:
        with open(a.json, "w") as f:
            json.dump({k: v for k, v in r.items() if k != "profile"}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
