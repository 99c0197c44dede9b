"""CAS and SUS: items, scoring on known patterns, and every validation error."""

import math
import re

import pytest

from participants.questionnaires import (
    CAS_ITEMS, CAS_KEYS, SUS_ITEMS, SUS_KEYS, QuestionnaireError, definition, sus_score,
    validate, validate_cas, validate_sus,
)


def test_cas_items_are_the_papers():
    assert len(CAS_ITEMS) == 8
    assert CAS_ITEMS[0] == "The robot helped me during the task."
    assert CAS_ITEMS[3] == "I was able to perceive the robot’s cues."
    assert CAS_ITEMS[7] == "Please rate your overall collaboration."
    paper = open("/work/shared/paper/iagf-sa-paper.tex", encoding="utf-8").read() \
        if __import__("os").path.exists("/work/shared/paper/iagf-sa-paper.tex") else None
    if paper:
        for i, item in enumerate(CAS_ITEMS):
            assert f"\\textit{{Q{i + 1}.}} {item}" in paper


def test_sus_items_standard_order():
    assert len(SUS_ITEMS) == 10
    assert SUS_ITEMS[0].startswith("I think that I would like to use this system frequently")
    assert SUS_ITEMS[9].startswith("I needed to learn a lot of things")
    assert [i["key"] for i in definition("SUS")["items"]] == list(SUS_KEYS)


@pytest.mark.parametrize("pattern, score", [
    ([3] * 10, 50.0),
    ([5, 1] * 5, 100.0),
    ([1, 5] * 5, 0.0),
    ([5] * 10, 50.0),
    ([1] * 10, 50.0),
    ([4, 2, 4, 2, 4, 2, 4, 2, 4, 2], 75.0),
    ([5, 1, 5, 1, 5, 1, 5, 1, 5, 2], 97.5),
])
def test_sus_score_known_patterns(pattern, score):
    assert sus_score(pattern) == score


def cas(v=50):
    return {k: v for k in CAS_KEYS}, {k: True for k in CAS_KEYS}


def test_valid_forms():
    a, t = cas(70)
    r = validate_cas(a, t)
    assert r.values() == (70.0,) * 8
    r = validate_sus({k: 3 for k in SUS_KEYS})
    assert sus_score(r.values()) == 50.0
    a[CAS_KEYS[0]] = 0
    a[CAS_KEYS[1]] = 100
    assert validate("CAS", a, t).values()[:2] == (0.0, 100.0)


def _err(fn, *args):
    with pytest.raises(QuestionnaireError) as ei:
        fn(*args)
    return ei.value


@pytest.mark.parametrize("mutate, field, msg", [
    (lambda a, t: a.pop("Q3"), "answers.Q3", "missing"),
    (lambda a, t: a.update(Q9=4), "answers.Q9", "unexpected field"),
    (lambda a, t: a.update(Q2=101), "answers.Q2", r"\[0, 100\]"),
    (lambda a, t: a.update(Q2=-0.5), "answers.Q2", r"\[0, 100\]"),
    (lambda a, t: a.update(Q5=math.nan), "answers.Q5", "finite"),
    (lambda a, t: a.update(Q5=math.inf), "answers.Q5", "finite"),
    (lambda a, t: a.update(Q1="50"), "answers.Q1", "number"),
    (lambda a, t: a.update(Q1=True), "answers.Q1", "number"),
    (lambda a, t: a.update(Q1=None), "answers.Q1", "number"),
    (lambda a, t: t.update(Q4=False), "answers.Q4", "slider was not moved"),
    (lambda a, t: t.update(Q4="yes"), "touched.Q4", "true or false"),
    (lambda a, t: t.pop("Q8"), "touched.Q8", "missing"),
])
def test_cas_validation_errors(mutate, field, msg):
    a, t = cas()
    mutate(a, t)
    e = _err(validate_cas, a, t)
    assert e.field == field
    assert re.search(msg, str(e))
    assert str(e).startswith(field)


@pytest.mark.parametrize("mutate, field, msg", [
    (lambda a: a.pop("SUS10"), "answers.SUS10", "missing"),
    (lambda a: a.update(SUS11=3), "answers.SUS11", "unexpected"),
    (lambda a: a.update(SUS1=0), "answers.SUS1", r"\[1, 5\]"),
    (lambda a: a.update(SUS1=6), "answers.SUS1", r"\[1, 5\]"),
    (lambda a: a.update(SUS2=2.5), "answers.SUS2", "integer"),
    (lambda a: a.update(SUS2=None), "answers.SUS2", "number"),
])
def test_sus_validation_errors(mutate, field, msg):
    a = {k: 3 for k in SUS_KEYS}
    mutate(a)
    e = _err(validate_sus, a)
    assert e.field == field
    assert re.search(msg, str(e))


def test_form_shape_errors():
    assert _err(validate_cas, [1, 2], {}).field == "answers"
    assert _err(validate, "XYZ", {}).field == "instrument"
    assert _err(validate, "SUS", {k: 3 for k in SUS_KEYS}, {}).field == "touched"
    assert _err(sus_score, [3] * 9).field == "answers"
