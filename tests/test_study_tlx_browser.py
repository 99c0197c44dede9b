"""The NASA-TLX form in headless Chromium against the real app on uvicorn (127.0.0.1) over a real
SQLite file: standard anchors, no slider thumb until touched (measured on the screenshot's pixels),
unanswered items listed by name instead of a silently disabled submit, and what the page sends is
what the store holds."""

from __future__ import annotations

import io

import numpy as np
import pytest

from app.web.server import ServerSettings
from app.study.settings import StudySettings
from iagf.metrics import TrialMetrics
from participants.questionnaires import TLX_KEYS, TLX_NAMES
from participants.schedule import make_schedule
from participants.storage import StudyStore
from participants.study import PhaseKind, StudyConfig
from tests.conftest import LiveServer
from tests.study_synth import questionnaire_forms

pytestmark = pytest.mark.browser
CRED = "browser-researcher-credential-tlx"
BRAND = np.array([0x21, 0x4E, 0x8C])  # the thumb's colour (study-tlx.css)


def _prepare(db: str, config: StudyConfig) -> tuple[str, int]:
    """A participant whose next step is the first TLX (device block 1 done, CAS + SUS of Mode 1)."""
    store = StudyStore(db)
    sid = store.create_study(config)
    p, token = store.create_participant(sid)
    store.record_consent(p.id, config.consent.version)
    store.mark_phase_done(p.id, PhaseKind.TUTORIAL)
    store.mark_phase_done(p.id, PhaseKind.PRACTICE)
    for t in store.trials(p.id):
        if t.device_block == 0:
            store.start_trial(p.id, t.index)
            store.finish_trial(p.id, t.index, status="completed", duration_s=10.0,
                               metrics=TrialMetrics(completion_time=10.0, disagreement=0.2,
                                                  alignment_time=2.0, min_manipulability=0.05))
    sched = make_schedule(config, p.ordinal)
    m1 = sched.method_order[0].value
    cas, sus = questionnaire_forms(m1, np.random.default_rng(0))
    dev = sched.device_order[0].value
    store.submit_answers(p.id, device=dev, method=m1, response=cas)
    store.submit_answers(p.id, device=dev, method=m1, response=sus)
    store.close()
    return token, p.id


def _brand_pixels(png: bytes) -> int:
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    return int((np.abs(img - BRAND).sum(axis=2) < 40).sum())


@pytest.fixture
def tlx_server(tmp_path):
    config = StudyConfig.shortened(seed=6, scenario_ids=("S1",), tlx="weighted")
    db = str(tmp_path / "study.sqlite")
    token, pid = _prepare(db, config)
    settings = ServerSettings(study=StudySettings(db=db, researcher_token=CRED,
                                                  output_dir=str(tmp_path / "out"), config=config))
    server = LiveServer(settings=settings).start()
    yield server, db, token, pid
    server.stop()


def _tlx_rows(db: str, pid: int) -> dict[str, float]:
    store = StudyStore(db)
    try:
        return {r["item"]: r["value"] for r in store.answers(pid) if r["instrument"] == "TLX"}
    finally:
        store.close()


def test_tlx_form_in_chromium(browser, tlx_server, artifacts):
    server, db, token, pid = tlx_server
    ctx = browser.new_context(viewport={"width": 1200, "height": 900})
    page = ctx.new_page()
    try:
        page.goto(f"{server.url}/study/#t={token}")
        page.locator("h2", has_text="NASA Task Load Index — Mode 1").wait_for(timeout=15_000)
        items = page.locator("#form .item[data-key]")
        assert items.count() == 6 + 15
        # the standard anchors, Performance from Perfect to Failure
        for k in TLX_KEYS:
            row = page.locator(f'.item[data-key="{k}"] .slider').inner_text()
            assert TLX_NAMES[k] in page.locator(f'.item[data-key="{k}"]').inner_text()
            lo, hi = ("Perfect", "Failure") if k == "PE" else ("Very Low", "Very High")
            assert lo in row and hi in row, (k, row)
        # no thumb before touching: none of its colour on the slider; it appears once touched
        sl = page.locator('input[name="MD"]')
        before = _brand_pixels(sl.screenshot())
        assert before == 0
        submit = page.locator("#submit")
        assert submit.is_enabled()
        page.screenshot(path=str(artifacts / "study_tlx_untouched.png"), full_page=True)
        # submitting with nothing answered lists every item by name; nothing reaches the store
        submit.click()
        missing = page.locator("#tlx-missing").inner_text()
        for k in TLX_KEYS:
            assert TLX_NAMES[k] in missing
        assert "pair 1 (Mental Demand or Physical Demand)" in missing
        assert _tlx_rows(db, pid) == {}
        # rate five subscales by clicking on their lines (one exactly in the middle), leave Effort
        fractions = {"MD": 0.8, "PD": 0.2, "TD": 0.5, "PE": 0.1, "FR": 0.65}
        for k, frac in fractions.items():
            box = page.locator(f'input[name="{k}"]').bounding_box()
            page.mouse.click(box["x"] + frac * box["width"], box["y"] + box["height"] / 2)
        assert _brand_pixels(sl.screenshot()) > 20  # the thumb now shows where the participant put it
        assert "nothumb" in page.locator('input[name="EF"]').get_attribute("class")
        # answer every pair but the last (the first-named subscale each time)
        pair_keys = page.evaluate("window.iagfStudyStep.form.pairs.map(p => p.key)")
        for key in pair_keys[:-1]:
            page.locator(f'#pair-{key}-{key.split("-")[0]}').check()
        submit.click()
        missing = page.locator("#tlx-missing").inner_text()
        assert "Effort" in missing and "pair 15 (Effort or Frustration)" in missing
        assert "Mental Demand" not in missing and "Temporal Demand" not in missing  # TD: clicked at 50
        assert page.locator('.item.missing').count() == 2
        assert _tlx_rows(db, pid) == {}
        box = page.locator('input[name="EF"]').bounding_box()
        page.mouse.click(box["x"] + 0.35 * box["width"], box["y"] + box["height"] / 2)
        page.locator(f'#pair-{pair_keys[-1]}-FR').check()
        shown = page.evaluate("Object.fromEntries([...document.querySelectorAll('input.tlx-range')]"
                              ".map(i => [i.name, Number(i.value)]))")
        page.screenshot(path=str(artifacts / "study_tlx_answered.png"), full_page=True)
        submit.click()
        page.locator("h2", has_text="Mode 2").wait_for(timeout=10_000)  # the next form: CAS of Mode 2
        rows = _tlx_rows(db, pid)
        assert {k: rows[k] for k in TLX_KEYS} == shown
        assert shown["MD"] > 65 and shown["PD"] < 35 and shown["PE"] < 25
        assert rows["EF-FR"] == 1.0 and rows["MD-PD"] == 0.0
        assert sum(rows[f"w{k}"] for k in TLX_KEYS) == 15 and rows["wMD"] == 5
        text = page.evaluate("document.body.innerText")
        for hidden in ("IAGF", "NA ", "SA ", "Method"):
            assert hidden not in text, hidden
    finally:
        ctx.close()
