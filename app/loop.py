"""A fixed-rate loop clock for a session's control thread, with jitter and missed-tick counts.

``FixedRateClock.wait()`` sleeps until the next deadline ``t0 + k·period`` and reports how late
the tick starts. A tick that starts more than one period after its deadline is *missed*; the
clock catches up by running late ticks back to back (so simulated time keeps pace with wall
time) up to ``max_catchup`` ticks, beyond which it drops the backlog and re-anchors. Lateness is
kept in a bounded ring for percentiles. Times are seconds of ``time.perf_counter``.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TickStats:
    """Loop timing so far: ticks run, missed ticks, lateness percentiles [s]."""

    ticks: int
    missed: int
    dropped: int  # ticks skipped entirely after a long stall
    jitter_p50: float
    jitter_p99: float
    jitter_max: float


class FixedRateClock:
    """Deadlines every ``period`` [s]; ``wait()`` blocks until the next one is due."""

    def __init__(self, period: float, *, max_catchup: int = 20, keep: int = 20_000) -> None:
        if not period > 0:
            raise ValueError(f"period must be > 0 s, got {period!r}")
        self.period = period
        self.max_catchup = max_catchup
        self._t0 = time.perf_counter()
        self._k = 0
        self._late: deque[float] = deque(maxlen=keep)
        self.ticks = 0
        self.missed = 0
        self.dropped = 0

    def wait(self) -> float:
        """Block until the next tick is due; return its lateness [s] (≥ 0)."""
        deadline = self._t0 + self._k * self.period
        now = time.perf_counter()
        if now < deadline:
            # Plain sleep (no spin: a spinning thread would hold the GIL from viser's threads);
            # Linux overshoots by tens of µs, which is the jitter the stats report.
            time.sleep(deadline - now)
            now = time.perf_counter()
        late = now - deadline
        behind = int(late / self.period)
        if behind > self.max_catchup:
            # A long stall (GC, machine busy): skip the backlog and re-anchor at now.
            self.dropped += behind
            self._t0, self._k = now, 0
        if late > self.period:
            self.missed += 1
        self._late.append(late)
        self._k += 1
        self.ticks += 1
        return late

    def stats(self) -> TickStats:
        late = np.fromiter(self._late, dtype=float) if self._late else np.zeros(1)
        return TickStats(
            ticks=self.ticks,
            missed=self.missed,
            dropped=self.dropped,
            jitter_p50=float(np.percentile(late, 50)),
            jitter_p99=float(np.percentile(late, 99)),
            jitter_max=float(late.max()),
        )
