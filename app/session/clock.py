"""The control loop's fixed-rate clock: deadlines ``t0 + k·period``, bursts, catch-up, lateness.

``FixedRateClock.wait()`` blocks until the next tick may start — the loop runs in bursts of
ticks a little ahead of their deadlines (see the class) — and reports how late the tick starts.
A tick that starts more than one period after its deadline is *missed*; the clock catches up by
running late ticks back to back (so simulated time keeps pace with wall time) up to
``max_catchup`` ticks, beyond which it drops the backlog and re-anchors. Lateness is kept in a
bounded ring for percentiles. Times are seconds of ``time.perf_counter``.

Why catch up: a trial's times (completion time, time to the switch prompt) are simulated
time, and they must be the times the participant lived. A stall of up to :data:`MAX_CATCHUP`
ticks (50 ms, two scene frames) is caught up — counted as missed ticks — so simulated time stays
on wall time; only a longer one (a suspended machine) is dropped, where catching up would be a
visible jump of the arm.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class TickStats:
    """Loop timing so far: ticks run, missed ticks, lateness percentiles [s]."""

    ticks: int
    missed: int
    dropped: int  # ticks skipped entirely after a long stall
    jitter_p50: float
    jitter_p99: float
    jitter_max: float


#: Ticks of backlog the clock catches up after a stall; a longer backlog is dropped (see above).
MAX_CATCHUP = 50
#: Ticks may start up to this many periods before their deadlines (see :class:`FixedRateClock`):
#: 24 ms, under one 25 ms scene frame, so no frame shows more than one frame's lead.
LEAD_TICKS = 24
#: A burst wakes this many periods before its first tick's deadline: the margin for the machine
#: to hold the process (a host's periodic ~10 ms stalls, benchmarks/serve.py's host probe)
#: before a tick is late.
SLACK_TICKS = 15


class FixedRateClock:
    """Deadlines every ``period`` [s]; ``wait()`` blocks until the next tick may start.

    The loop runs in bursts. A tick may start up to ``lead_ticks`` = L periods before its
    deadline; when the next tick is earlier than that, the burst ends and the clock sleeps until
    ``slack_ticks`` = S periods before that tick's deadline, then runs the ticks now within the
    lead back to back: about L − S + 1 ticks per wake-up (10 with the defaults), one wake-up
    every 10 ms. Simulated time so follows wall time — a tick never starts more than L periods
    early, nor later than its deadline unless the machine held the process for more than S
    periods — and the thread wakes a tenth as often as one tick per sleep (the first tick after
    a sleep runs on cold caches and costs several warm ones: benchmarks/README.md). With
    L = S = 0 every tick sleeps until its own deadline.

    :meth:`poke` (any thread: a new input arrived) ends the sleep early: the ticks now within
    the lead run at once, so an input waits for no burst (up to 10 ms) before it is applied and
    echoed. The lead bound holds all the same.

    Lateness is measured against each tick's own deadline and kept in a ring of the last
    ``keep`` ticks for percentiles; ``wakeups`` counts the sleeps, ``poked`` those cut short.
    """

    def __init__(self, period: float, *, max_catchup: int | None = None, keep: int = 20_000,
                 lead_ticks: int = LEAD_TICKS, slack_ticks: int = SLACK_TICKS) -> None:
        if not period > 0:
            raise ValueError(f"period must be > 0 s, got {period!r}")
        if lead_ticks < 0:
            raise ValueError(f"lead_ticks must be >= 0, got {lead_ticks!r}")
        if not 0 <= slack_ticks <= lead_ticks:
            raise ValueError(f"slack_ticks must be in [0, lead_ticks={lead_ticks}], "
                             f"got {slack_ticks!r}")
        self.period = period
        self.lead = lead_ticks * period
        self.slack = slack_ticks * period
        self.max_catchup = MAX_CATCHUP if max_catchup is None else max_catchup
        self._t0 = time.perf_counter()
        self._k = 0
        self._late = np.zeros(keep)
        self._n_late = 0
        self.ticks = 0
        self.missed = 0
        self.dropped = 0
        self.wakeups = 0
        self.poked = 0
        self._poke = threading.Event()

    def poke(self) -> None:
        """Wake the clock's sleep now (thread-safe); a poke while it runs ends its next sleep."""
        self._poke.set()

    def start(self, *, ticked: bool = False) -> None:
        """Anchor the deadlines: the next tick is due the slack plus one period from now.

        The slack gives the first ticks the margin a burst's first tick has (started at now
        they had one period: a session's first ticks, cold and on a machine busy building its
        page, would miss whenever the process was held for more than one period).
        ``ticked``: a tick just ran without :meth:`wait` (it is counted, with no lateness).
        """
        self._t0 = time.perf_counter() + self.slack
        self._k = 1
        if ticked:
            self.ticks += 1

    def wait(self) -> float:
        """Block until the next tick may start; return its lateness [s] (≥ 0)."""
        deadline = self._t0 + self._k * self.period
        now = time.perf_counter()
        if now < deadline - self.lead:
            # End of a burst. Sleep (no spin: a spinning thread would hold the GIL from the
            # process's other threads) until the slack before this tick's deadline, or a poke.
            if self._poke.wait(deadline - self.slack - now):
                self._poke.clear()
                self.poked += 1
            self.wakeups += 1
            now = time.perf_counter()
            if now < deadline - self.lead:  # poked before this tick may start: not long
                time.sleep(deadline - self.lead - now)
                now = time.perf_counter()
        late = now - deadline
        if late < 0.0:
            late = 0.0
        elif late > self.period:
            self.missed += 1
            behind = int(late / self.period)
            if behind > self.max_catchup:
                # A long stall (GC, machine busy): skip the backlog and re-anchor at now.
                self.dropped += behind
                self._t0, self._k = now, 0
        self._late[self._n_late % len(self._late)] = late
        self._n_late += 1
        self._k += 1
        self.ticks += 1
        return late

    def stats(self) -> TickStats:
        """Ticks, missed and dropped so far, and the lateness percentiles of the ring [s]."""
        late = self._late[:min(self._n_late, len(self._late))].copy()
        if not len(late):
            late = np.zeros(1)
        return TickStats(
            ticks=self.ticks,
            missed=self.missed,
            dropped=self.dropped,
            jitter_p50=float(np.percentile(late, 50)),
            jitter_p99=float(np.percentile(late, 99)),
            jitter_max=float(late.max()),
        )
