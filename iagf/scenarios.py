"""The paper's scenarios and tasks (Sec. "Task and Scenarios") and the intent schedule.

* S1 — single-minded: one goal kept throughout (tasks A, B, C).
* S2 — goal-switching: one switch, prompted at the virtual switching line
  (A→C, C→A, B→A, B→C).
* S3 — indecisive exploration: two switches back to the first goal
  (A→B→A, C→B→C, B→A→B, B→C→B).

The paper prompts a switch "when the robot reached" an invisible switching line. S3 needs a
second prompt, once the end-effector is already past that line; the trial draws the same kind
of line again, on the way from where the first prompt was heard to the second goal (see
:meth:`iagf.sim.scene.Layout.switch_line`).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from iagf.errors import IAGFError

GOALS: tuple[str, ...] = ("A", "B", "C")
"""The goal items, in index order of every posterior (P[0] is A)."""


class Scenario(enum.Enum):
    S1 = "S1"
    S2 = "S2"
    S3 = "S3"

    @property
    def title(self) -> str:
        return {"S1": "single-minded", "S2": "goal-switching", "S3": "indecisive exploration"}[self.value]

    @property
    def switches(self) -> int:
        """Number of prompted goal switches in each task of this scenario."""
        return {"S1": 0, "S2": 1, "S3": 2}[self.value]


@dataclass(frozen=True)
class Task:
    """One task: its scenario and the sequence of goals the operator is asked to pursue."""

    scenario: Scenario
    goals: tuple[str, ...]

    def __post_init__(self) -> None:
        if not isinstance(self.scenario, Scenario):
            raise IAGFError(f"scenario must be a Scenario, got {self.scenario!r}")
        if not self.goals or any(g not in GOALS for g in self.goals):
            raise IAGFError(f"goals must be a non-empty sequence of {GOALS}, got {self.goals!r}")
        if len(self.goals) != self.scenario.switches + 1:
            raise IAGFError(
                f"{self.scenario.value} tasks have {self.scenario.switches + 1} goal(s), got {self.goals!r}"
            )
        if any(a == b for a, b in zip(self.goals, self.goals[1:])):
            raise IAGFError(f"consecutive goals must differ, got {self.goals!r}")

    @property
    def name(self) -> str:
        return "→".join(self.goals)

    @property
    def final_goal(self) -> str:
        return self.goals[-1]

    @classmethod
    def parse(cls, text: str) -> "Task":
        """``"A"``, ``"A->C"``, ``"A→B→A"`` → the task of the matching scenario."""
        goals = tuple(t.strip().upper() for t in text.replace("→", "->").split("->") if t.strip())
        scenario = {1: Scenario.S1, 2: Scenario.S2, 3: Scenario.S3}.get(len(goals))
        if scenario is None:
            raise IAGFError(f"a task names 1 to 3 goals like 'A' or 'A->C', got {text!r}")
        task = cls(scenario, goals)
        if task not in TASKS[scenario]:
            names = ", ".join(t.name for t in TASKS[scenario])
            raise IAGFError(f"{text!r} is not a task of {scenario.value} (its tasks: {names})")
        return task


TASKS: dict[Scenario, tuple[Task, ...]] = {
    Scenario.S1: tuple(Task(Scenario.S1, (g,)) for g in "ABC"),
    Scenario.S2: tuple(Task(Scenario.S2, tuple(p)) for p in ("AC", "CA", "BA", "BC")),
    Scenario.S3: tuple(Task(Scenario.S3, tuple(p)) for p in ("ABA", "CBC", "BAB", "BCB")),
}
"""The paper's tasks, exactly as it lists them."""


def goal_index(name: str) -> int:
    try:
        return GOALS.index(name)
    except ValueError:
        raise IAGFError(f"unknown goal {name!r}; goals are {GOALS}") from None
