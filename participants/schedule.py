"""Counterbalanced schedules: balanced (Williams) Latin squares.

A Williams square of order n has first row ``0, 1, n−1, 2, n−2, …`` and row r = first row + r
(mod n). Every condition appears once in every row and once in every column, and for even n
every ordered pair (a, b), a ≠ b, is adjacent (a directly before b) in exactly one row — first-
order carry-over is balanced. For odd n no such square of n rows exists; the n mirrored rows are
appended (2n rows) and then every ordered pair is adjacent exactly twice.

Participant p (0-based enrolment ordinal) gets, for a study seed s:

* device order: row ``p mod R_dev`` of the device square (2 devices → 2 rows),
* method order: row ``(p div R_dev) mod R_meth`` (3 methods → 6 rows), so 12 participants see
  every device order × method order combination exactly once (2 × 6),
* scenario order: row ``p mod R_scen`` of the scenario square (3 scenarios → 6 rows),
* task assignment per scenario: the first k (= 2) tasks of row ``p mod R_task`` of that
  scenario's task square; each task is assigned to exactly k of every n consecutive
  participants of a square of n rows (each square column holds each task once).

The seed relabels the conditions of each square and permutes its rows (both preserve the
properties above), so a study's schedules are reproducible from its seed alone. Rows are used in
full cycles: balance holds exactly for every complete cycle of participants.

Trial order within a participant: device blocks in device order; within each block, method
blocks in method order (the same in both device blocks); within each method block the scenarios
in scenario order, each with its k tasks in assigned order. The questionnaires (CAS, SUS for
every method) follow each device block.
"""

from __future__ import annotations

import hashlib
import random
from collections.abc import Sequence
from dataclasses import dataclass

from iagf.errors import IAGFError
from participants.study import Device, Method, StudyConfig, Task


def williams_square(n: int) -> tuple[tuple[int, ...], ...]:
    """Balanced Latin square of order n: n rows for even n, 2n rows (with mirrors) for odd n."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise IAGFError(f"williams_square: n must be a positive integer, got {n!r}")
    first = [0]
    lo, hi = 1, n - 1
    take_lo = True
    while len(first) < n:
        if take_lo:
            first.append(lo)
            lo += 1
        else:
            first.append(hi)
            hi -= 1
        take_lo = not take_lo
    rows = [tuple((c + r) % n for c in first) for r in range(n)]
    if n % 2 == 1 and n > 1:
        rows += [tuple(reversed(row)) for row in rows]
    return tuple(rows)


def _rng(seed: int, label: str) -> random.Random:
    # String seeds are hashed with SHA-512 by random.Random: stable across Python versions.
    return random.Random(f"iagf-sa:{seed}:{label}")


@dataclass(frozen=True)
class SeededSquare:
    """A Williams square over ``items`` with seed-relabelled symbols and seed-permuted rows."""

    items: tuple
    rows: tuple[tuple[int, ...], ...]

    @classmethod
    def build(cls, items: Sequence, *, seed: int, label: str) -> SeededSquare:
        rng = _rng(seed, label)
        base = williams_square(len(items))
        relabel = list(range(len(items)))
        rng.shuffle(relabel)
        order = list(range(len(base)))
        rng.shuffle(order)
        rows = tuple(tuple(relabel[c] for c in base[i]) for i in order)
        return cls(tuple(items), rows)

    def row(self, i: int) -> tuple:
        return tuple(self.items[c] for c in self.rows[i % len(self.rows)])

    def __len__(self) -> int:
        return len(self.rows)


@dataclass(frozen=True)
class TrialPlan:
    """One scheduled trial.

    ``mode_label`` ("Mode 1", …) is what the participant sees instead of the method: the
    method's position within the device block, so the method stays hidden but can be rated.
    """

    index: int
    device: Device
    method: Method
    scenario: str
    task: Task
    device_block: int
    mode_label: str
    seed: int
    timeout_s: float  # [s]


@dataclass(frozen=True)
class Schedule:
    participant_index: int
    device_order: tuple[Device, ...]
    method_order: tuple[Method, ...]
    scenario_order: tuple[str, ...]
    tasks: tuple[tuple[str, tuple[Task, ...]], ...]  # (scenario id, assigned tasks)
    trials: tuple[TrialPlan, ...]

    def tasks_for(self, scenario: str) -> tuple[Task, ...]:
        return dict(self.tasks)[scenario]

    def block_trials(self, device: Device) -> tuple[TrialPlan, ...]:
        return tuple(t for t in self.trials if t.device == device)

    def mode_label(self, device: Device, method: Method) -> str:
        return f"Mode {self.method_order.index(method) + 1}"


def mode_label_to_method(schedule: Schedule, label: str) -> Method:
    for i, m in enumerate(schedule.method_order):
        if label == f"Mode {i + 1}":
            return m
    valid = [f"Mode {i + 1}" for i in range(len(schedule.method_order))]
    raise IAGFError(f"unknown mode label {label!r}; valid: {valid}")


def trial_seed(study_seed: int, participant_index: int, trial_index: int) -> int:
    """Deterministic 31-bit seed of one trial (layout noise, simulated operators)."""
    h = hashlib.sha256(f"{study_seed}:{participant_index}:{trial_index}".encode()).digest()
    return int.from_bytes(h[:4], "big") & 0x7FFFFFFF


def squares(config: StudyConfig) -> dict[str, SeededSquare]:
    """The study's seeded squares: ``device``, ``method``, ``scenario``, ``task:<scenario>``."""
    out = {
        "device": SeededSquare.build(config.devices, seed=config.seed, label="device"),
        "method": SeededSquare.build(config.methods, seed=config.seed, label="method"),
        "scenario": SeededSquare.build(config.scenario_ids, seed=config.seed, label="scenario"),
    }
    for sc in config.scenarios:
        out[f"task:{sc.id}"] = SeededSquare.build(sc.tasks, seed=config.seed, label=f"task:{sc.id}")
    return out


def make_schedule(config: StudyConfig, participant_index: int) -> Schedule:
    """The counterbalanced schedule of participant ``participant_index`` (0-based ordinal)."""
    p = participant_index
    if isinstance(p, bool) or not isinstance(p, int) or p < 0:
        raise IAGFError(f"make_schedule: participant_index must be an integer >= 0, got {p!r}")
    sq = squares(config)
    devices = sq["device"].row(p)
    methods = sq["method"].row(p // len(sq["device"]))
    scen = sq["scenario"].row(p)
    k = config.tasks_per_scenario
    tasks = tuple((s, sq[f"task:{s}"].row(p)[:k]) for s in config.scenario_ids)
    task_map = dict(tasks)
    trials: list[TrialPlan] = []
    for b, dev in enumerate(devices):
        for mi, meth in enumerate(methods):
            for s in scen:
                for task in task_map[s]:
                    i = len(trials)
                    trials.append(TrialPlan(
                        index=i, device=dev, method=meth, scenario=s, task=task, device_block=b,
                        mode_label=f"Mode {mi + 1}", seed=trial_seed(config.seed, p, i),
                        timeout_s=config.trial_timeout_s,
                    ))
    assert len(trials) == config.n_trials
    return Schedule(p, devices, methods, scen, tasks, tuple(trials))
