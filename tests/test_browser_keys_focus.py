"""The drive keys keep driving after any control is used (issue 20), in real Chromium.

Every control of the free-play page is used the way a person does it — viser's method dropdown
(opened, and an option chosen), the overlay checkboxes, the Restart button; our input panel's
device menu, sliders, checkboxes and its SpaceMouse button — and then the keyboard drives:
the server's input lease must carry the key's deflection (it saw the motion), the arm must
move, and no control's value may change from the keys (no "NAsd" typed into the dropdown, no
checkbox toggled by Space, no slider stepped by an arrow). A text field keeps its keys.
"""

from __future__ import annotations

import re
import time

import pytest
from tests.conftest import scaled
from tests.test_browser_app import open_page, session_of, wait_moved, x_of

pytestmark = pytest.mark.browser

#: Clicks are forced (no wait for two stable animation frames: a page drawn in software on a
#: busy host draws one every second or two); each still lands on the control's centre.

#: Every form control's value (checkboxes: checked) keyed by a stable description.
VALUES = """() => {
  const out = {};
  document.querySelectorAll('input, select, textarea').forEach((e, i) => {
    if (e.type === 'hidden') return;
    const key = (e.dataset.setting || e.getAttribute('aria-label') || e.closest('label, .mantine-InputWrapper-root, [class*=Checkbox-root]')?.textContent || e.type || '').trim().slice(0, 40) + '#' + i;
    out[key] = (e.type === 'checkbox' || e.type === 'radio') ? e.checked : e.value;
  });
  return out;
}"""

DRIVE_KEYS = ["KeyA", "KeyS", "KeyD", "ArrowUp", "ArrowDown", "ArrowLeft", "ArrowRight", "Space"]


def server_sees(session, predicate, timeout: float = 20.0) -> dict:
    """Wait until the session's input lease satisfies ``predicate``; return the lease."""
    deadline = time.monotonic() + scaled(timeout)
    lease = None
    while time.monotonic() < deadline:
        lease = session.status()["lease"]
        if lease and predicate(lease):
            return lease
        time.sleep(0.03)
    raise AssertionError(f"the server never saw the key's command: lease {lease}")


def drive_and_check(page, what: str) -> None:
    """Hold W until the page's input script commands +x, press the other drive keys, and check
    that no control's value changed meanwhile and that focus left the control."""
    before = page.evaluate(VALUES)
    page.keyboard.down("KeyW")
    try:
        page.wait_for_function("window.iagfInput.state.u[0] > 0.5")
    finally:
        page.keyboard.up("KeyW")
    for k in DRIVE_KEYS:
        page.keyboard.press(k)
    after = page.evaluate(VALUES)
    changed = {k: (before[k], after.get(k)) for k in before if after.get(k) != before[k]}
    assert not changed, f"after {what}, the drive keys changed {changed}"
    active = page.evaluate("document.activeElement && document.activeElement.tagName")
    assert active in ("CANVAS", "BODY"), f"after {what}, focus stayed on a {active}"


def toggle_twice(page, box) -> None:
    """Click a checkbox, wait for it to flip, click it back and wait for that (viser echoes a
    GUI value through the server: the next click waits for the echo)."""
    initial = box.is_checked()
    for want in (not initial, initial):
        box.click(force=True)
        deadline = time.monotonic() + scaled(60)
        retry_at = time.monotonic() + scaled(10)
        while box.is_checked() != want:
            assert time.monotonic() < deadline, "the checkbox did not flip"
            if time.monotonic() > retry_at:  # a click lost while a loaded page re-rendered the
                box.click(force=True)        # panel: the box still shows the old value, click again
                retry_at = time.monotonic() + scaled(10)
            time.sleep(0.05)
        time.sleep(0.3)


def server_drives(page, session, x0) -> None:
    """S held: the server's lease carries −x and the arm moves (toward the base, away from the
    box's far edge that W may have reached); Space held: the lease grasps."""
    page.keyboard.down("KeyS")
    try:
        server_sees(session, lambda lease: lease["u"][0] < -0.5)
        wait_moved(session, x0, (-1.0, 0.0), dist=0.01)
    finally:
        page.keyboard.up("KeyS")
    page.keyboard.down("Space")
    try:
        server_sees(session, lambda lease: lease["grasp"])
    finally:
        page.keyboard.up("Space")


def test_keys_drive_after_every_control_of_the_free_play_page(browser, live_server, artifacts):
    ctx, page = open_page(browser, live_server)
    try:
        page.set_default_timeout(scaled(60) * 1000)  # a page drawn in software on a busy host
        tab, s = session_of(live_server, page)
        page.get_by_text("Field overlay").first.wait_for(state="visible", timeout=scaled(30) * 1000)
        # viser's method dropdown: opened, then driven (the key closes it and is not typed in) …
        combo = page.locator("input.mantine-Select-input[value='IAGF-SA']").first
        try:
            combo.click(force=True)
        except Exception:
            page.screenshot(path=str(artifacts / "browser_keys_focus_fail.png"))
            raise
        drive_and_check(page, "opening the method dropdown")
        assert combo.input_value() == "IAGF-SA"
        # … and an option chosen from it (the same method: nothing restarts)
        combo.click(force=True)
        page.get_by_role("option", name="IAGF-SA", exact=True).click(force=True)
        drive_and_check(page, "choosing a method")
        assert s.method == "IAGF-SA"
        server_drives(page, s, x_of(s))
        # viser's overlay checkboxes (each clicked twice: back to its value) and Restart
        for name in ("Fused field", "IntGF (intent)", "SinGF (singularity)", "Direction arrows"):
            toggle_twice(page, page.get_by_label(name, exact=True))
            drive_and_check(page, f"the {name!r} checkbox")
        page.locator("button", has_text=re.compile(r"^Restart")).first.click(force=True)
        drive_and_check(page, "Restart")
        # our input panel: device menu, sliders, checkboxes, the SpaceMouse button
        panel = page.locator("#iagf-input-panel")
        panel.locator("select[data-setting=device]").select_option("auto")
        drive_and_check(page, "the device menu")
        for key in ("deadzone", "sensitivity"):
            panel.locator(f"input[data-setting={key}]").click(force=True)
            drive_and_check(page, f"the {key} slider")
        for key in ("deadman", "rumble", "keyboard"):
            toggle_twice(page, panel.locator(f"input[data-setting={key}]"))
            drive_and_check(page, f"the {key} checkbox")
        panel.locator("#iagf-connect-spacemouse").click(force=True)
        drive_and_check(page, "Connect SpaceMouse")
        server_drives(page, s, x_of(s))
        # the live plots scroll on a fixed x range [−10, 0] s (one redraw per update, see
        # app.view.panel.build_plots): every chart built once, its x scale never re-fit to the data
        page.wait_for_function("""() => { const u = Object.values((window.__viserTestpoints || {}).uplots || {});
          return u.length >= 3 && u.every(p => p.chart.data[0].length > 5); }""")
        plots = page.evaluate("""() => Object.values(window.__viserTestpoints.uplots).map(p => ({
          created: p.createCount, min: p.chart.scales.x.min, max: p.chart.scales.x.max,
          last: p.chart.data[0][p.chart.data[0].length - 1], first: p.chart.data[0][0]}))""")
        for p in plots:
            assert p["created"] == 1 and (p["min"], p["max"]) == (-10, 0), plots
            assert p["last"] == 0 and -10 <= p["first"] < 0, plots
        page.screenshot(path=str(artifacts / "browser_keys_focus.png"))
    finally:
        ctx.close()


def test_a_text_field_keeps_its_keys(browser, live_server):
    """Typing in a text field types: the keys reach it and do not drive."""
    ctx, page = open_page(browser, live_server)
    try:
        tab, s = session_of(live_server, page)
        page.evaluate("""() => { const t = document.createElement('input'); t.id = 'note';
                                 t.type = 'text';
                                 t.style.cssText = 'position:fixed;top:8px;left:420px;z-index:3000';
                                 document.body.appendChild(t); }""")
        page.locator("#note").click(force=True)
        page.keyboard.type("wasd ")
        time.sleep(0.3)
        assert page.locator("#note").input_value() == "wasd "
        assert page.evaluate("window.iagfInput.state.u") == [0, 0]
        assert page.evaluate("document.activeElement.id") == "note"  # focus was not taken away
    finally:
        ctx.close()
