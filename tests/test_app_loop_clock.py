"""The loop's fixed-rate clock: ticks in bursts, never ahead of wall time by more than the lead."""

from __future__ import annotations

import time

import pytest

from app.loop import FixedRateClock


@pytest.mark.parametrize("lead", [0, 3])
def test_ticks_never_run_more_than_the_lead_ahead_of_their_deadline(lead):
    period = 0.001
    clock = FixedRateClock(period, lead_ticks=lead)
    t0 = clock._t0
    for k in range(300):
        clock.wait()
        now = time.perf_counter()
        # tick k may start at the earliest `lead` periods before its deadline t0 + k·period
        assert now >= t0 + k * period - lead * period - 1e-6
    # simulated time never outruns wall time by more than the lead (a lower bound on elapsed)
    assert time.perf_counter() - t0 >= (300 - 1 - lead) * period - 1e-6
    assert clock.ticks == 300


def test_bad_lead_is_refused():
    with pytest.raises(ValueError, match="lead_ticks"):
        FixedRateClock(0.001, lead_ticks=-1)
