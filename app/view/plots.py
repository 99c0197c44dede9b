"""The uPlot charts' shared pieces (viser ``gui.add_uplot``): series, scales, goal colours.

The researcher panel's live plots (:mod:`app.view.panel`) and the replay's plots
(:mod:`app.watch.replay_view`) draw the same quantities alike: the posterior P(g) per goal in
:data:`GOAL_COLORS`, the confidence C against C_th and the arbitration β on [0, 1], the
manipulability m(q) against m_th and m_crit. x is time [s]: the trial's time in a replay, the
time before the latest sample (a fixed [−:data:`WINDOW_S`, 0] range) in the live plots.
"""

from __future__ import annotations

#: The live plots' window [s].
WINDOW_S = 10.0
#: Line colours of the goals' posteriors, by goal index (cycled).
GOAL_COLORS = ("#d97706", "#2563eb", "#dc2626")
#: x of a replay's plots: the trial's time.
X_SERIES = {"label": "t [s]"}
#: The live plots' x: seconds before the latest sample, on a fixed range (:func:`live_scales`).
LIVE_X_SERIES = {"label": "t − now [s]"}


def series(label: str, stroke: str, width: float = 2, dash: list[int] | None = None) -> dict:
    """A uPlot series without point markers (``dash``: on/off lengths [px], None: solid)."""
    out: dict = {"label": label, "stroke": stroke, "width": width, "points": {"show": False}}
    if dash:
        out["dash"] = dash
    return out


def scales(lo: float, hi: float) -> dict:
    """x auto-scaled (not a time axis), y fixed on [lo, hi]."""
    return {"x": {"time": False}, "y": {"auto": False, "range": [lo, hi]}}


def live_scales(lo: float, hi: float) -> dict:
    """x fixed on [−WINDOW_S, 0] [s], y fixed on [lo, hi]."""
    return {"x": {"time": False, "range": [-WINDOW_S, 0.0]}, "y": {"auto": False, "range": [lo, hi]}}
