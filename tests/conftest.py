"""Shared fixtures for the app tests: a real server on a free loopback port, real Chromium."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

ARTIFACTS = Path(__file__).resolve().parent.parent / "artifacts"
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
    "--disable-gpu-sandbox", "--disable-background-networking", "--disable-component-update",
    "--no-first-run", "--disable-sync",
]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LiveServer:
    """uvicorn serving ``create_app()`` in a thread on 127.0.0.1:<free port>."""

    def __init__(self, *, uvicorn_options: dict | None = None, **app_kwargs) -> None:
        import uvicorn

        from app.web.http_timeout import uvicorn_protocols
        from app.web.server import create_app
        from app.web.viewer import MAX_VISER_MESSAGE_BYTES

        self.app = create_app(**app_kwargs)
        self.port = _free_port()
        options = dict(log_level="warning", ws_max_size=MAX_VISER_MESSAGE_BYTES, lifespan="on",
                       **uvicorn_protocols())  # the protocols ``iagf-sa serve`` runs
        options.update(uvicorn_options or {})
        config = uvicorn.Config(self.app, host="127.0.0.1", port=self.port, **options)
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self) -> "LiveServer":
        self.thread.start()
        deadline = time.monotonic() + 30
        while not self.server.started:
            if time.monotonic() > deadline or not self.thread.is_alive():
                raise RuntimeError("the server did not start")
            time.sleep(0.05)
        return self

    @property
    def registry(self):
        return self.app.state.iagf.registry

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=20)


@pytest.fixture(scope="module")
def live_server() -> Iterator[LiveServer]:
    server = LiveServer().start()
    yield server
    server.stop()


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    if not Path(CHROMIUM).exists():
        pytest.fail(f"{CHROMIUM} is missing: `make chromium` (apt-get install chromium)")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture
def artifacts() -> Path:
    ARTIFACTS.mkdir(exist_ok=True)
    return ARTIFACTS


def input_auth(app, tab: str) -> str:
    """The first message of a tab's input websocket (its server-made key, app.web.security.TabKeys)."""
    import json

    return json.dumps({"type": "auth", "key": app.state.tab_keys.key_for(tab)})


_HOST_FACTOR: list[float] = []
#: Bounds of :func:`host_factor` (1: the CPU is ours; more: it is shared that many ways).
HOST_FACTOR_MAX = 8.0


def host_factor() -> float:
    """How many times slower than on a quiet host this machine runs now (≥ 1), measured once
    per test process: the wall time a fixed busy loop takes over the CPU time it got. A busy
    host (other CPU-bound work, a CI box, a laptop) gives this process a share of a core;
    deadlines that a test cannot avoid (a browser rendering in software, a real-time trial)
    are multiplied by this factor, so they bound a hang, never the machine's speed. Set
    ``IAGF_HOST_FACTOR`` to override."""
    import os

    if not _HOST_FACTOR:
        given = os.environ.get("IAGF_HOST_FACTOR")
        if given:
            _HOST_FACTOR.append(max(1.0, float(given)))
        else:
            ratios = []
            for _ in range(3):
                w0, c0 = time.perf_counter(), time.process_time()
                x = 0
                while time.process_time() - c0 < 0.05:
                    x += 1
                ratios.append((time.perf_counter() - w0) / max(time.process_time() - c0, 1e-3))
            ratios.sort()
            _HOST_FACTOR.append(min(HOST_FACTOR_MAX, max(1.0, ratios[1])))
    return _HOST_FACTOR[0]


def scaled(seconds: float) -> float:
    """A deadline [s] for this host: ``seconds`` (what a quiet host needs, with margin) times
    :func:`host_factor`."""
    return seconds * host_factor()


#: A gamepad and a SpaceMouse, both present; their deflection is 0 until window.__drive.
STUDY_DEVICES = """
window.__drive = false;
const btns = Array.from({length: 17}, () => ({pressed: false, touched: false, value: 0}));
Object.defineProperty(Navigator.prototype, 'getGamepads', {configurable: true, value: () =>
  [{id: 'Study pad (STANDARD GAMEPAD)', index: 0, connected: true, mapping: 'standard',
    timestamp: performance.now(), axes: [0, window.__drive ? -0.9 : 0, 0, 0], buttons: btns}, null, null, null]});
const listeners = [];
const dev = {vendorId: 0x256f, productId: 0xc635, productName: 'SpaceMouse (fake)', opened: false,
  open: async () => { dev.opened = true; }, addEventListener: (t, cb) => { if (t === 'inputreport') listeners.push(cb); }};
setInterval(() => { const b = new DataView(new ArrayBuffer(6)); b.setInt16(2, window.__drive ? -300 : 0, true);
  for (const cb of listeners) cb({reportId: 1, data: b, device: dev}); }, 16);
Object.defineProperty(Navigator.prototype, 'hid', {configurable: true, get: () => ({
  getDevices: async () => [dev], requestDevice: async () => [dev], addEventListener: () => {}})});
"""
