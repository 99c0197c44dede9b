"""The study's input settings on the page (issue 20), in real Chromium.

A trial page's input script carries ``data-study-input`` (the study's device, deadzone,
sensitivity and dead-man). The pages here are rendered with :func:`app.web.page.render_page` by a
route this test adds to a real free-play server, so the input socket and the session are the
real ones. Checked: the panel shows the settings read-only (no control), the page uses them
(the server's lease carries the deflection shaped by the study's deadzone and sensitivity, not
by free play's stored ones), stores nothing, drives with the study's device only, and says
"Connect your gamepad — press any button" / "Connect your SpaceMouse" until it is there; a bad
attribute drives nothing and says what was wrong. And: headless Chromium renders WebGL in
software, and the page says so.
"""

from __future__ import annotations

import json
import time
from urllib.parse import urlencode

import pytest
from fastapi.responses import HTMLResponse
from tests.conftest import LiveServer, scaled

pytestmark = pytest.mark.browser

#: Free play's stored settings, which a study page must neither read nor overwrite.
STORED = json.dumps({"deadzone": 0.4, "sensitivity": 0.3, "deadman": True, "keyboard": True,
                     "device": "keyboard", "rumble": False, "collapsed": True})
PRESET = f"try {{ localStorage.setItem('iagf.input', {json.dumps(STORED)}); }} catch (e) {{}}"

#: A standard gamepad that is absent until window.__padOn; the test sets its axes.
LATE_PAD = """
window.__padOn = false; window.__axes = [0, 0, 0, 0];
const btns = Array.from({length: 17}, () => ({pressed: false, touched: false, value: 0}));
Object.defineProperty(Navigator.prototype, 'getGamepads', {configurable: true, value: () =>
  window.__padOn ? [{id: 'Study pad (STANDARD GAMEPAD)', index: 0, connected: true, mapping: 'standard',
                     timestamp: performance.now(), axes: window.__axes.slice(),
                     buttons: btns.map((b, i) => i === 4 && window.__padLB ? {pressed: true, touched: true, value: 1} : b)}, null, null, null]
                 : [null, null, null, null]});
"""

#: A SpaceMouse that WebHID only hands out once the page asks for it (a click).
LATE_HID = """
window.__hid = {listeners: [], opened: false};
const dev = {vendorId: 0x256f, productId: 0xc635, productName: 'SpaceMouse Compact (fake)', opened: false,
  open: async () => { dev.opened = true; window.__hid.opened = true; },
  addEventListener: (type, cb) => { if (type === 'inputreport') window.__hid.listeners.push(cb); }};
window.__hid.push = (tx, ty) => {
  const b = new DataView(new ArrayBuffer(6)); b.setInt16(0, tx, true); b.setInt16(2, ty, true);
  for (const cb of window.__hid.listeners) cb({reportId: 1, data: b, device: dev});
};
Object.defineProperty(Navigator.prototype, 'hid', {configurable: true, get: () => ({
  getDevices: async () => [], requestDevice: async () => [dev], addEventListener: () => {}})});
"""


@pytest.fixture(scope="module")
def server():
    from app.web.page import render_page
    from app.session.registry import new_tab_id

    srv = LiveServer()
    keys = srv.app.state.tab_keys

    def study_page(attr: str) -> HTMLResponse:
        tab = new_tab_id()
        return HTMLResponse(render_page(title="study input", page="study-live",
                                        script_attrs={"tab": tab, "key": keys.key_for(tab),
                                                      "study-input": attr}))

    srv.app.add_api_route("/test/study-input", study_page, methods=["GET"])
    srv.start()
    yield srv
    srv.stop()


def open_study_page(browser, server, attr: dict | str, *scripts):
    ctx = browser.new_context(viewport={"width": 1200, "height": 800})
    for s in (PRESET,) + scripts:
        ctx.add_init_script(s)
    page = ctx.new_page()
    page.set_default_timeout(scaled(60) * 1000)
    raw = attr if isinstance(attr, str) else json.dumps(attr)
    page.goto(server.url + "/test/study-input?" + urlencode({"attr": raw}))
    page.locator("#iagf-input-panel").wait_for(state="visible")
    return ctx, page


def session_for(server, page, timeout: float = 60.0):
    deadline = time.monotonic() + scaled(timeout)
    while time.monotonic() < deadline:
        tab = page.evaluate("window.iagfInput.state.tab")
        s = server.registry.get(tab)
        if s is not None and s.snapshot() is not None and page.evaluate("window.iagfInput.state.wsOpen"):
            return s
        time.sleep(0.1)
    raise AssertionError("no live session for the study page")


def wait_lease(session, predicate, timeout: float = 20.0) -> dict:
    deadline = time.monotonic() + scaled(timeout)
    lease = None
    while time.monotonic() < deadline:
        lease = session.status()["lease"]
        if lease and predicate(lease):
            return lease
        time.sleep(0.03)
    raise AssertionError(f"lease never matched: {lease}")


def test_gamepad_study_settings_are_shown_read_only_used_not_stored_and_gate_the_device(browser, server, artifacts):
    study = {"device": "gamepad", "deadzone": 0.2, "sensitivity": 0.8, "deadman": False}
    ctx, page = open_study_page(browser, server, study, LATE_PAD)
    try:
        s = session_for(server, page)
        panel = page.locator("#iagf-input-panel")
        notice = page.locator("#iagf-device-notice")
        notice.wait_for(state="visible")
        assert notice.inner_text() == "Connect your gamepad — press any button"
        # read-only: the study's values as text, no control a participant could change
        assert panel.locator("input, select").count() == 0
        shown = {k: panel.locator(f"[data-study-setting={k}]").inner_text()
                 for k in ("device", "deadzone", "sensitivity", "deadman")}
        assert shown == {"device": "gamepad", "deadzone": "0.20", "sensitivity": "0.80", "deadman": "off"}
        assert page.evaluate("window.iagfInput.settings.deadzone") == 0.2  # not the stored 0.4
        # no gamepad yet: the keyboard does not drive (free play's stored device was the keyboard)
        page.mouse.click(600, 400)
        page.keyboard.down("KeyW")
        time.sleep(1.0)
        assert page.evaluate("window.iagfInput.state.u") == [0, 0]
        assert not s.status()["lease"]["live"]
        page.keyboard.up("KeyW")
        # the pad arrives: the notice goes, and the server gets the study's shaping:
        # |u| = min(1, (0.5 − 0.2) / (1 − 0.2)) · 0.8 = 0.3 (free play's stored settings: 0.05)
        page.evaluate("window.__axes[1] = -0.5; window.__padOn = true")
        lease = wait_lease(s, lambda l: l["live"] and l["u"][0] > 0.1)
        assert lease["u"][0] == pytest.approx(0.3, abs=1e-6) and lease["u"][1] == pytest.approx(0.0, abs=1e-6)
        notice.wait_for(state="hidden")
        assert page.evaluate("window.iagfInput.state.device") == "gamepad"
        # W does not add to the pad's command
        page.keyboard.down("KeyW")
        time.sleep(0.5)
        assert page.evaluate("window.iagfInput.state.u[0]") == pytest.approx(0.3, abs=1e-6)
        page.keyboard.up("KeyW")
        # collapsing the panel stores nothing; free play's stored settings are untouched
        panel.locator(".iagf-head").click(force=True)
        page.wait_for_function("document.getElementById('iagf-input-panel').classList.contains('collapsed')")
        assert page.evaluate("localStorage.getItem('iagf.input')") == STORED
        # headless Chromium draws WebGL in software: the page says so
        render = page.evaluate("window.iagfInput.render")
        assert render["software"] and "swiftshader" in render["renderer"].lower(), render
        panel.locator(".iagf-head").click(force=True)
        soft = page.locator("#iagf-software-notice")
        soft.wait_for(state="visible")
        assert "without a GPU" in soft.inner_text()
        page.screenshot(path=str(artifacts / "browser_study_input_gamepad.png"))
    finally:
        ctx.close()


def test_spacemouse_study_asks_for_the_spacemouse_until_it_is_connected(browser, server, artifacts):
    study = {"device": "spacemouse", "deadzone": 0.0, "sensitivity": 1.0, "deadman": False}
    ctx, page = open_study_page(browser, server, study, LATE_HID, LATE_PAD)
    try:
        s = session_for(server, page)
        notice = page.locator("#iagf-device-notice")
        notice.wait_for(state="visible")
        assert notice.inner_text() == "Connect your SpaceMouse"
        page.screenshot(path=str(artifacts / "browser_study_input_spacemouse.png"))
        # a gamepad is not the study's device: it drives nothing
        page.evaluate("window.__axes[1] = -1; window.__padOn = true")
        time.sleep(1.0)
        assert page.evaluate("window.iagfInput.state.u") == [0, 0]
        assert notice.is_visible()
        page.locator("#iagf-connect-spacemouse").click(force=True)
        page.wait_for_function("window.__hid.opened")
        page.evaluate("window.__hidTimer = setInterval(() => window.__hid.push(0, -175), 16)")
        lease = wait_lease(s, lambda l: l["live"] and l["u"][0] > 0.1)
        assert lease["u"][0] == pytest.approx(0.5, abs=1e-6)  # 175 of 350 counts, no deadzone
        notice.wait_for(state="hidden")
        assert page.evaluate("window.iagfInput.state.device") == "spacemouse"
    finally:
        ctx.close()


@pytest.mark.parametrize("attr, named", [
    ({"device": "keyboard", "deadzone": 0.1, "sensitivity": 1.0, "deadman": False}, "device"),
    ({"device": "gamepad", "deadzone": 0.1, "sensitivity": "1", "deadman": False}, "sensitivity"),
    ("{not json", "not JSON"),
])
def test_a_bad_study_input_drives_nothing_and_says_what_is_wrong(browser, server, attr, named):
    ctx, page = open_study_page(browser, server, attr, LATE_PAD)
    try:
        page.evaluate("window.__axes[1] = -1; window.__padOn = true")
        err = page.locator("#iagf-input-panel .iagf-err")
        err.wait_for(state="visible")
        assert named in err.inner_text()
        time.sleep(0.5)
        assert page.evaluate("window.iagfInput.state.u") == [0, 0]
        assert page.evaluate("localStorage.getItem('iagf.input')") == STORED
    finally:
        ctx.close()


#: Records the input messages the page sends on its websockets.
SENT = """
window.__sent = [];
const _send = WebSocket.prototype.send;
WebSocket.prototype.send = function (d) {
  try { const m = JSON.parse(d); if (m.type === 'input') window.__sent.push(m); } catch (e) {}
  return _send.call(this, d);
};
"""


def test_a_dead_man_study_sends_the_lb_state_and_moves_only_while_it_is_held(browser, server, artifacts):
    """With the study's dead-man on, the page sends ``enable`` (LB held or not) with each gamepad
    reading, so the server's dead-man rule (InputLease.restrict(require_enable=True)) can move the
    arm while LB is held; without it, a dead-man study would hold the arm for good."""
    study = {"device": "gamepad", "deadzone": 0.0, "sensitivity": 1.0, "deadman": True}
    ctx, page = open_study_page(browser, server, study, LATE_PAD, SENT)
    try:
        s = session_for(server, page)
        page.evaluate("window.__axes[1] = -0.5; window.__padOn = true")
        page.wait_for_function("window.__sent.some(m => m.device === 'gamepad')")
        time.sleep(0.5)
        released = page.evaluate("window.__sent.filter(m => m.device === 'gamepad').slice(-5)")
        assert all(m["enable"] is False and m["v"] == [0, 0] for m in released), released
        assert not s.status()["lease"]["live"] or s.status()["lease"]["u"] == [0.0, 0.0]
        page.evaluate("window.__padLB = true")  # LB (button 4) held
        page.wait_for_function("window.__sent.length && window.__sent[window.__sent.length - 1].enable === true")
        lease = wait_lease(s, lambda l: l["live"] and l["u"][0] > 0.1)
        assert lease["u"][0] == pytest.approx(0.5, abs=1e-6)
    finally:
        ctx.close()


def test_a_software_rendering_browser_gets_the_lighter_scene(browser, server, artifacts):
    """Headless Chromium draws WebGL in software; its page says so in the input socket's auth
    message and the server lights that tab's scene without shadow maps or environment map
    (SceneView.use_software_lighting), which the session's view reports."""
    study = {"device": "gamepad", "deadzone": 0.1, "sensitivity": 1.0, "deadman": False}
    ctx, page = open_study_page(browser, server, study, LATE_PAD)
    try:
        s = session_for(server, page)
        assert s.software_gl is True
        deadline = time.monotonic() + scaled(30)
        while not (s.view is not None and s.view.describe().get("software_lighting")):
            assert time.monotonic() < deadline, "the scene was never lit for software rendering"
            time.sleep(0.1)
        # and its 3-D canvas draws without multisampling (viser asks for antialias: true)
        page.wait_for_function("document.querySelector('canvas[data-engine]') !== null", timeout=scaled(30) * 1000)
        attrs = page.evaluate("""() => { const c = document.querySelector('canvas[data-engine]');
          const gl = c.getContext('webgl2') || c.getContext('webgl');
          return gl ? gl.getContextAttributes() : null; }""")
        assert attrs is not None and attrs["antialias"] is False, attrs
        # and the page reports a device pixel ratio of 2/3: viser's adaptive resolution, which
        # lowers a slow canvas to 0.75 × that ratio, then draws it at half the CSS resolution
        assert page.evaluate("window.devicePixelRatio") == pytest.approx(2 / 3, abs=1e-12)
    finally:
        ctx.close()
