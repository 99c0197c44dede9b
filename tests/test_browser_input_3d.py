"""The vertical input in real Chromium (issue #19): E and Q drive up and down in a 3-D
free-play session and do nothing in a planar one; so do the gamepad's right stick and triggers
and the SpaceMouse's third axis (both faked in the page, at rest unless moved).

One page on one server: the session starts planar (the paper's protocol), where E is no drive
key — the page keeps sending two components and the arm's height holds — and is switched to
the 3-D field mode the way the researcher panel's toggle does (``Session.request_dims(3)``);
the page learns the mode from the state messages, shows the vertical controls, and E then
lifts the TCP and Q lowers it, and the gamepad's and SpaceMouse's vertical axes are granted
as u_z. Asserted on the server's side: its input lease (what it
granted) and its simulation's TCP height. Method NA (no assistance), so the height follows the
operator alone; the analytic policies, so the 3-D session needs no trained 3-D ACT weights.
"""

from __future__ import annotations

import time

import pytest
from tests.conftest import LiveServer, scaled
from tests.test_browser_app import FAKE_HID, FAKE_PAD, open_page, session_of

pytestmark = pytest.mark.browser


def _weights3() -> bool:
    from iagf.policies.store import weights_available

    return weights_available(3)


# even the analytic policies' 3-D decision loop reads the 3-D command encoder (encoder3), which
# ships with the 3-D weights (iagf-sa collect --dims 3 && iagf-sa train --dims 3)
needs_weights3 = pytest.mark.skipif(not _weights3(), reason="the 3-D weights (encoder3, act3) "
                                    "are not installed: iagf-sa collect/train --dims 3")

#: How far the TCP must move up (E) and down (Q) [m]: well past the height tracking's noise
#: (sub-millimetre), well inside the 3-D workspace's height range.
RISE_M = 0.02


@pytest.fixture(scope="module")
def server():
    from app.web.server import ServerSettings
    from app.session.trial_engine import FreePlayEngines

    s = LiveServer(settings=ServerSettings(default_method="NA"),
                   make_engine=FreePlayEngines("default", 2, policy="analytic")).start()
    yield s
    s.stop()


def wait_for(what: str, predicate, timeout: float = 20.0):
    deadline = time.monotonic() + scaled(timeout)
    last = None
    while time.monotonic() < deadline:
        ok, last = predicate()
        if ok:
            return last
        time.sleep(0.03)
    raise AssertionError(f"{what}: last seen {last}")


def lease_u(session) -> list[float]:
    return session.status()["lease"]["u"]


def height(session) -> float:
    return float(session.snapshot().z)


def hold(page, key: str, until) -> None:
    page.keyboard.down(key)
    try:
        until()
    finally:
        page.keyboard.up(key)


@needs_weights3
def test_e_and_q_lift_and_lower_the_tcp_in_3d_only(browser, server, artifacts):
    ctx, page = open_page(browser, server, FAKE_PAD, FAKE_HID)
    try:
        page.set_default_timeout(scaled(60) * 1000)
        tab, s = session_of(server, page)
        page.locator("#iagf-input-panel").wait_for(state="attached")
        # --- planar: E is no drive key; the page sends [u_x, u_y], the height holds
        page.wait_for_function("window.iagfInput.state.server !== null")
        assert page.evaluate("window.iagfInput.state.dims") == 2
        assert page.locator("#iagf-hint-3d").is_hidden()
        page.wait_for_function("window.iagfInput.state.raw.spacemouse !== null")
        page.evaluate("window.__hid.push(0, 0, -300)")  # the cap lifted: no axis of a planar page
        page.evaluate("window.__pad.axes[3] = -1")  # right stick up: neither
        z0 = height(s)
        seq0 = s.status()["applied_seq"]

        def planar_e_ignored():
            # the page kept sending while E was held (seq moves on), with two zero components
            u, seq = lease_u(s), s.status()["applied_seq"]
            return seq > seq0 + 30 and u == [0.0, 0.0], (seq, u)

        hold(page, "KeyE", lambda: wait_for("the planar page kept sending zero", planar_e_ignored))
        assert page.evaluate("window.iagfInput.state.u") == [0, 0]
        assert abs(height(s) - z0) < 2e-3, (z0, height(s))
        page.evaluate("window.__hid.push(0, 0, 0); window.__pad.axes[3] = 0")
        # the keyboard does drive here (W), so E was read and ignored, not a dead keyboard
        hold(page, "KeyW", lambda: wait_for("W drives +x", lambda: (lease_u(s)[0] > 0.5, lease_u(s))))
        assert len(lease_u(s)) == 2

        # --- the researcher switches the session to the 3-D field mode (a new trial)
        s.request_dims(3)

        def in_3d():
            st_ = s.status()
            assert st_["alive"] and st_["error"] is None, st_["error"]  # fail at once, not late
            snap = s.snapshot()
            return (snap.dims == 3 and len(snap.x) == 3
                    and page.evaluate("window.iagfInput.state.dims") == 3), snap.dims

        wait_for("the session and its page in 3-D", in_3d, timeout=60)
        hint = page.locator("#iagf-hint-3d")
        assert hint.is_visible() and "E / Q" in hint.inner_text(), hint.inner_text()

        z1 = height(s)

        def up():
            wait_for("E granted as up", lambda: (len(lease_u(s)) == 3 and lease_u(s)[2] > 0.5,
                                                 lease_u(s)))
            wait_for("E lifts the TCP", lambda: (height(s) > z1 + RISE_M, height(s)))

        hold(page, "KeyE", up)
        z2 = height(s)

        def down():
            wait_for("Q granted as down", lambda: (len(lease_u(s)) == 3 and lease_u(s)[2] < -0.5,
                                                   lease_u(s)))
            wait_for("Q lowers the TCP", lambda: (height(s) < z2 - RISE_M, height(s)))

        hold(page, "KeyQ", down)
        # released: the page sends zero again, in three components
        wait_for("released keys stop the command",
                 lambda: (lease_u(s) == [0.0, 0.0, 0.0], lease_u(s)))

        # a text field keeps its keys: E and Q typed there are text, not up and down
        page.evaluate("""() => { const t = document.createElement('input'); t.type = 'text';
          t.id = 'iagf-test-text'; document.body.appendChild(t); t.focus(); }""")
        page.keyboard.type("qeQE")
        assert page.locator("#iagf-test-text").input_value() == "qeQE"
        assert page.evaluate("window.iagfInput.state.u") == [0, 0, 0]
        page.evaluate("document.getElementById('iagf-test-text').remove()")

        # the gamepad: right stick up, RT = up; LT = down (the deadzone and sensitivity apply)
        for setup, sign, what in (("window.__pad.axes[3] = -1", 1, "right stick up"),
                                  ("window.__pad.axes[3] = 0; window.__pad.buttons[7].value = 1", 1, "RT"),
                                  ("window.__pad.buttons[7].value = 0; window.__pad.buttons[6].value = 1", -1, "LT"),
                                  ("window.__pad.buttons[6].value = 0; window.__hid.push(0, 0, -300)", 1, "cap lifted"),
                                  ("window.__hid.push(0, 0, 300)", -1, "cap pressed down")):
            page.evaluate(setup)
            wait_for(f"{what} granted as u_z", lambda: (
                len(lease_u(s)) == 3 and sign * lease_u(s)[2] > 0.5 and abs(lease_u(s)[0]) < 1e-9,
                lease_u(s)))
        page.evaluate("window.__hid.push(0, 0, 0)")
        wait_for("devices at rest", lambda: (lease_u(s) == [0.0, 0.0, 0.0], lease_u(s)))
        page.screenshot(path=str(artifacts / "browser_input_3d.png"))
    finally:
        ctx.close()
