"""What happens in a trial, and what it comes to: the trial's event and outcome vocabulary.

Events are appended by the trial as they happen (trial time ``t`` [s]); the outcome is set once,
when the trial ends. Both are :class:`enum.StrEnum`, so they read and serialise as the plain words
the recordings, the API and the study database carry.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from iagf.errors import IAGFError


class EventKind(enum.StrEnum):
    """The kinds of :class:`TrialEvent`."""

    SWITCH_PROMPT = "switch_prompt"  #: the participant is asked to switch; goal = the new goal
    GRASP_START = "grasp_start"  #: the grasp primitive started
    GRASP_SUCCESS = "grasp_success"  #: the target item (free play: any item) is held; goal = it
    GRASP_MISSED = "grasp_missed"  #: the grasp closed on nothing
    GRASP_WRONG = "grasp_wrong"  #: another item than the target is held; goal = that item
    TIMEOUT = "timeout"  #: the trial's time ran out
    COMMAND_REFUSED = "command_refused"  #: the arm refused a command; detail = the reason


class TrialOutcome(enum.StrEnum):
    """How a trial ended."""

    SUCCESS = "success"
    WRONG_ITEM = "wrong_item"
    TIMEOUT = "timeout"


@dataclass(frozen=True)
class TrialEvent:
    """Something that happened at trial time ``t`` [s]: its ``kind``, the ``goal`` it concerns
    (see :class:`EventKind`) and a ``detail`` text (the refusal's reason)."""

    t: float
    kind: EventKind
    goal: str | None = None
    detail: str | None = None

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "kind", EventKind(self.kind))
        except ValueError:
            raise IAGFError(f"TrialEvent.kind must be one of {[k.value for k in EventKind]}, "
                            f"got {self.kind!r}") from None
