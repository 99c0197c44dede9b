"""The workspace the reference x_d is kept inside: the planar box and reach disc, the 3-D volume
and its reach ball.

A reference that would leave the workspace stops at its edge (the trial's shell then sets
ẋ_d = (x_d − x)/τ, so the arm slides along the edge). Points are float tuples [m]; every clamp
returns its input unchanged (the same floats) where the point is inside, and is a pure function.

3-D (beyond the paper): see :data:`WORKSPACE_CLAMP`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from iagf.errors import IAGFError

WORKSPACE_CLAMP = "box, reach cylinder, reach ball, z_range"
"""How x_d is kept inside the 3-D workspace: clamped into the layout's box (x, y) and its height
into ``Layout.z_range``, then moved radially (horizontally, at its height) within the reach of
the base's axis at that height: ``min(Layout.reach, ρ_ball(z))`` (:func:`reach_at_height`).
Criterion: the planar clamp unchanged on x, y (the horizontal reach that keeps the stretched
singular pose out of every method's reach), and, since the arm straightens sooner the higher
the TCP, a ball around the shoulder on the wrist point with the stretch the planar reach allows
at the height where it was measured (:data:`REACH_CALIBRATION_Z`). A reference that would
leave the volume stops at its edge and slides along it, at the height commanded."""

REACH_CALIBRATION_Z = 0.20
"""Height [m] of the TCP above the desk top at which ``Layout.reach`` (0.78 m) was measured:
the planar layouts' task plane. The reach ball (:class:`ReachBall`) passes through the planar
reach at this height, so every height gets the wrist-to-shoulder stretch the planar protocol
allows (m(q) ≈ 0.077 under the posture task, 3 cm short of the straightened pose); above it
the horizontal reach shrinks (≈ 0.72 m at z = 0.42 m, where the straight arm lies at ≈ 0.75 m),
below it the reach cylinder governs."""


def clamp_to_workspace(r0: float, r1: float, box: tuple[float, float, float, float],
                       reach: float) -> tuple[float, float]:
    """(r0, r1) [m] moved into the box (x_min, x_max, y_min, y_max) and then within ``reach`` [m]
    of the base's axis (the nearest point of the disc, radially); unchanged when inside both.
    The distance is √(r0² + r1²), the arithmetic of the compiled decision step's clamp
    (:mod:`iagf.trial.guide_kernel`; C's hypot rounds apart from CPython's in the last bit)."""
    lo0, hi0, lo1, hi1 = box
    r0 = min(max(r0, lo0), hi0)
    r1 = min(max(r1, lo1), hi1)
    d = math.sqrt(r0 * r0 + r1 * r1)
    if d > reach:
        r0, r1 = r0 * (reach / d), r1 * (reach / d)
    return r0, r1


class ReachBall:
    """The arm's reach at each height (see :data:`WORKSPACE_CLAMP`): the wrist point W (joint 6's
    anchor) of a TCP at horizontal distance ρ and height z [m] lies ``wrist_back`` [m] nearer the
    base's axis and ``wrist_up`` [m] above it (the tool held pointing down); the TCP is within
    reach when |W − S| ≤ ``radius`` [m], S the shoulder (joint 2's anchor, on the base's axis at
    ``shoulder_z`` [m]). Read from the arm's own model at its start pose."""

    __slots__ = ("shoulder_z", "wrist_back", "wrist_up", "radius")

    def __init__(self, shoulder_z: float, wrist_back: float, wrist_up: float, radius: float) -> None:
        self.shoulder_z = float(shoulder_z)
        self.wrist_back = float(wrist_back)
        self.wrist_up = float(wrist_up)
        self.radius = float(radius)

    @classmethod
    def of_arm(cls, arm, reach: float, calibration_z: float = REACH_CALIBRATION_Z) -> "ReachBall":
        """The ball of ``arm``'s model (a :class:`iagf.sim.arm.SimArm`) through the planar reach
        ``reach`` [m] at ``calibration_z`` [m] (:data:`REACH_CALIBRATION_Z`)."""
        import mujoco

        m, d = arm.model, arm.data
        j2 = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "panda_joint2")
        j6 = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "panda_joint6")
        if j2 < 0 or j6 < 0:
            raise IAGFError("the arm model has no panda_joint2/panda_joint6 to measure its reach from")
        s = np.asarray(d.xanchor[j2], dtype=float)
        w = np.asarray(d.xanchor[j6], dtype=float)
        x = np.asarray(arm.position, dtype=float)
        rho_x = math.hypot(x[0], x[1])
        wrist_back = rho_x - math.hypot(w[0], w[1])
        wrist_up = float(w[2] - x[2])
        radius = math.hypot(reach - wrist_back, calibration_z + wrist_up - s[2])
        return cls(s[2], wrist_back, wrist_up, radius)

    def horizontal_reach(self, z: float) -> float:
        """The largest horizontal distance ρ [m] of a TCP at height ``z`` [m] within the ball
        (0 where the ball does not reach that height)."""
        dz = z + self.wrist_up - self.shoulder_z
        q = self.radius * self.radius - dz * dz
        return self.wrist_back + math.sqrt(q) if q > 0.0 else 0.0


def reach_at_height(z: float, reach: float, ball: ReachBall | None) -> float:
    """The horizontal reach [m] at TCP height ``z`` [m]: ``min(reach, ball.horizontal_reach(z))``
    (``reach`` alone without a ball)."""
    return reach if ball is None else min(reach, ball.horizontal_reach(z))


def clamp_to_volume(r0: float, r1: float, r2: float, volume: tuple[float, ...],
                    reach: float, ball: ReachBall | None = None) -> tuple[float, float, float]:
    """(r0, r1, r2) [m] moved into the box (x_min, x_max, y_min, y_max, z_min, z_max), then
    horizontally within the reach at its height (:func:`reach_at_height`: ``reach`` [m] of the
    base's axis, and inside ``ball`` when given); unchanged when inside (see
    :data:`WORKSPACE_CLAMP`)."""
    lo0, hi0, lo1, hi1, lo2, hi2 = volume
    r0 = min(max(r0, lo0), hi0)
    r1 = min(max(r1, lo1), hi1)
    r2 = min(max(r2, lo2), hi2)
    d = math.hypot(r0, r1)
    lim = reach if ball is None else min(reach, ball.horizontal_reach(r2))
    if d > lim:
        r0, r1 = r0 * (lim / d), r1 * (lim / d)
    return r0, r1, r2


@dataclass(frozen=True)
class PlaneWorkspace:
    """The planar workspace: the layout's ``box`` (x_min, x_max, y_min, y_max) [m] and the
    ``reach`` [m] of the base's axis (:func:`clamp_to_workspace`)."""

    box: tuple[float, float, float, float]
    reach: float

    def clamp(self, r: tuple[float, ...]) -> tuple[float, float]:
        """``r`` (2 floats) [m] inside the workspace; the same floats where it is inside."""
        return clamp_to_workspace(r[0], r[1], self.box, self.reach)


@dataclass(frozen=True)
class VolumeWorkspace:
    """The 3-D workspace: the layout's ``volume`` (x_min, x_max, y_min, y_max, z_min, z_max) [m],
    the ``reach`` [m] of the base's axis and the arm's :class:`ReachBall` (:func:`clamp_to_volume`)."""

    volume: tuple[float, float, float, float, float, float]
    reach: float
    ball: ReachBall | None = None

    def clamp(self, r: tuple[float, ...]) -> tuple[float, float, float]:
        """``r`` (3 floats) [m] inside the volume; the same floats where it is inside."""
        return clamp_to_volume(r[0], r[1], r[2], self.volume, self.reach, self.ball)
