"""The tutorial's guided steps, judged from successive simulation states (pure: no clock, no I/O).

The tutorial (paper: "a 5-minute tutorial", Sec. "Participants and Procedure") teaches what a
trial asks of the participant. Its steps, in this order — a step counts only once the step
before it is done, so each one is seen and done on purpose:

``steer``
    the gripper has travelled at least :data:`STEER_PATH_M` along its path in the desk plane
    (the sum of ``|x_k − x_{k−1}|`` [m] over the observations since the tutorial began);
``stop``
    then it has held still — ``|ẋ| ≤`` :data:`STILL_SPEED` [m/s] at every observation — for
    :data:`STILL_HOLD_S` of simulated time [s];
``grasp``
    then an item (any of A, B, C) was grasped;
``switch``
    then a switch prompt named an item and that item was grasped after the prompt (the same
    audio prompt a goal-switching trial plays; a grasp of another item does not count).

Thresholds (the paper gives none): 0.15 m is about half the distance from the start pose to an
item, a deliberate motion rather than a nudge of the stick; 0.01 m/s over 1 s is a stop a
participant makes on purpose (the arm's own settling after a stop is well under 0.01 m/s
within ~0.3 s of zero command).

:func:`judge` is the whole rule: it maps a :class:`TutorialProgress` and one
:class:`TutorialObs` to the next progress. Invariants: ``done`` only grows, always in
:data:`STEPS` order; observations must come in non-decreasing time.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace

from iagf.errors import IAGFError


class TutorialStep(enum.StrEnum):
    """A guided step of the tutorial (see the module docstring for when each is done)."""

    STEER = "steer"
    STOP = "stop"
    GRASP = "grasp"
    SWITCH = "switch"


#: The steps, in the order they must be done.
STEPS: tuple[TutorialStep, ...] = tuple(TutorialStep)
#: What the participant is asked to do at each step (the page shows these).
STEP_TEXT: dict[TutorialStep, str] = {
    TutorialStep.STEER: "Steer the gripper around the desk with your device.",
    TutorialStep.STOP: "Let go of the stick: hold the gripper still for a moment.",
    TutorialStep.GRASP: "Move over any item and press grasp (A / left button / Space).",
    TutorialStep.SWITCH: "Listen: when a new item is named, switch to it and grasp that one.",
}
#: Path length in the desk plane that completes "steer" [m].
STEER_PATH_M = 0.15
#: Speed at or below which the gripper counts as still [m/s].
STILL_SPEED = 0.01
#: How long the gripper must stay still to complete "stop" [s of simulated time].
STILL_HOLD_S = 1.0


@dataclass(frozen=True)
class TutorialObs:
    """One observation of the tutorial's simulation.

    t: simulated time [s]; x, x_dot: end-effector position [m] and velocity [m/s] in the desk
    plane (2 values each); prompt: the item a switch prompt named at this observation (else
    None); grasped: the item a grasp closed on at this observation (else None).
    """

    t: float
    x: tuple[float, float]
    x_dot: tuple[float, float]
    prompt: str | None = None
    grasped: str | None = None

    def __post_init__(self) -> None:
        for name in ("x", "x_dot"):
            v = tuple(float(a) for a in getattr(self, name))
            if len(v) != 2 or not all(math.isfinite(a) for a in v):
                raise IAGFError(f"TutorialObs.{name} must be 2 finite numbers, got {getattr(self, name)!r}")
            object.__setattr__(self, name, v)
        if not math.isfinite(self.t):
            raise IAGFError(f"TutorialObs.t must be finite [s], got {self.t!r}")


@dataclass(frozen=True)
class TutorialProgress:
    """Where the tutorial stands: the steps done (in order) and what the next step has seen."""

    done: tuple[TutorialStep, ...] = ()
    path_m: float = 0.0  # path travelled so far [m]
    last: tuple[float, float] | None = None  # the previous observation's x [m]
    last_t: float | None = None  # the previous observation's t [s]
    still_since: float | None = None  # start of the current still spell [s], None: moving
    prompted: str | None = None  # the item the latest switch prompt named (after "grasp")

    @property
    def step(self) -> TutorialStep | None:
        """The step to do now (None: all done)."""
        return STEPS[len(self.done)] if len(self.done) < len(STEPS) else None

    @property
    def complete(self) -> bool:
        return len(self.done) == len(STEPS)

    def public(self) -> list[dict]:
        """The steps for the page: id, text and whether the server judged it done."""
        return [{"id": s.value, "text": STEP_TEXT[s], "done": s in self.done, "now": s is self.step}
                for s in STEPS]


def judge(p: TutorialProgress, obs: TutorialObs) -> TutorialProgress:
    """The progress after ``obs`` (see the module docstring for the rule)."""
    if p.last_t is not None and obs.t < p.last_t:
        raise IAGFError(f"tutorial observations must come in time order: t={obs.t} after {p.last_t}")
    step = p.step
    if step is None:
        return p
    moved = 0.0 if p.last is None else math.hypot(obs.x[0] - p.last[0], obs.x[1] - p.last[1])
    still = math.hypot(*obs.x_dot) <= STILL_SPEED
    still_since = (p.still_since if p.still_since is not None else obs.t) if still else None
    q = replace(p, path_m=p.path_m + moved, last=obs.x, last_t=obs.t, still_since=still_since)
    done = q.done
    if step is TutorialStep.STEER and q.path_m >= STEER_PATH_M:
        done += (step,)
        q = replace(q, still_since=None)  # the stop is timed from after the steer
    elif step is TutorialStep.STOP and still_since is not None and obs.t - still_since >= STILL_HOLD_S:
        done += (step,)
    elif step is TutorialStep.GRASP and obs.grasped is not None:
        done += (step,)
    elif step is TutorialStep.SWITCH:
        if obs.prompt is not None:
            q = replace(q, prompted=obs.prompt)
        elif obs.grasped is not None and q.prompted is not None and obs.grasped == q.prompted:
            done += (step,)
    return replace(q, done=done)


__all__ = ["STEPS", "STEP_TEXT", "STEER_PATH_M", "STILL_HOLD_S", "STILL_SPEED", "TutorialObs",
           "TutorialProgress", "TutorialStep", "judge"]
