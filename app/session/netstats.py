"""A trial's network quality, as the server sees it: input arrivals, round trips, lease lapses.

:class:`NetStats` is fed by the control loop (one per session, loop thread only, not
thread-safe): :meth:`NetStats.arrival` for every accepted device input (its server receipt time
[perf_counter s], the client's send time [ms of the page's clock] and, when the page reports it,
its latest input→state round trip [ms]); :meth:`NetStats.lapse` when the lease stops being live
and :meth:`NetStats.resume` when it is live again. :meth:`NetStats.reset` starts a new window
(a study trial's clock starting); :meth:`NetStats.summary` reports the window in
:data:`NETWORK_FIELDS` (the same names as the trial table's columns, see
``participants.storage``).

What each figure means (units in the names):

* ``inter_arrival_*_ms``: gaps between consecutive inputs' *server receipt* times — what the
  150 ms lease sees. At 60 Hz the p50 is ~16.7 ms; a gap above the lease is a lapse.
* ``send_gap_max_ms``: the largest gap between consecutive inputs' *client send* times — a page
  that stopped sending (hidden tab, busy browser) rather than a network that held its inputs.
* ``owd_var_p95_ms``: p95 of the one-way delay's variation: ``(receipt − send)`` minus its
  minimum over the window. The clocks' offset cancels, so this is the jitter plus any stall.
* ``rtt_*_ms``: the input→state round trip the page measured and reported (``rtt`` in its input
  messages); None when the page reports none.
* ``lapses``: times the lease went from live to not live (any reason: stale, hidden,
  disconnected); ``stale_lapses``: those of them by staleness (no input for ``lease_s``: the
  network or the page); ``held_s``: total time without a live lease after a lapse [s].

:func:`quality` grades a connection ``good`` / ``fair`` / ``poor`` from the round trip and the
lapses; the participant's indicator (``web_assets/study/study-live.js``) applies the same
thresholds, which are the same for every method (study mode is blind: the grade reads nothing
of the method).
"""

from __future__ import annotations

import math
from array import array
from typing import Any

import numpy as np

from app.session.input import LeaseReason
from participants.recording import NETWORK_KEYS

#: The summary's keys, in order: the MCAP ``/trial/network`` message's, and the trial table's
#: ``net_<key>`` columns (``participants.storage.NETWORK_COLUMNS``).
NETWORK_FIELDS = NETWORK_KEYS
#: Round trip [ms] at or under which a connection is "good" (p95), and under which "fair".
GOOD_RTT_MS, FAIR_RTT_MS = 200.0, 400.0
#: Stale lapses per minute at or under which a connection is "good", and "fair".
GOOD_LAPSES_PER_MIN, FAIR_LAPSES_PER_MIN = 0.0, 2.0
#: Most samples kept per window for the percentiles (10 min at 60 Hz; 8 bytes each, ≤ 1.2 MB for
#: the four series): later arrivals still count in ``inputs`` and the lapses, not in percentiles.
KEEP = 36_000


def quality(rtt_ms: float | None, lapses_per_min: float) -> str:
    """``good`` (rtt ≤ 200 ms and no stale lapse), ``fair`` (rtt < 400 ms and ≤ 2 stale lapses
    per minute), else ``poor``. ``rtt_ms`` None (not measured yet) is judged on lapses alone."""
    rtt = 0.0 if rtt_ms is None or not math.isfinite(rtt_ms) else rtt_ms
    if rtt <= GOOD_RTT_MS and lapses_per_min <= GOOD_LAPSES_PER_MIN:
        return "good"
    if rtt < FAIR_RTT_MS and lapses_per_min <= FAIR_LAPSES_PER_MIN:
        return "fair"
    return "poor"


class NetStats:
    """Input arrivals, reported round trips and lease lapses over one window (see the module)."""

    def __init__(self) -> None:
        self.reset(None)
        self._lapsed_since: float | None = None  # a lapse in progress (server s), across resets

    def reset(self, now: float | None) -> None:
        """Start a new window at server time ``now`` [s] (None: at the first arrival). A lapse
        in progress is counted in the new window from ``now`` on, not as a new lapse."""
        self._t0 = now
        self._gaps = array("d")
        self._send_gaps = array("d")
        self._owd = array("d")
        self._rtt = array("d")
        self._last_rx: float | None = None
        self._last_tx: float | None = None
        self.inputs = 0
        self.lapses = 0
        self.stale_lapses = 0
        self._held = 0.0
        if getattr(self, "_lapsed_since", None) is not None and now is not None:
            self._lapsed_since = now

    def arrival(self, rx: float, t_client_ms: float, rtt_ms: float | None = None) -> None:
        """An accepted input received at server time ``rx`` [s], sent at ``t_client_ms``."""
        if self._t0 is None:
            self._t0 = rx
        if self._last_rx is not None and len(self._gaps) < KEEP:
            self._gaps.append((rx - self._last_rx) * 1e3)
            self._send_gaps.append(t_client_ms - self._last_tx)
        self._last_rx, self._last_tx = rx, t_client_ms
        if len(self._owd) < KEEP:
            self._owd.append(rx * 1e3 - t_client_ms)
            if rtt_ms is not None:
                self._rtt.append(rtt_ms)
        self.inputs += 1

    def lapse(self, now: float, reason: str) -> None:
        """The lease stopped being live at server time ``now`` [s] (``reason``: the lease's)."""
        if self._lapsed_since is not None:
            return
        self.lapses += 1
        if reason == LeaseReason.STALE:
            self.stale_lapses += 1
        self._lapsed_since = now

    def resume(self, now: float) -> None:
        """The lease is live again at ``now`` [s]."""
        if self._lapsed_since is not None:
            self._held += max(0.0, now - self._lapsed_since)
            self._lapsed_since = None

    def held_s(self, now: float) -> float:
        """Time held after lapses so far [s], a lapse in progress counted up to ``now``."""
        open_ = 0.0 if self._lapsed_since is None else max(0.0, now - self._lapsed_since)
        return self._held + open_

    def summary(self, now: float) -> dict[str, Any]:
        """The window so far, keyed by :data:`NETWORK_FIELDS` (ms, counts, s; None: no data)."""
        def pct(xs: array, q: float) -> float | None:
            return None if not xs else round(float(np.percentile(np.frombuffer(xs), q)), 3)

        owd = np.frombuffer(self._owd) if self._owd else np.zeros(0)
        var = None if len(owd) < 2 else round(float(np.percentile(owd - owd.min(), 95)), 3)
        return {"inputs": self.inputs,
                "inter_arrival_p50_ms": pct(self._gaps, 50),
                "inter_arrival_p95_ms": pct(self._gaps, 95),
                "inter_arrival_max_ms": None if not self._gaps else round(max(self._gaps), 3),
                "send_gap_max_ms": None if not self._send_gaps else round(max(self._send_gaps), 3),
                "owd_var_p95_ms": var,
                "rtt_p50_ms": pct(self._rtt, 50), "rtt_p95_ms": pct(self._rtt, 95),
                "lapses": self.lapses, "stale_lapses": self.stale_lapses,
                "held_s": round(self.held_s(now), 4)}

    def quality(self, now: float) -> str:
        """:func:`quality` of the window so far (its rtt p95 and stale lapses per minute)."""
        minutes = max(1.0 / 60.0, (now - (self._t0 if self._t0 is not None else now)) / 60.0)
        return quality(self.summary(now)["rtt_p95_ms"], self.stale_lapses / minutes)


def graded(summary: dict[str, Any] | None, duration_s: float | None) -> dict[str, Any] | None:
    """A stored trial's network summary with its :func:`quality` (``quality``: over the trial's
    ``duration_s`` [s]); None for a trial without one."""
    if not summary:
        return None
    minutes = max(1.0 / 60.0, (duration_s or 0.0) / 60.0)
    return {**summary, "quality": quality(summary.get("rtt_p95_ms"),
                                          (summary.get("stale_lapses") or 0.0) / minutes)}
