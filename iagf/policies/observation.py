"""What every policy π_g sees, and the one interface every policy library implements.

The paper's observation ``o_t`` is an RGB image plus the robot state (end-effector pose and
gripper state). Here the simulator's item poses stand in for the camera: the policy for goal g
sees the end-effector plane position x [m], its height z [m], the gripper state and the plane
position of item g [m]. The tool orientation is held fixed (pointing down) by the controller,
so the pose reduces to (x, z).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from iagf.control import all_finite, as_vector
from iagf.errors import IAGFError


@dataclass(frozen=True)
class PolicyObservation:
    """One observation o_t, shared by all goals.

    Attributes:
        x: end-effector position in the desk plane, shape (2,) [m] (world frame).
        z: end-effector height [m].
        gripper: gripper state in [0, 1] (0 open, 1 closed).
        items: plane positions of the goal items in goal order (A, B, C), shape (G, 2) [m].
    """

    x: NDArray[np.float64]
    z: float
    gripper: float
    items: NDArray[np.float64]

    @staticmethod
    def make(x: ArrayLike, z: float, gripper: float, items: ArrayLike) -> "PolicyObservation":
        """Validated constructor: raises :class:`IAGFError` naming the bad field."""
        xv = as_vector("x", x, 2)
        try:
            it = np.asarray(items, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise IAGFError(f"items must be a (G, 2) array of plane positions, got {items!r}") from exc
        if it.ndim != 2 or it.shape[1] != 2 or it.shape[0] < 1:
            raise IAGFError(f"items must have shape (G, 2), got {it.shape}")
        if not all_finite(it):
            raise IAGFError("items must be finite")
        zf = float(z)
        gf = float(gripper)
        if not np.isfinite(zf):
            raise IAGFError(f"z must be finite, got {z!r}")
        if not (np.isfinite(gf) and 0.0 <= gf <= 1.0):
            raise IAGFError(f"gripper must lie in [0, 1], got {gripper!r}")
        return PolicyObservation(x=xv, z=zf, gripper=gf, items=it)


class GoalPolicies(Protocol):
    """A library of per-goal policies evaluated together, once per decision step.

    ``act(obs)`` returns ``a_g`` for every goal, shape (G, 2): the next end-effector plane
    position [m] that π_g commands. Implementations may keep state across calls (ACT's temporal
    ensembling); ``reset()`` clears it at the start of a trial.
    """

    goals: tuple[str, ...]

    def reset(self) -> None: ...

    def act(self, obs: PolicyObservation) -> NDArray[np.float64]: ...
