"""What a free-play round came to, decided from the simulation: grasped, missed, knocked over.

Pure functions of a trial's events (:class:`iagf.events.TrialEvent`: ``t`` [s], ``kind``,
``goal``) and the items' live MuJoCo orientations (unit quaternions (w, x, y, z)); no clocks,
no I/O. The browser only shows the result (:mod:`app.view.panel`).

* **Grasped** — the trial's latest ``grasp_success`` (free play: any item held ends the round).
* **Knocked over** — an item whose up axis is tilted more than :data:`KNOCKED_TILT_RAD` from
  the world vertical. Criterion: 60° is past the static tipping angle of every item (the
  standing glue stick A tips at atan(12/47.5) ≈ 14°, the marker C at atan(9/60) ≈ 8.5°, the lying
  sharpener box B over its long edge at atan(15/12.5) ≈ 50°), so an item beyond it has fallen
  and does not right itself; rocking while nudged stays below it. Only yaw (rotation about the
  vertical) never counts. It stays until the items are reset (Restart).
* **Missed** — the latest ``grasp_missed`` (the grasp closed on nothing), shown for
  :data:`MISSED_SHOW_S` of simulated time or until the next ``grasp_start``.

Priority when several hold: grasped, then knocked over, then missed.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from iagf.errors import IAGFError
from iagf.events import EventKind

#: An item counts as knocked over beyond this tilt of its up axis from the vertical [rad] (60°).
KNOCKED_TILT_RAD = math.radians(60.0)
#: How long a missed grasp is reported [s of simulated time].
MISSED_SHOW_S = 3.0
#: Largest accepted deviation |‖q‖ − 1| of an item's quaternion.
QUAT_TOL = 1e-3


class OutcomeKind(enum.Enum):
    GRASPED = "grasped"
    KNOCKED_OVER = "knocked_over"
    MISSED = "missed"


@dataclass(frozen=True)
class Outcome:
    """One free-play outcome: ``kind``, the item concerned (None for a miss), since ``t`` [s]."""

    kind: OutcomeKind
    item: str | None
    t: float

    @property
    def title(self) -> str:
        """The banner's text (what the person driving reads)."""
        if self.kind is OutcomeKind.GRASPED:
            return f"Grasped {self.item} ✓"
        if self.kind is OutcomeKind.KNOCKED_OVER:
            return f"Item {self.item} knocked over — Restart"
        return "Missed — nothing between the fingers"

    @property
    def sticky(self) -> bool:
        """True where the round cannot go on as it is (grasped, knocked over)."""
        return self.kind is not OutcomeKind.MISSED

    def as_dict(self) -> dict[str, Any]:
        return {"kind": self.kind.value, "item": self.item, "t": self.t, "title": self.title}


def tilt(quat_wxyz: ArrayLike) -> float:
    """Angle [rad] between a body's z axis and the world's +z, from its unit quaternion (w, x, y, z).

    The rotated z axis has world z component 1 − 2(x² + y²); tilt = arccos of it, in [0, π].
    """
    q = np.asarray(quat_wxyz, dtype=float)
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        raise IAGFError(f"quaternion must be 4 finite numbers (w, x, y, z), got {quat_wxyz!r}")
    n = float(q @ q)
    if abs(math.sqrt(n) - 1.0) > QUAT_TOL:
        raise IAGFError(f"quaternion must have unit norm, got norm {math.sqrt(n):.6g}")
    _, x, y, _ = q / math.sqrt(n)
    return math.acos(min(1.0, max(-1.0, 1.0 - 2.0 * (x * x + y * y))))


def knocked_over(item_quats: Mapping[str, ArrayLike], *,
                 threshold: float = KNOCKED_TILT_RAD) -> tuple[str, ...]:
    """Names of the items tilted more than ``threshold`` [rad], in the mapping's order."""
    if not (math.isfinite(threshold) and 0.0 < threshold < math.pi):
        raise IAGFError(f"threshold must lie in (0, π) [rad], got {threshold!r}")
    return tuple(name for name, q in item_quats.items() if tilt(q) > threshold)


def free_play_outcome(events: Iterable[Any], item_quats: Mapping[str, ArrayLike], *,
                      t: float) -> Outcome | None:
    """The outcome to show at trial time ``t`` [s] (None: nothing to report), see the module.

    ``events``: the trial's events in time order (objects with ``t``, ``kind``, ``goal``);
    ``item_quats``: item name → its live orientation (w, x, y, z). A knocked-over item's ``t``
    is ``t`` itself (the orientation has no history).
    """
    if not math.isfinite(t):
        raise IAGFError(f"t must be finite [s], got {t!r}")
    success = missed = None
    last_start = -math.inf
    for e in events:
        if e.kind == EventKind.GRASP_SUCCESS:  # == : a recording's kind may be the plain string
            success = e
        elif e.kind == EventKind.GRASP_MISSED:
            missed = e
        elif e.kind == EventKind.GRASP_START:
            last_start = e.t
    if success is not None:
        return Outcome(OutcomeKind.GRASPED, success.goal, float(success.t))
    fallen = knocked_over(item_quats)
    if fallen:
        return Outcome(OutcomeKind.KNOCKED_OVER, fallen[0], float(t))
    if missed is not None and missed.t >= last_start and t - missed.t <= MISSED_SHOW_S:
        return Outcome(OutcomeKind.MISSED, None, float(missed.t))
    return None
