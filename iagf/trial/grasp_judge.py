"""The grasp judge: what a finished grasp attempt means for the trial.

* An item held (:attr:`GraspPhase.GRASPED`) in free play: success, whatever the item.
* The task's final goal held once every switch was prompted: success.
* Any other item held (or the final goal before its prompt): the wrong item; the trial ends.
* Nothing held (:attr:`GraspPhase.MISSED`): a miss; the trial goes on (the participant retries).
"""

from __future__ import annotations

from dataclasses import dataclass

from iagf.events import EventKind, TrialOutcome
from iagf.sim.grasp import GraspPhase


@dataclass(frozen=True)
class GraspVerdict:
    """The judge's answer: the ``event`` to log, the ``goal`` it names (the item held; None for a
    miss) and the trial's ``outcome`` (None: the trial goes on)."""

    event: EventKind
    goal: str | None
    outcome: TrialOutcome | None


def judge_grasp(phase: GraspPhase, item: str | None, *, final_goal: str, prompted_all: bool,
                free_play: bool) -> GraspVerdict:
    """The verdict on a finished grasp (``phase`` GRASPED or MISSED) holding ``item``.

    ``prompted_all``: every switch of the task has been prompted; ``free_play``: any item held
    is a success (module docstring).
    """
    if phase is GraspPhase.GRASPED:
        if free_play or (item == final_goal and prompted_all):
            return GraspVerdict(EventKind.GRASP_SUCCESS, item, TrialOutcome.SUCCESS)
        return GraspVerdict(EventKind.GRASP_WRONG, item, TrialOutcome.WRONG_ITEM)
    return GraspVerdict(EventKind.GRASP_MISSED, None, None)
