"""Balanced Latin squares and the counterbalanced 36-trial schedules."""

from collections import Counter
from itertools import permutations

import pytest

from iagf.errors import IAGFError
from participants.schedule import make_schedule, mode_label_to_method, squares, williams_square
from participants.study import SCENARIOS, Device, Method, StudyConfig, Task


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6, 7, 8])
def test_williams_square_latin_and_balanced(n):
    rows = williams_square(n)
    assert len(rows) == (2 * n if n % 2 and n > 1 else n)
    for row in rows:
        assert sorted(row) == list(range(n))
    halves = [rows[:n], rows[n:]] if len(rows) > n else [rows]
    for half in halves:  # every column of each n-row square holds each condition once
        for c in range(n):
            assert sorted(r[c] for r in half) == list(range(n))
    adj = Counter((r[i], r[i + 1]) for r in rows for i in range(n - 1))
    expected = 1 if n % 2 == 0 else 2
    for a, b in permutations(range(n), 2):
        assert adj[(a, b)] == expected, (n, a, b)


def test_williams_first_row_follows_guide():
    assert williams_square(4)[0] == (0, 1, 3, 2)
    assert williams_square(6)[0] == (0, 1, 5, 2, 4, 3)
    assert williams_square(4)[1] == (1, 2, 0, 3)


@pytest.mark.parametrize("bad", [0, -1, 2.0, True, "3"])
def test_williams_rejects_bad_order(bad):
    with pytest.raises(IAGFError, match="n must be a positive integer"):
        williams_square(bad)


def test_seeded_squares_keep_properties():
    for seed in (0, 1, 7):
        for sq in squares(StudyConfig(seed=seed)).values():
            n = len(sq.items)
            adj = Counter((r[i], r[i + 1]) for r in sq.rows for i in range(n - 1))
            assert set(adj.values()) == {1 if n % 2 == 0 else 2}
            assert all(sorted(r) == list(range(n)) for r in sq.rows)


def test_paper_protocol_36_trials_per_participant():
    cfg = StudyConfig(seed=3)
    for p in range(12):
        s = make_schedule(cfg, p)
        assert len(s.trials) == 36
        assert [t.index for t in s.trials] == list(range(36))
        cells = Counter((t.device, t.method, t.scenario) for t in s.trials)
        assert len(cells) == 2 * 3 * 3 and set(cells.values()) == {2}
        for (dev, meth, sc) in cells:
            tasks = [t.task for t in s.trials if (t.device, t.method, t.scenario) == (dev, meth, sc)]
            assert tasks == list(s.tasks_for(sc)) and len(set(tasks)) == 2
            assert set(tasks) <= set(next(x for x in SCENARIOS if x.id == sc).tasks)
        # device blocks are contiguous, method blocks contiguous inside them
        assert [t.device for t in s.trials] == [s.device_order[0]] * 18 + [s.device_order[1]] * 18
        for b in range(2):
            blk = s.trials[18 * b:18 * (b + 1)]
            assert [t.method for t in blk] == [m for m in s.method_order for _ in range(6)]
            assert [t.mode_label for t in blk] == [f"Mode {i + 1}" for i in range(3) for _ in range(6)]


def test_twelve_participants_cross_device_and_method_orders():
    cfg = StudyConfig(seed=11)
    scheds = [make_schedule(cfg, p) for p in range(12)]
    combos = Counter((s.device_order, s.method_order) for s in scheds)
    assert len(combos) == 12 and set(combos.values()) == {1}
    assert len({s.method_order for s in scheds}) == 6
    for pos in range(3):  # each method equally often in each position
        assert Counter(s.method_order[pos] for s in scheds) == {m: 4 for m in Method}
    for pos in range(2):
        assert Counter(s.device_order[pos] for s in scheds) == {d: 6 for d in Device}
    for pos in range(3):
        assert set(Counter(s.scenario_order[pos] for s in scheds).values()) == {4}
    # task assignment: S1 (3 tasks) each task 8 of 12 times; S2, S3 (4 tasks) each 6 of 12
    for sc in SCENARIOS:
        count = Counter(t for s in scheds for t in s.tasks_for(sc.id))
        assert set(count) == set(sc.tasks)
        assert set(count.values()) == {12 * 2 // len(sc.tasks)}


def test_schedule_is_reproducible_from_seed():
    a = [make_schedule(StudyConfig(seed=5), p) for p in range(6)]
    b = [make_schedule(StudyConfig(seed=5), p) for p in range(6)]
    c = [make_schedule(StudyConfig(seed=6), p) for p in range(6)]
    assert a == b
    assert a != c
    assert len({t.seed for s in a for t in s.trials}) == 6 * 36


def test_shortened_schedule_and_mode_labels():
    cfg = StudyConfig.shortened(seed=2)
    s = make_schedule(cfg, 0)
    assert len(s.trials) == 18 and all(t.timeout_s == 5.0 for t in s.trials)
    for i, m in enumerate(s.method_order):
        assert mode_label_to_method(s, f"Mode {i + 1}") == m
    with pytest.raises(IAGFError, match="unknown mode label 'Mode 4'"):
        mode_label_to_method(s, "Mode 4")


def test_scenarios_exactly_as_paper():
    assert [(s.id, [t.label for t in s.tasks]) for s in SCENARIOS] == [
        ("S1", ["A", "B", "C"]),
        ("S2", ["A → C", "C → A", "B → A", "B → C"]),
        ("S3", ["A → B → A", "C → B → C", "B → A → B", "B → C → B"]),
    ]


@pytest.mark.parametrize("kwargs, msg", [
    (dict(seed=-1), "seed"),
    (dict(scenario_ids=("S4",)), "unknown scenario 'S4'"),
    (dict(tasks_per_scenario=4), r"tasks_per_scenario must lie in \[1, 3\]"),
    (dict(methods=("XX",)), r"StudyConfig.methods.*valid: \[.NA., .SA., .IAGF-SA.\]"),
    (dict(trial_timeout_s=0.0), "trial_timeout_s"),
    (dict(devices=()), "devices"),
])
def test_study_config_rejects(kwargs, msg):
    with pytest.raises(ValueError, match=msg):
        StudyConfig(**kwargs)


def test_task_validation():
    with pytest.raises(IAGFError, match="unknown goal 'D'"):
        Task(("A", "D"))
    with pytest.raises(IAGFError, match="consecutive goals must differ"):
        Task(("A", "A"))
    with pytest.raises(IAGFError, match="participant_index"):
        make_schedule(StudyConfig(), -1)
