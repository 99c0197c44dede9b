"""The switch prompter: when the participant is asked to switch to the next goal of the task.

The paper prompts a switch when the end-effector reaches an invisible switching line across the
way from the start to the goal pursued (S2, S3). The first line lies on the way from the start
(the layout's; in 3-D its start point) to the first goal; S3's second on the way from where the
first prompt was heard to the second goal (:meth:`iagf.sim.scene.Layout.switch_line`). The line's
heading follows the goal item where it stands now. A task of n goals has n − 1 prompts; the
goal pursued (:attr:`SwitchPrompter.target`) is the task's goal after the prompts so far.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from iagf.scenarios import GOALS
from iagf.sim.scene import SwitchLine

#: (toward, origin) → the switching line on the way from ``origin`` (None: the layout's start) to ``toward`` [m].
LineOf = Callable[..., SwitchLine]


@dataclass(frozen=True, eq=False)
class SwitchPrompter:
    """The prompts of one trial so far: ``goals`` (the task's goal sequence), ``prompts`` (trial
    times [s] of the prompts given) and ``origin`` (where the current line starts: the point [m]
    where the last prompt was heard; before the first, the layout's start, None meaning its
    default). Immutable: :meth:`step` returns the prompter after a decision step."""

    goals: tuple[str, ...]
    prompts: tuple[float, ...] = ()
    origin: NDArray[np.float64] | None = None

    @property
    def target(self) -> str:
        """The goal the participant is asked to pursue now."""
        return self.goals[min(len(self.prompts), len(self.goals) - 1)]

    @property
    def pending(self) -> bool:
        """Whether a prompt is still to come (fewer than len(goals) − 1 given)."""
        return len(self.prompts) < len(self.goals) - 1

    def line(self, goal_points: NDArray[np.float64], line_of: LineOf) -> SwitchLine:
        """The switching line toward the goal pursued now; ``goal_points`` (G, dims) [m] where
        each goal of :data:`iagf.scenarios.GOALS` stands now."""
        return line_of(goal_points[GOALS.index(self.goals[len(self.prompts)])], origin=self.origin)

    def step(self, t: float, x: NDArray[np.float64], goal_points: NDArray[np.float64],
             line_of: LineOf) -> tuple["SwitchPrompter", SwitchLine | None]:
        """After a decision step at time ``t`` [s] with the end-effector at ``x`` [m]: the prompter
        (with a prompt at ``t`` if ``x`` is on or past the line, n·(x − p) ≥ 0) and the line
        checked (None when no prompt is pending)."""
        if not self.pending:
            return self, None
        line = self.line(goal_points, line_of)
        if line.signed_distance(x) >= 0.0:
            return replace(self, prompts=self.prompts + (t,), origin=x.copy()), line
        return self, line


def goal_points_of(points: Mapping[str, NDArray[np.float64]]) -> NDArray[np.float64]:
    """(G, dims) [m]: ``points`` by goal name, in the order of :data:`iagf.scenarios.GOALS`."""
    return np.array([points[g] for g in GOALS], dtype=float)
