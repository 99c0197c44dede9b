"""Study-tool basics in headless Chromium against the real app on uvicorn (127.0.0.1) over a real
SQLite file: the CAS form (verbal anchors, no slider thumb until touched — measured on the
screenshot's pixels —, missing items listed by number instead of a disabled Submit), the SUS
missing list, the consent page (contact, print, decline recorded) and the researcher's links
(copy button, New link after a reload, loopback warning)."""

from __future__ import annotations

import io

import numpy as np
import pytest

from app.web.server import ServerSettings
from app.study.settings import StudySettings
from iagf.metrics import TrialMetrics
from participants.questionnaires import CAS_KEYS, SUS_KEYS
from participants.storage import StudyStore
from participants.study import PhaseKind, StudyConfig
from tests.conftest import LiveServer

pytestmark = pytest.mark.browser
CRED = "browser-researcher-credential-forms"
BRAND = np.array([0x21, 0x4E, 0x8C])  # the thumb's colour (study-tlx.css)
CONFIG = StudyConfig.shortened(seed=6, scenario_ids=("S1",), breaks=False,
                               contact_name="Dr. A. Researcher", contact_email="a.researcher@example.org")


def _brand_pixels(png: bytes) -> int:
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    return int((np.abs(img - BRAND).sum(axis=2) < 40).sum())


def _prepare(db: str) -> tuple[str, str, int, int]:
    """Two participants: one whose next step is the first CAS (block 1's trials done), one new."""
    store = StudyStore(db)
    sid = store.create_study(CONFIG)
    p, token = store.create_participant(sid)
    store.record_consent(p.id, CONFIG.consent.version)
    store.mark_phase_done(p.id, PhaseKind.TUTORIAL)
    store.mark_phase_done(p.id, PhaseKind.PRACTICE)
    for t in store.trials(p.id):
        if t.device_block == 0:
            store.start_trial(p.id, t.index)
            store.finish_trial(p.id, t.index, status="completed", duration_s=10.0,
                               metrics=TrialMetrics(completion_time=10.0, disagreement=0.2,
                                                    alignment_time=2.0, min_manipulability=0.05))
    q, fresh = store.create_participant(sid)
    store.close()
    return token, fresh, p.id, q.id


@pytest.fixture
def forms_server(tmp_path):
    db = str(tmp_path / "study.sqlite")
    token, fresh, pid, qid = _prepare(db)
    settings = ServerSettings(study=StudySettings(db=db, researcher_token=CRED,
                                                  output_dir=str(tmp_path / "out"), config=CONFIG))
    server = LiveServer(settings=settings).start()
    yield server, db, token, fresh, pid, qid
    server.stop()


def _click_at(page, name: str, frac: float) -> None:
    """Click the slider ``name`` at ``frac`` of its width (scrolled into view first)."""
    loc = page.locator(f'input[name="{name}"]')
    loc.scroll_into_view_if_needed()
    box = loc.bounding_box()
    page.mouse.click(box["x"] + frac * box["width"], box["y"] + box["height"] / 2)


def _answers(db: str, pid: int, instrument: str) -> dict[str, float]:
    store = StudyStore(db)
    try:
        return {r["item"]: r["value"] for r in store.answers(pid) if r["instrument"] == instrument}
    finally:
        store.close()


def test_cas_and_sus_forms_in_chromium(browser, forms_server, artifacts):
    server, db, token, _fresh, pid, _qid = forms_server
    ctx = browser.new_context(viewport={"width": 1200, "height": 900})
    page = ctx.new_page()
    try:
        page.goto(f"{server.url}/study/#t={token}")
        page.locator("h2", has_text="Communicative Assistance Scale — Mode 1").wait_for(timeout=15_000)
        assert page.locator("#form .item[data-key]").count() == 8
        # verbal anchors at the ends (Q1–Q7 agreement, Q8 a rating), no bare 0 / 100
        q1 = page.locator('.item[data-key="Q1"] .slider').inner_text()
        assert "Strongly disagree" in q1 and "Strongly agree" in q1
        q8 = page.locator('.item[data-key="Q8"] .slider').inner_text()
        assert "Very poor" in q8 and "Excellent" in q8
        # no thumb before touching (none of its colour on the slider)
        sl = page.locator('input[name="Q1"]')
        assert _brand_pixels(sl.screenshot()) == 0
        page.screenshot(path=str(artifacts / "study_cas_untouched.png"), full_page=True)
        submit = page.locator("#submit")
        assert submit.is_enabled()
        # rate all but items 3 and 7 by clicking on their lines (Q5 exactly in the middle)
        for i, k in enumerate(CAS_KEYS):
            if k in ("Q3", "Q7"):
                continue
            _click_at(page, k, 0.5 if k == "Q5" else 0.1 + 0.1 * i)
        sl.scroll_into_view_if_needed()
        assert _brand_pixels(sl.screenshot()) > 20  # the thumb shows where it was put
        assert "nothumb" in page.locator('input[name="Q3"]').get_attribute("class")
        submit.click()
        assert page.locator("#form-missing").inner_text() == "Please answer items 3, 7 before submitting."
        assert page.locator(".item.missing").count() == 2
        page.screenshot(path=str(artifacts / "study_cas_missing.png"), full_page=True)
        assert _answers(db, pid, "CAS") == {}  # nothing was sent
        for k in ("Q3", "Q7"):
            _click_at(page, k, 0.9)
        shown = page.evaluate("Object.fromEntries([...document.querySelectorAll('input.tlx-range')]"
                              ".map(i => [i.name, Number(i.value)]))")
        submit.click()
        page.locator("h2", has_text="System Usability Scale — Mode 1").wait_for(timeout=10_000)
        assert _answers(db, pid, "CAS") == shown
        assert shown["Q3"] > 80 and shown["Q1"] < 20
        # SUS: answer all but item 4; the list names it by number
        for i, k in enumerate(SUS_KEYS):
            if i != 3:
                page.locator(f"#{k}-3").check()
        page.locator("#submit").click()
        assert page.locator("#form-missing").inner_text() == "Please answer item 4 before submitting."
        assert _answers(db, pid, "SUS") == {}
        page.locator(f"#{SUS_KEYS[3]}-5").check()
        page.locator("#submit").click()
        page.locator("h2", has_text="Mode 2").wait_for(timeout=10_000)
        assert _answers(db, pid, "SUS")[SUS_KEYS[3]] == 5
    finally:
        ctx.close()


def test_consent_decline_and_researcher_links_in_chromium(browser, forms_server, artifacts):
    server, db, _token, fresh, _pid, qid = forms_server
    ctx = browser.new_context(viewport={"width": 1200, "height": 900})
    page = ctx.new_page()
    try:
        # the researcher: sign in on the loopback address → the warning; New link → copy
        page.goto(f"{server.url}/study/researcher")
        page.fill("#cred", CRED)
        page.click("#login")
        page.locator("button.new-link").first.wait_for(timeout=15_000)
        warning = page.locator("#link-warning")
        assert warning.is_visible() and "--public-url" in warning.inner_text()
        page.reload()  # the link can be re-issued after a reload (nothing kept in the page)
        page.locator("button.new-link").first.wait_for(timeout=15_000)
        page.on("dialog", lambda d: d.accept())
        code = page.locator("button.new-link").nth(1).get_attribute("data-code")  # the new one
        page.locator(f'button.new-link[data-code="{code}"]').click()
        link = page.locator("#participant-link")
        link.wait_for(timeout=10_000)
        url = link.inner_text()
        assert url.startswith(f"{server.url}/study/#t=")
        page.click("#copy-link")
        page.locator("#copy-status").wait_for(timeout=5_000)
        assert page.locator("#copy-status").inner_text() in ("Copied.", "Selected — press Ctrl+C to copy.")
        page.screenshot(path=str(artifacts / "study_researcher_new_link.png"), full_page=True)

        # the old link no longer opens the study; the new one does, at consent
        old = page.context.new_page()
        old.goto(f"{server.url}/study/#t={fresh}")
        old.locator("#error").filter(has_text="unknown participant token").wait_for(timeout=10_000)
        old.close()
        page.goto(url)
        page.locator("h2", has_text="Informed consent").wait_for(timeout=15_000)
        text = page.locator("#consent-text").inner_text()
        for words in ("gamepad", "3D mouse", "keyboard", "Dr. A. Researcher", "a.researcher@example.org"):
            assert words in text, words
        assert page.locator("#print-consent").is_visible()
        page.screenshot(path=str(artifacts / "study_consent.png"), full_page=True)
        # the printable copy: the whole text with contact and version, no buttons or progress
        page.emulate_media(media="print")
        assert not page.locator("#agree").is_visible() and not page.locator("#steps").is_visible()
        assert page.locator(".consent-text").evaluate("e => e.scrollHeight <= e.clientHeight + 1")
        assert page.locator(".consent-contact").is_visible()
        page.screenshot(path=str(artifacts / "study_consent_print.png"), full_page=True)
        page.emulate_media(media="screen")
        page.click("#decline")
        page.locator("#declined").wait_for(timeout=10_000)
        assert page.evaluate("window.iagfStudyStep.kind") == "declined"
        page.screenshot(path=str(artifacts / "study_declined.png"), full_page=True)
        page.reload()  # declining is final: the page says so again
        page.locator("#declined").wait_for(timeout=10_000)
        store = StudyStore(db)
        try:
            assert store.participant(qid).declined
        finally:
            store.close()
    finally:
        ctx.close()
