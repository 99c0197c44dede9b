"""What every policy π_g sees, and the one interface every policy library implements.

The paper's observation ``o_t`` is an RGB image plus the robot state (end-effector pose and
gripper state). Here the simulator's item poses stand in for the camera: the policy for goal g
sees the end-effector plane position x [m], its height z [m], the gripper state and the plane
position of item g [m]. The tool orientation is held fixed (pointing down) by the controller,
so the pose reduces to (x, z).

In the 3-D mode (beyond the paper) x is the TCP position (x, y, z) [m] in world axes,
z = x[2], and item g's position is its 3-D goal point, the pre-grasp point above the item
(:func:`iagf.sim.scene.goal_point`): the point the policy must bring the TCP to. ``dims`` = D
is the length of x and of every item row (2 or 3).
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
        x: end-effector position, shape (D,) [m] (world frame): the desk-plane position (D = 2)
            or the 3-D position (D = 3).
        z: end-effector height [m] (D = 3: x[2]).
        gripper: gripper state in [0, 1] (0 open, 1 closed).
        items: goal positions in goal order (A, B, C), shape (G, D) [m]: the items' plane
            positions (D = 2) or their 3-D goal (pre-grasp) points (D = 3).
    """

    x: NDArray[np.float64]
    z: float
    gripper: float
    items: NDArray[np.float64]

    @staticmethod
    def make(x: ArrayLike, z: float, gripper: float, items: ArrayLike) -> "PolicyObservation":
        """Validated constructor: raises :class:`IAGFError` naming the bad field.

        x (D,) with D = 2 or 3, items (G, D) of the same D. For D = 3 the stored z is x[2]
        (the ``z`` passed must still be finite).
        """
        xv = as_vector("x", x)
        D = xv.shape[0]
        if D not in (2, 3):
            raise IAGFError(f"x must have dimension 2 (plane) or 3 (3-D mode), got {D}")
        try:
            it = np.asarray(items, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise IAGFError(f"items must be a (G, {D}) array of goal positions, got {items!r}") from exc
        if it.ndim != 2 or it.shape[1] != D or it.shape[0] < 1:
            raise IAGFError(f"items must have shape (G, {D}) like x (dimension {D}), got {it.shape}")
        if not all_finite(it):
            raise IAGFError("items must be finite")
        zf = float(z)
        gf = float(gripper)
        if not np.isfinite(zf):
            raise IAGFError(f"z must be finite, got {z!r}")
        if not (np.isfinite(gf) and 0.0 <= gf <= 1.0):
            raise IAGFError(f"gripper must lie in [0, 1], got {gripper!r}")
        if D == 3:
            zf = float(xv[2])
        return PolicyObservation(x=xv, z=zf, gripper=gf, items=it)

    @property
    def dims(self) -> int:
        """D: 2 (planar) or 3 (3-D mode)."""
        return int(self.x.shape[0])


class GoalPolicies(Protocol):
    """A library of per-goal policies evaluated together, once per decision step.

    ``act(obs)`` returns ``a_g`` for every goal, shape (G, D): the next end-effector position
    [m] that π_g commands (D = ``dims``: the plane, or 3-D). Implementations may keep state across
    calls (ACT's temporal ensembling); ``reset()`` clears it at the start of a trial. A library
    without a ``dims`` attribute is planar (D = 2).
    """

    goals: tuple[str, ...]
    dims: int

    def reset(self) -> None: ...

    def act(self, obs: PolicyObservation) -> NDArray[np.float64]: ...


DIMS: tuple[int, ...] = (2, 3)
"""The supported dimensions D: 2 (the paper's planar protocol) and 3 (the 3-D mode)."""


def check_dims(dims: object) -> int:
    """``dims`` as 2 or 3, else :class:`IAGFError` naming it."""
    if isinstance(dims, bool) or not isinstance(dims, (int, np.integer)) or int(dims) not in DIMS:
        raise IAGFError(f"dims must be 2 (planar) or 3 (3-D mode), got {dims!r}")
    return int(dims)
