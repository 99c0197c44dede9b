"""The dashboard's Watch button in headless Chromium: a researcher signs in, the running
free-play session is listed, Watch opens its read-only live view in a new tab, and the server's
spectator view for that tab is built and drawing the session (asserted on the server)."""

from __future__ import annotations

import time

import httpx
import pytest

from tests.conftest import scaled
from tests.test_spectate import CRED, WATCH, FreePlayTab, server  # noqa: F401  (the fixture)

pytestmark = pytest.mark.browser


def _wait(pred, what: str, timeout: float = 60.0):
    deadline = time.monotonic() + scaled(timeout)
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


def test_watch_button_opens_the_live_view(server, browser, artifacts):  # noqa: F811
    tab = FreePlayTab(server)
    ctx = browser.new_context(viewport={"width": 1400, "height": 900})
    try:
        _wait(lambda: tab.viser.has(WATCH), "the participant's scene")
        page = ctx.new_page()
        page.goto(server.url + "/study/researcher")
        page.fill("#cred", CRED)
        page.click("#login")
        button = page.locator(f'button.spectate[data-id="{tab.tab}"]')
        button.wait_for(timeout=scaled(20) * 1e3)
        with ctx.expect_page(timeout=scaled(20) * 1e3) as popup:
            button.click()
        live = popup.value
        live.wait_for_url("**/study/spectate/**", timeout=scaled(20) * 1e3)
        assert "/study/spectate/" in live.url
        sid = live.url.rsplit("/", 1)[-1]

        def drawing():
            r = httpx.get(f"{server.url}/study/spectate/{sid}/state").json()
            return [v for v in r["spectators"] if v["built"] and v["updates"] > 3]

        _wait(drawing, "the spectator's view to draw")
        assert tab.session.spectators == 1 and tab.session.input_accepted == 0
        page.screenshot(path=str(artifacts / "spectate_dashboard.png"))
    finally:
        ctx.close()
        tab.viser.close()

