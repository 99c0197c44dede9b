"""The two questionnaires of the paper (Sec. "Dependent Measures", "Effects of Improving Use
Experience"): the Communicative Assistance Scale (CAS) and the System Usability Scale (SUS).

CAS: the paper's items Q1–Q8, each rated 0–100 on a slider. A slider that was never moved is
not an answer: the page records for each item whether it was touched and the server refuses a
form with an untouched slider (a participant otherwise "answers" the slider's start value).

SUS (Brooke 1996): the standard 10 items in their standard order, each 1–5 (strongly disagree
… strongly agree), nothing preselected. Score = 2.5 · Σ c_i with c_i = r_i − 1 for odd items
and c_i = 5 − r_i for even items; range 0–100; all 3s → 50.

NASA-TLX (Hart & Staveland 1988), optional (``StudyConfig.tlx``): six subscales — Mental,
Physical and Temporal Demand, Performance, Effort, Frustration — each rated 0–100 on a slider
(integers; the paper form's 21 marks are steps of 5, a slider gives steps of 1). Performance runs
from 0 = "Perfect" to 100 = "Failure", so for every subscale higher means more workload. Raw TLX
= the unweighted mean of the six ratings (Hart 2006, "NASA-TLX; 20 years later"). The weighted
version adds the 15 pairwise comparisons of the six subscales ("which contributed more to the
workload?"); a subscale's weight is the number of pairs it won (0–5, Σ = 15), and the weighted
score = Σ w_i · r_i / 15. Like the CAS, a slider never moved is not an answer.

Every instrument is rated for each method after each device block. Validation is by hand so the
error names exactly the offending field (``QuestionnaireError.field``); nothing is stored on error.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import Enum

from iagf.errors import IAGFError


class Instrument(str, Enum):
    CAS = "CAS"
    SUS = "SUS"
    TLX = "TLX"  # NASA-TLX; optional (StudyConfig.tlx), off in the paper's protocol


#: The paper's CAS items, verbatim.
CAS_ITEMS: tuple[str, ...] = (
    "The robot helped me during the task.",
    "The robot helped me complete the task more effectively.",
    "The robot was able to understand my intentions.",
    "I was able to perceive the robot’s cues.",
    "I was able to understand the robot’s cues.",
    "I adjusted my operation based on the robot’s cues.",
    "I trusted the system to provide appropriate assistance.",
    "Please rate your overall collaboration.",
)
CAS_KEYS: tuple[str, ...] = tuple(f"Q{i + 1}" for i in range(len(CAS_ITEMS)))
CAS_MIN, CAS_MAX = 0, 100
#: Verbal anchors at the slider's ends (0, 100). The paper gives the CAS only as "a 0–100
#: scale" (Sec. "Effects of Improving Use Experience", items Q1–Q8) with no anchor wording, so
#: the anchors are ours, chosen by the criterion that each reads as the far end of its item:
#: Q1–Q7 are statements, anchored like the SUS (Brooke 1996: "Strongly disagree" … "Strongly
#: agree"); Q8 asks for a rating ("Please rate your overall collaboration"), anchored
#: "Very poor" … "Excellent". Without verbal anchors a bare 0/100 leaves the direction and
#: meaning of the scale to each participant.
CAS_AGREE_ANCHORS = ("Strongly disagree", "Strongly agree")
CAS_RATING_ANCHORS = ("Very poor", "Excellent")
CAS_ANCHORS: tuple[tuple[str, str], ...] = (CAS_AGREE_ANCHORS,) * 7 + (CAS_RATING_ANCHORS,)

#: The standard SUS items (Brooke 1996), in order.
SUS_ITEMS: tuple[str, ...] = (
    "I think that I would like to use this system frequently.",
    "I found the system unnecessarily complex.",
    "I thought the system was easy to use.",
    "I think that I would need the support of a technical person to be able to use this system.",
    "I found the various functions in this system were well integrated.",
    "I thought there was too much inconsistency in this system.",
    "I would imagine that most people would learn to use this system very quickly.",
    "I found the system very cumbersome to use.",
    "I felt very confident using the system.",
    "I needed to learn a lot of things before I could get going with this system.",
)
SUS_KEYS: tuple[str, ...] = tuple(f"SUS{i + 1}" for i in range(len(SUS_ITEMS)))
SUS_MIN, SUS_MAX = 1, 5
SUS_ANCHORS = ("Strongly disagree", "Strongly agree")


class QuestionnaireError(IAGFError):
    """Invalid questionnaire input; ``field`` is the dotted path of the offending field."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.reason = message


@dataclass(frozen=True)
class Response:
    """A validated form: item key → value, and item key → touched (CAS; SUS always True)."""

    instrument: Instrument
    answers: tuple[tuple[str, float], ...]
    touched: tuple[tuple[str, bool], ...]

    def values(self) -> tuple[float, ...]:
        return tuple(v for _, v in self.answers)


def _check_keys(obj, keys: Sequence[str], where: str) -> Mapping:
    if not isinstance(obj, Mapping):
        raise QuestionnaireError(where, f"must be an object with keys {list(keys)}, got {type(obj).__name__}")
    extra = [k for k in obj if k not in keys]
    if extra:
        raise QuestionnaireError(f"{where}.{extra[0]}", f"unexpected field; valid fields are {list(keys)}")
    for k in keys:
        if k not in obj:
            raise QuestionnaireError(f"{where}.{k}", "missing answer")
    return obj


def _number(value, where: str, lo: float, hi: float, *, integer: bool) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise QuestionnaireError(where, f"must be a number in [{lo}, {hi}], got {_shown(value)}")
    if isinstance(value, int) and not lo <= value <= hi:  # before any float(): no overflow
        raise QuestionnaireError(where, f"must lie in [{lo}, {hi}], got {_shown(value)}")
    if not math.isfinite(value):
        raise QuestionnaireError(where, f"must be finite, got {value!r}")
    if integer and value != int(value):
        raise QuestionnaireError(where, f"must be an integer in [{lo}, {hi}], got {value!r}")
    if not lo <= value <= hi:
        raise QuestionnaireError(where, f"must lie in [{lo}, {hi}], got {value!r}")
    return float(value)


def _shown(value) -> str:
    """``value`` as an error message may quote it (a huge integer by its digit count)."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 10**12:
        return f"an integer of {len(str(abs(value)))} digits"
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def validate_cas(answers, touched) -> Response:
    """Validate a CAS form. ``answers``: {"Q1": 0–100, …}; ``touched``: {"Q1": true, …}.

    Raises :class:`QuestionnaireError` for a missing/extra key, a non-number, a value outside
    0–100, a non-boolean touched flag, or a slider that was not moved.
    """
    a = _check_keys(answers, CAS_KEYS, "answers")
    t = _check_keys(touched, CAS_KEYS, "touched")
    vals = tuple((k, _number(a[k], f"answers.{k}", CAS_MIN, CAS_MAX, integer=False)) for k in CAS_KEYS)
    for k in CAS_KEYS:
        if not isinstance(t[k], bool):
            raise QuestionnaireError(f"touched.{k}", f"must be true or false, got {t[k]!r}")
        if not t[k]:
            raise QuestionnaireError(f"answers.{k}", "slider was not moved; please rate this item")
    return Response(Instrument.CAS, vals, tuple((k, True) for k in CAS_KEYS))


def validate_sus(answers) -> Response:
    """Validate a SUS form ``{"SUS1": 1–5, …, "SUS10": 1–5}`` (integers)."""
    a = _check_keys(answers, SUS_KEYS, "answers")
    vals = tuple((k, _number(a[k], f"answers.{k}", SUS_MIN, SUS_MAX, integer=True)) for k in SUS_KEYS)
    return Response(Instrument.SUS, vals, tuple((k, True) for k in SUS_KEYS))


# --- NASA-TLX ------------------------------------------------------------------------------
#: The six subscales (Hart & Staveland 1988): key, name, the form's question, anchors (0, 100).
TLX_SCALES: tuple[tuple[str, str, str, tuple[str, str]], ...] = (
    ("MD", "Mental Demand", "How mentally demanding was the task?", ("Very Low", "Very High")),
    ("PD", "Physical Demand", "How physically demanding was the task?", ("Very Low", "Very High")),
    ("TD", "Temporal Demand", "How hurried or rushed was the pace of the task?", ("Very Low", "Very High")),
    ("PE", "Performance", "How successful were you in accomplishing what you were asked to do?",
     ("Perfect", "Failure")),
    ("EF", "Effort", "How hard did you have to work to accomplish your level of performance?",
     ("Very Low", "Very High")),
    ("FR", "Frustration", "How insecure, discouraged, irritated, stressed, and annoyed were you?",
     ("Very Low", "Very High")),
)
TLX_KEYS: tuple[str, ...] = tuple(k for k, *_ in TLX_SCALES)
TLX_NAMES: dict[str, str] = {k: n for k, n, *_ in TLX_SCALES}
TLX_MIN, TLX_MAX = 0, 100
#: The 15 pairs of the weighted TLX, as stored item keys "A-B" (A before B in TLX_KEYS order).
TLX_PAIRS: tuple[tuple[str, str], ...] = tuple(itertools.combinations(TLX_KEYS, 2))
TLX_PAIR_KEYS: tuple[str, ...] = tuple(f"{a}-{b}" for a, b in TLX_PAIRS)
#: Stored weight items, e.g. "wMD": the number of pairs the subscale won (0–5).
TLX_WEIGHT_KEYS: tuple[str, ...] = tuple(f"w{k}" for k in TLX_KEYS)
TLX_PAIRS_TOTAL = len(TLX_PAIRS)  # 15 = C(6, 2): the weights' sum and the weighted divisor


def raw_tlx(ratings: Sequence[float]) -> float:
    """Raw TLX 0–100: the unweighted mean of the six ratings in ``TLX_KEYS`` order (Hart 2006)."""
    if len(ratings) != len(TLX_KEYS):
        raise QuestionnaireError("answers", f"TLX needs {len(TLX_KEYS)} ratings, got {len(ratings)}")
    vals = [_number(r, f"answers.{k}", TLX_MIN, TLX_MAX, integer=True) for k, r in zip(TLX_KEYS, ratings)]
    return sum(vals) / len(vals)


def weighted_tlx(ratings: Sequence[float], weights: Sequence[float]) -> float:
    """Weighted TLX 0–100 = Σ w_i · r_i / 15 (Hart & Staveland 1988).

    ``weights``: integers 0–5 in ``TLX_KEYS`` order summing to 15 (each subscale's wins among the
    15 pairwise comparisons); anything else is refused, naming ``weights.<key>`` or ``weights``.
    """
    raw_tlx(ratings)  # validates the ratings
    if len(weights) != len(TLX_KEYS):
        raise QuestionnaireError("weights", f"TLX needs {len(TLX_KEYS)} weights, got {len(weights)}")
    w = [_number(x, f"weights.{k}", 0, len(TLX_KEYS) - 1, integer=True) for k, x in zip(TLX_KEYS, weights)]
    if sum(w) != TLX_PAIRS_TOTAL:
        raise QuestionnaireError("weights", f"must sum to {TLX_PAIRS_TOTAL} (one per pairwise comparison), "
                                            f"got {sum(w):g}")
    return sum(wi * float(r) for wi, r in zip(w, ratings)) / TLX_PAIRS_TOTAL


def tlx_weights(pairs) -> dict[str, int]:
    """Validate the 15 pairwise choices and count each subscale's wins.

    ``pairs``: {"MD-PD": "MD" or "PD", …} — exactly the keys of :data:`TLX_PAIR_KEYS`, each
    naming one of its two subscales. Returns {"MD": wins, …}; the wins sum to 15 by construction.
    """
    p = _check_keys(pairs, TLX_PAIR_KEYS, "pairs")
    wins = {k: 0 for k in TLX_KEYS}
    for key, (a, b) in zip(TLX_PAIR_KEYS, TLX_PAIRS):
        choice = p[key]
        if not isinstance(choice, str) or choice not in (a, b):
            raise QuestionnaireError(f"pairs.{key}", f"must be {a!r} or {b!r} (the subscale that contributed "
                                                     f"more to the workload), got {_shown(choice)}")
        wins[choice] += 1
    return wins


def validate_tlx(answers, touched, pairs=None, *, weighted: bool = False) -> Response:
    """Validate a NASA-TLX form.

    ``answers``: {"MD": 0–100, …, "FR": 0–100} (integers); ``touched``: {"MD": true, …} (every
    slider must have been moved); ``pairs``: the 15 pairwise choices (see :func:`tlx_weights`),
    required when ``weighted`` and refused otherwise. The response holds the six ratings, then
    (weighted) each pair as item "A-B" with value 0 if A was chosen and 1 if B, then the weights
    "wMD" … "wFR" (0–5, Σ = 15).
    """
    a = _check_keys(answers, TLX_KEYS, "answers")
    t = _check_keys(touched, TLX_KEYS, "touched")
    vals = [(k, _number(a[k], f"answers.{k}", TLX_MIN, TLX_MAX, integer=True)) for k in TLX_KEYS]
    for k in TLX_KEYS:
        if not isinstance(t[k], bool):
            raise QuestionnaireError(f"touched.{k}", f"must be true or false, got {_shown(t[k])}")
        if not t[k]:
            raise QuestionnaireError(f"answers.{k}", f"{TLX_NAMES[k]}: slider was not moved; please rate it")
    if weighted:
        if pairs is None:
            raise QuestionnaireError("pairs", f"the weighted TLX needs all {TLX_PAIRS_TOTAL} pairwise comparisons")
        wins = tlx_weights(pairs)
        vals += [(key, 0.0 if pairs[key] == a_ else 1.0) for key, (a_, _b) in zip(TLX_PAIR_KEYS, TLX_PAIRS)]
        vals += [(f"w{k}", float(wins[k])) for k in TLX_KEYS]
    elif pairs is not None:
        raise QuestionnaireError("pairs", "this study uses the raw TLX; omit 'pairs'")
    return Response(Instrument.TLX, tuple(vals), tuple((k, True) for k, _ in vals))


def validate(instrument, answers, touched=None, pairs=None, *, tlx_weighted: bool = False) -> Response:
    """Validate one form of ``instrument``; ``pairs`` only for the weighted TLX."""
    try:
        inst = Instrument(instrument)
    except ValueError:
        raise QuestionnaireError(
            "instrument", f"unknown instrument {_shown(instrument)}; valid: {[i.value for i in Instrument]}"
        ) from None
    if inst is Instrument.TLX:
        return validate_tlx(answers, touched, pairs, weighted=tlx_weighted)
    if pairs is not None:
        raise QuestionnaireError("pairs", f"{inst.value} has no pairwise comparisons; omit 'pairs'")
    if inst is Instrument.CAS:
        return validate_cas(answers, touched)
    if touched is not None:
        raise QuestionnaireError("touched", "SUS has no sliders; omit 'touched'")
    return validate_sus(answers)


def sus_score(responses: Sequence[float]) -> float:
    """SUS score 0–100 from the 10 responses (1–5) in item order (Brooke 1996)."""
    if len(responses) != len(SUS_KEYS):
        raise QuestionnaireError("answers", f"SUS needs {len(SUS_KEYS)} responses, got {len(responses)}")
    total = 0.0
    for i, r in enumerate(responses):
        r = _number(r, f"answers.{SUS_KEYS[i]}", SUS_MIN, SUS_MAX, integer=True)
        total += (r - 1) if i % 2 == 0 else (5 - r)  # i even ↔ odd item number
    return 2.5 * total


def definition(instrument: Instrument | str, *, tlx_weighted: bool = False) -> dict:
    """The form as JSON-able data for the participant page (the same for every method)."""
    inst = Instrument(instrument)
    if inst is Instrument.TLX:
        d = {"instrument": "TLX", "min": TLX_MIN, "max": TLX_MAX, "must_touch": True, "weighted": tlx_weighted,
             "items": [{"key": k, "name": n, "text": q, "anchors": list(anc)} for k, n, q, anc in TLX_SCALES]}
        if tlx_weighted:
            d["pairs"] = [{"key": key, "options": [{"key": x, "name": TLX_NAMES[x]} for x in (a, b)]}
                          for key, (a, b) in zip(TLX_PAIR_KEYS, TLX_PAIRS)]
        return d
    if inst is Instrument.CAS:
        return {"instrument": "CAS", "min": CAS_MIN, "max": CAS_MAX, "must_touch": True,
                "items": [{"key": k, "text": t, "anchors": list(a)}
                          for k, t, a in zip(CAS_KEYS, CAS_ITEMS, CAS_ANCHORS)]}
    return {"instrument": "SUS", "min": SUS_MIN, "max": SUS_MAX, "anchors": list(SUS_ANCHORS),
            "items": [{"key": k, "text": t} for k, t in zip(SUS_KEYS, SUS_ITEMS)]}
