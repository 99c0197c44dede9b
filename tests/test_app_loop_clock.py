"""The loop's fixed-rate clock: ticks in bursts, never further ahead of wall time than the lead."""

from __future__ import annotations

import time

import pytest

from app.session.clock import LEAD_TICKS, SLACK_TICKS, FixedRateClock


@pytest.mark.parametrize(("lead", "slack"), [(0, 0), (3, 1), (LEAD_TICKS, SLACK_TICKS)])
def test_ticks_never_run_more_than_the_lead_ahead_of_their_deadline(lead, slack):
    period = 0.001
    clock = FixedRateClock(period, lead_ticks=lead, slack_ticks=slack)
    t0 = clock._t0
    for k in range(300):
        clock.wait()
        now = time.perf_counter()
        # tick k may start at the earliest `lead` periods before its deadline t0 + k·period
        assert now >= t0 + k * period - lead * period - 1e-6
    # simulated time never outruns wall time by more than the lead (a lower bound on elapsed)
    assert time.perf_counter() - t0 >= (300 - 1 - lead) * period - 1e-6
    assert clock.ticks == 300


def test_the_clock_wakes_once_per_burst_of_lead_minus_slack_plus_one_ticks():
    clock = FixedRateClock(0.001, lead_ticks=11, slack_ticks=2)
    for _ in range(500):
        clock.wait()
    # 500 ticks in bursts of 10: ~50 sleeps (a stalled machine makes bursts longer, not shorter)
    assert 40 <= clock.wakeups <= 55, clock.wakeups
    one_per_tick = FixedRateClock(0.001, lead_ticks=0, slack_ticks=0)
    for _ in range(100):
        one_per_tick.wait()
    assert one_per_tick.wakeups >= 90


def test_lateness_is_kept_in_a_bounded_ring():
    clock = FixedRateClock(1e-4, keep=50, lead_ticks=0, slack_ticks=0)
    for _ in range(120):
        clock.wait()
    st = clock.stats()
    assert st.ticks == 120 and 0.0 <= st.jitter_p50 <= st.jitter_p99 <= st.jitter_max


@pytest.mark.parametrize(("lead", "slack", "match"), [(-1, 0, "lead_ticks"), (2, 3, "slack_ticks"),
                                                      (2, -1, "slack_ticks")])
def test_bad_lead_or_slack_is_refused(lead, slack, match):
    with pytest.raises(ValueError, match=match):
        FixedRateClock(0.001, lead_ticks=lead, slack_ticks=slack)


@pytest.mark.parametrize(("max_catchup", "dropped"), [(500, False), (5, True)])
def test_a_stall_within_the_catch_up_bound_is_caught_up_and_a_longer_one_dropped(max_catchup,
                                                                                  dropped):
    clock = FixedRateClock(0.001, lead_ticks=0, slack_ticks=0, max_catchup=max_catchup)
    for _ in range(5):
        clock.wait()
    time.sleep(0.02)  # the process held for 20 ms
    for _ in range(5):
        clock.wait()
    assert clock.missed >= 1
    assert (clock.dropped > 0) is dropped


def test_start_gives_the_first_ticks_the_slack_as_margin():
    clock = FixedRateClock(0.001, lead_ticks=LEAD_TICKS, slack_ticks=SLACK_TICKS)
    clock.start()
    time.sleep((SLACK_TICKS - 3) * 0.001)  # held right after the start, for less than the slack
    for _ in range(5):
        clock.wait()
    assert clock.missed == 0
    # anchored at now, the same hold made the first ticks late
    bare = FixedRateClock(0.001, lead_ticks=LEAD_TICKS, slack_ticks=0)
    bare.start()
    time.sleep((SLACK_TICKS - 3) * 0.001)
    for _ in range(5):
        bare.wait()
    assert bare.missed >= 1


def test_a_poke_ends_the_sleep_between_bursts_within_the_lead():
    import threading

    period, lead = 0.001, 2000  # a burst of 2 s of ticks at once, then a ~2 s sleep
    clock = FixedRateClock(period, lead_ticks=lead, slack_ticks=0)
    clock.start()
    t0 = time.perf_counter()
    threading.Timer(0.2, clock.poke).start()
    while clock.wakeups == 0:  # the burst, then the sleep the poke cuts short
        clock.wait()
    assert time.perf_counter() - t0 < 1.5 and clock.poked == 1
    # and the lead still bounds how early a tick runs
    assert time.perf_counter() >= clock._t0 + (clock._k - 1) * period - lead * period - 1e-6
