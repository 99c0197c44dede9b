"""The workspace box holds under every method and every device mapping (issue 20).

The device mappings are the page's own (``web_assets/iagf_input.js``, run in real Chromium on
a stand-in page whose websocket records what it sends): a gamepad's left stick, a SpaceMouse's
cap and the keyboard's W/A/S/D pushed toward each of 8 headings, beyond full deflection where
the device can (a stick's corner reads (±1, ±1); a SpaceMouse cap gives more than its 350
full-scale counts). Each message the page sent goes the real input path — ``parse_input_message``
accepts it, ``InputLease`` grants it, its command ``u · max_speed`` drives the session's
``TrialEngine`` one physics tick at a time, as the loop does — for 5 s of simulated time in NA,
SA and IAGF-SA: the TCP stays in the desk's workspace box and within the reach, m(q) never
falls to the stretched arm's, MuJoCo warns of nothing. Messages that are equal are simulated
once (a keyboard diagonal and a stick's corner both send a unit vector).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from tests.conftest import scaled

from app.session.input import DeviceInput, InputLease, parse_input_message
from app.web.page import WEB_ASSETS
from app.session.trial_engine import TrialEngine
from iagf.config import IAGFConfig

HEADINGS = [k * math.pi / 4 for k in range(8)]  # of the desired motion in the desk plane (x, y)
SIM_S = 5.0
ORIGIN = "http://iagf.test"

#: A websocket that answers hello and records every message the page sends; a gamepad and a
#: WebHID SpaceMouse the test sets.
DEVICES = """
window.__sent = [];
class FakeSocket {
  constructor(url) { this.url = url; this.readyState = 0;
    setTimeout(() => { this.readyState = 1; this.onopen && this.onopen();
      this.onmessage && this.onmessage({data: JSON.stringify({type: 'hello'})}); }, 0); }
  send(m) { window.__sent.push(m); }
  close() {}
}
window.WebSocket = FakeSocket;
window.__axes = [0, 0, 0, 0]; window.__padOn = false;
const btns = Array.from({length: 17}, () => ({pressed: false, touched: false, value: 0}));
Object.defineProperty(Navigator.prototype, 'getGamepads', {configurable: true, value: () =>
  window.__padOn ? [{id: 'pad', index: 0, connected: true, mapping: 'standard', timestamp: performance.now(),
                     axes: window.__axes.slice(), buttons: btns}, null, null, null] : [null, null, null, null]});
window.__hid = {listeners: []};
const dev = {vendorId: 0x256f, productId: 0xc635, productName: 'SpaceMouse (fake)', opened: true,
  open: async () => {}, addEventListener: (t, cb) => { if (t === 'inputreport') window.__hid.listeners.push(cb); }};
window.__hid.push = (tx, ty) => { const b = new DataView(new ArrayBuffer(6));
  b.setInt16(0, tx, true); b.setInt16(2, ty, true);
  for (const cb of window.__hid.listeners) cb({reportId: 1, data: b, device: dev}); };
Object.defineProperty(Navigator.prototype, 'hid', {configurable: true, get: () => ({
  getDevices: async () => [dev], requestDevice: async () => [dev], addEventListener: () => {}})});
"""


def _last_input(page) -> str:
    """The page's next input message after the device changed (a few 60 Hz sends later)."""
    page.evaluate("window.__sent.length = 0")
    page.wait_for_function("window.__sent.filter(m => m.includes('\"input\"')).length >= 4",
                           timeout=scaled(20) * 1000)
    return page.evaluate("window.__sent.filter(m => m.includes('\"input\"')).pop()")


def _keys_for(a: float) -> list[str]:
    """W/A/S/D for heading ``a`` (W = +x, A = +y)."""
    c, s = round(math.cos(a), 6), round(math.sin(a), 6)
    return ([] if c == 0 else ["KeyW" if c > 0 else "KeyS"]) + ([] if s == 0 else ["KeyA" if s > 0 else "KeyD"])


@pytest.fixture(scope="module")
def device_messages(browser) -> dict[str, list[str]]:
    """Per device, the page's input message for each heading of HEADINGS."""
    script = (WEB_ASSETS / "iagf_input.js").read_text(encoding="utf-8")
    ctx = browser.new_context(viewport={"width": 800, "height": 600})
    ctx.add_init_script(DEVICES)
    ctx.route(f"{ORIGIN}/**", lambda route: route.fulfill(
        content_type="text/html", body=f'<!doctype html><html><head><script data-page="free-play">{script}</script>'
                                       "</head><body><canvas data-engine width=400 height=300></canvas></body></html>"))
    page = ctx.new_page()
    out: dict[str, list[str]] = {"gamepad": [], "spacemouse": [], "keyboard": []}
    try:
        page.goto(ORIGIN + "/")
        page.wait_for_function("window.iagfInput && window.iagfInput.state.wsOpen")
        page.select_option("select[data-setting=device]", "gamepad")
        page.evaluate("window.__padOn = true")
        for a in HEADINGS:  # desired (x, y) = (cos, sin): stick up = −axis1 → +x, right = +axis0 → −y
            ux, uy = math.cos(a), math.sin(a)
            m = max(abs(ux), abs(uy))  # pushed into the stick's square corner
            page.evaluate(f"window.__axes = [{-uy / m}, {-ux / m}, 0, 0]")
            out["gamepad"].append(_last_input(page))
        page.evaluate("window.__axes = [0, 0, 0, 0]; window.__padOn = false")
        page.select_option("select[data-setting=device]", "spacemouse")
        for a in HEADINGS:  # cap pushed away = ty < 0 → +x, right = tx > 0 → −y, past full scale
            ux, uy = math.cos(a), math.sin(a)
            page.evaluate(f"clearInterval(window.__t); window.__t = setInterval(() => "
                          f"window.__hid.push({round(-uy * 500)}, {round(-ux * 500)}), 16)")
            out["spacemouse"].append(_last_input(page))
        page.evaluate("clearInterval(window.__t); window.__hid.push(0, 0)")
        page.select_option("select[data-setting=device]", "keyboard")
        page.locator("canvas[data-engine]").click()
        for a in HEADINGS:
            keys = _keys_for(a)
            for k in keys:
                page.keyboard.down(k)
            out["keyboard"].append(_last_input(page))
            for k in keys:
                page.keyboard.up(k)
    finally:
        ctx.close()
    return out


def test_every_device_pushes_toward_all_eight_headings(device_messages):
    """Each device's mapping reaches the heading it was pushed toward at full deflection,
    and every message passes the server's validation."""
    for device, raws in device_messages.items():
        for a, raw in zip(HEADINGS, raws):
            msg = parse_input_message(raw)
            assert isinstance(msg, DeviceInput) and msg.device.value == device, raw
            u = np.array(msg.u)
            assert np.linalg.norm(u) == pytest.approx(1.0, abs=1e-6), (device, a, raw)
            assert float(u @ (math.cos(a), math.sin(a))) > 0.999, (device, a, raw)


@pytest.mark.parametrize("method", ["NA", "SA", "IAGF-SA"])
def test_pushing_every_edge_with_every_device_keeps_the_box_and_the_reach(device_messages, method):
    config = IAGFConfig()
    runs: dict[tuple[float, float], tuple[str, list[str]]] = {}  # u → (a message, its devices)
    for device, raws in device_messages.items():
        for raw in raws:
            u = parse_input_message(raw).u
            runs.setdefault((round(u[0], 6), round(u[1], 6)), (raw, []))[1].append(device)
    assert len(runs) == len(HEADINGS)  # all three devices send the same 8 unit vectors
    dt = 1.0 / 1000.0  # the loop's physics tick [s] (SessionSettings.physics_hz)
    for key, (raw, devices) in runs.items():
        engine = TrialEngine(method, policy="analytic", config=config)
        lay = engine.arm.layout
        x_lo, x_hi, y_lo, y_hi = lay.workspace
        lease = InputLease()
        m_min = 1.0
        for i in range(int(SIM_S / dt)):
            now = i * dt
            if i % 16 == 0:  # the page's 60 Hz sends: the same reading, each with the next seq
                sent = json.loads(raw)
                sent["seq"] += i // 16
                assert lease.grant(parse_input_message(json.dumps(sent)), now)
            cmd = lease.command(now)
            assert cmd.live
            engine.command(np.asarray(cmd.u, dtype=float) * config.max_speed, cmd.grasp)
            engine.tick()
            if i % 50 == 0:  # every 50 ms, as the trial test checks
                x = engine.arm.x
                assert x_lo - 0.01 <= x[0] <= x_hi + 0.01 and y_lo - 0.01 <= x[1] <= y_hi + 0.01, (devices, key, x)
                assert math.hypot(*x) <= lay.reach + 0.01, (devices, key, x)
                assert engine.trial.samples, "the trial records no samples"
                m_min = min(m_min, engine.trial.samples[-1].m)
        assert m_min > 0.02, (method, devices, key, m_min)
        assert engine.arm.warnings == 0, (method, devices, key)

