"""End to end: the real server on a free port, the page in headless Debian Chromium.

Devices are faked in the page (init scripts): a standard-mapping gamepad behind
Navigator.prototype.getGamepads, a 3Dconnexion SpaceMouse behind navigator.hid. Every test
asserts on what the server's simulation did (the session registry's API), not on the page.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from tests.conftest import scaled

pytestmark = pytest.mark.browser

FAKE_PAD = """
window.__pad = {axes: [0, 0, 0, 0], buttons: Array.from({length: 17}, () => ({pressed: false, touched: false, value: 0}))};
Object.defineProperty(Navigator.prototype, 'getGamepads', {configurable: true, value: () => [{
  id: 'Xbox 360 Controller (STANDARD GAMEPAD)', index: 0, connected: true, mapping: 'standard',
  timestamp: performance.now(), axes: window.__pad.axes.slice(), buttons: window.__pad.buttons}, null, null, null]});
"""

FAKE_HID = """
window.__hid = {listeners: [], opened: false};
const dev = {vendorId: 0x256f, productId: 0xc635, productName: 'SpaceMouse Compact (fake)', opened: false,
  open: async () => { dev.opened = true; window.__hid.opened = true; },
  addEventListener: (type, cb) => { if (type === 'inputreport') window.__hid.listeners.push(cb); }};
window.__hid.push = (tx, ty, tz) => {
  const b = new DataView(new ArrayBuffer(6)); b.setInt16(0, tx, true); b.setInt16(2, ty, true); b.setInt16(4, tz || 0, true);
  for (const cb of window.__hid.listeners) cb({reportId: 1, data: b, device: dev});
};
Object.defineProperty(Navigator.prototype, 'hid', {configurable: true, get: () => ({
  getDevices: async () => [dev], requestDevice: async () => [dev], addEventListener: () => {}})});
"""


def session_of(server, page, timeout: float = 60.0):
    timeout = scaled(timeout)
    """The page's tab id and its live session once its scene is built."""
    deadline = time.monotonic() + timeout
    tab = None
    while time.monotonic() < deadline:
        tab = page.evaluate("window.iagfInput && window.iagfInput.state.tab")
        s = server.registry.get(tab) if tab else None
        if s is not None and s.snapshot() is not None and s.view is not None:
            if page.evaluate("window.iagfInput.state.wsOpen"):
                return tab, s
        time.sleep(0.1)
    raise AssertionError(f"no live session with a built scene for tab {tab}")


def x_of(session) -> np.ndarray:
    return np.array(session.snapshot().x)


def wait_moved(session, x0, direction, *, dist=0.02, timeout=20.0) -> np.ndarray:
    timeout = scaled(timeout)
    d = np.asarray(direction, float)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        dx = x_of(session) - x0
        if dx @ d > dist:
            return dx
        time.sleep(0.05)
    raise AssertionError(f"EE did not move along {direction}: moved {x_of(session) - x0}")


def lease_goes_live(session, timeout: float = 20.0) -> bool:
    timeout = scaled(timeout)
    """Whether the device's stream keeps (re)granting the lease: live within ``timeout`` s.

    A starved headless browser can leave a gap longer than the 150 ms lease between two of its
    60 Hz sends — seconds long while the first page of a run builds its scene in software
    WebGL — so one instantaneous read may catch a lapse; the lease must come back."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if session.status()["lease"]["live"]:
            return True
        time.sleep(0.02)
    return False


def open_page(browser, server, *scripts):
    ctx = browser.new_context(viewport={"width": 1400, "height": 900})
    for s in scripts:
        ctx.add_init_script(s)
    page = ctx.new_page()
    page.goto(server.url + "/")
    return ctx, page


def test_gamepad_moves_the_ee_and_the_scene_has_the_overlay(browser, live_server, artifacts):
    ctx, page = open_page(browser, live_server, FAKE_PAD)
    try:
        tab, s = session_of(live_server, page)
        assert page.url.endswith("/session/" + tab)
        x0 = x_of(s)
        page.evaluate("window.__pad.axes[0] = 1")  # stick right -> -y
        dx = wait_moved(s, x0, (0.0, -1.0))
        # the commanded direction dominates (IAGF-SA blends in the robot's pull toward a goal)
        assert abs(dx[0]) < abs(dx[1]), dx
        assert lease_goes_live(s), s.status()["lease"]
        scene = s.status()["scene"]
        assert scene["built"] and "panda_hand" in scene["bodies"] and scene["goals"] == 3
        assert set(scene["overlay"]) == {"IntGF", "SinGF", "fused"}
        assert set(scene["arrows"]) == {"v_h", "v_r"}
        # while the operator steers, the fused field is drawn (IAGF-SA) and the scene keeps
        # being published: no crash in the publisher
        deadline = time.monotonic() + scaled(20)
        while not s.status()["scene"]["overlay"]["fused"]["visible"] and time.monotonic() < deadline:
            time.sleep(0.1)
        st = s.status()
        assert st["scene"]["overlay"]["fused"]["visible"] and st["scene"]["overlay"]["fused"]["segments"] > 10
        published = st["publishes"]
        deadline = time.monotonic() + scaled(10)
        while s.status()["publishes"] < published + 10 and time.monotonic() < deadline:
            time.sleep(0.05)
        st = s.status()
        assert st["error"] is None and st["publishes"] >= published + 10, st["publishes"]
        # the page shows our panel and the researcher GUI
        # (waited for: viser builds its GUI panel a moment after the scene on a busy machine)
        page.locator("#iagf-input-panel").wait_for(state="visible", timeout=scaled(30) * 1000)
        page.get_by_text("Field overlay").first.wait_for(state="visible", timeout=scaled(30) * 1000)
        page.get_by_text("Xbox 360 Controller", exact=False).first.wait_for(state="visible", timeout=scaled(30) * 1000)
        page.screenshot(path=str(artifacts / "browser_gamepad.png"))
    finally:
        ctx.close()


def test_keyboard_moves_the_ee(browser, live_server):
    ctx, page = open_page(browser, live_server)
    try:
        tab, s = session_of(live_server, page)
        x0 = x_of(s)
        page.mouse.click(700, 450)  # focus the canvas, where viser's camera keys live
        page.keyboard.down("KeyW")  # W -> +x (away from the base)
        try:
            dx = wait_moved(s, x0, (1.0, 0.0))
        finally:
            page.keyboard.up("KeyW")
        assert abs(dx[1]) < 0.5 * dx[0], dx
    finally:
        ctx.close()


def test_spacemouse_moves_the_ee(browser, live_server):
    ctx, page = open_page(browser, live_server, FAKE_HID)
    try:
        tab, s = session_of(live_server, page)
        page.wait_for_function("window.__hid && window.__hid.opened", timeout=scaled(20) * 1000)
        x0 = x_of(s)
        # push the cap away from the operator (ty < 0) -> +x, keep pushing like a real device
        page.evaluate("window.__hidTimer = setInterval(() => window.__hid.push(0, -350, 0), 16)")
        dx = wait_moved(s, x0, (1.0, 0.0))
        assert abs(dx[1]) < 0.5 * dx[0], dx
        assert lease_goes_live(s), s.status()["lease"]
        assert page.evaluate("window.iagfInput.state.device") == "spacemouse"
    finally:
        ctx.close()


def test_reload_gives_a_new_session_and_ends_the_old(browser, live_server):
    ctx, page = open_page(browser, live_server, FAKE_PAD)
    try:
        old_tab, _ = session_of(live_server, page)
        page.reload()
        new_tab, s = session_of(live_server, page)
        assert new_tab != old_tab
        deadline = time.monotonic() + scaled(10)
        while live_server.registry.get(old_tab) is not None and time.monotonic() < deadline:
            time.sleep(0.05)
        ended = live_server.registry.find_ended(old_tab)
        assert ended is not None and ended["end_reason"] == "disconnected"
        x0 = x_of(s)
        page.evaluate("window.__pad.axes[1] = -1")  # stick up -> +x
        wait_moved(s, x0, (1.0, 0.0))
    finally:
        ctx.close()


def test_lease_holds_the_arm_when_input_stops_or_the_tab_hides(browser, live_server):
    ctx, page = open_page(browser, live_server, FAKE_PAD)
    try:
        tab, s = session_of(live_server, page)
        x0 = x_of(s)
        page.evaluate("window.__pad.axes[1] = -1")
        wait_moved(s, x0, (1.0, 0.0), dist=0.01)
        # the page stops sending; the last input it sent carries seq ≤ its counter now (a starved
        # browser may still deliver inputs it sent before the pause, and the lease may lapse
        # between them: the lapse that counts is the one after the last of them)
        last = page.evaluate("(() => { window.iagfInput.pause(true); return window.iagfInput.state.seq; })()")
        # wait for the server's loop to observe the lapse (its state, not a fixed sleep)
        deadline = time.monotonic() + scaled(10)
        def new_stale() -> list:
            return [e for e in s.lease_events() if e.reason == "stale" and e.seq == last]

        while not new_stale() and time.monotonic() < deadline:
            time.sleep(0.02)
        assert new_stale(), "the server never observed the lease go stale"
        ev = new_stale()[0]
        assert ev.expired_at - ev.last_input_at == pytest.approx(0.150, abs=1e-9)
        assert ev.observed_at >= ev.expired_at  # observed after the rule's expiry, never before
        while s.snapshot().lease.live and time.monotonic() < deadline:
            time.sleep(0.02)
        snap = s.snapshot()
        assert not snap.lease.live and np.hypot(*snap.v_h) == 0.0
        # the arm comes to rest (it decelerates from the motion it had) and then holds — judged
        # in simulated time and the arm's own velocity, so a slow machine changes nothing
        rest_deadline = time.monotonic() + scaled(20)
        while np.hypot(*s.snapshot().x_dot) > 0.002 and time.monotonic() < rest_deadline:
            time.sleep(0.02)
        rest = s.snapshot()
        assert np.hypot(*rest.x_dot) <= 0.002, "the arm did not come to rest without input"
        while s.snapshot().t < rest.t + 0.5 and time.monotonic() < rest_deadline + scaled(10):
            time.sleep(0.05)
        held = s.snapshot()
        assert held.t >= rest.t + 0.5
        assert np.linalg.norm(held.x - rest.x) < 0.005  # the arm holds for 0.5 s of simulation
        # sending again moves; hiding the tab revokes the lease at once
        page.evaluate("window.iagfInput.pause(false)")
        wait_moved(s, x_of(s), (1.0, 0.0), dist=0.01)
        page.evaluate("""Object.defineProperty(document, 'hidden', {configurable: true, get: () => true});
                         document.dispatchEvent(new Event('visibilitychange'));""")
        deadline = time.monotonic() + scaled(5)
        while s.snapshot().lease.reason != "hidden" and time.monotonic() < deadline:
            time.sleep(0.02)
        assert s.snapshot().lease.reason == "hidden"
    finally:
        ctx.close()
