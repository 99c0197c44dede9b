"""The grasp primitive: descend – close – lift – hold, a state machine advanced once per tick.

The TCP descends from the task plane to the grasp height of the item under it (its
``Item.grasp_z``; 2 cm above the desk if no item lies within ``capture_radius``), closes the
fingers, lifts back to the plane and holds. The grasp *succeeds for an item* when that item has
risen at least ``min_lift`` = 5 cm and touches both fingers for ``hold_time`` = 0.5 s without
interruption; otherwise the outcome records "nothing". Which item ends up held is recorded, so
a wrong item is visible as such (``GraspStatus.item`` ≠ the target).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np


class GraspPhase(Enum):
    IDLE = "idle"
    DESCEND = "descend"
    CLOSE = "close"
    LIFT = "lift"
    HOLD = "hold"
    GRASPED = "grasped"  # finished: ``item`` was lifted ≥ min_lift between both fingers for hold_time
    MISSED = "missed"  # finished: nothing held

    @property
    def finished(self) -> bool:
        return self in (GraspPhase.GRASPED, GraspPhase.MISSED)


@dataclass(frozen=True)
class GraspStatus:
    """Phase of the primitive and the item held (``None`` if none); ``t_done`` [s] sim time."""

    phase: GraspPhase
    item: str | None = None
    t_done: float | None = None

    def succeeded(self, target: str) -> bool:
        """Whether the finished grasp holds ``target``."""
        return self.phase is GraspPhase.GRASPED and self.item == target


@dataclass(frozen=True)
class GraspParams:
    """Speeds [m/s], durations [s] and thresholds [m] of the primitive."""

    descend_speed: float = 0.2
    lift_speed: float = 0.2
    close_time: float = 0.4
    hold_time: float = 0.5
    min_lift: float = 0.05
    capture_radius: float = 0.04
    empty_z: float = 0.02
    finger_open: float = 0.04


class GraspPrimitive:
    """Drives the TCP height target and the finger command; reads contacts to judge the grasp.

    ``step(t, xy, z_plane, item_xyz, touching)`` returns (z_d, finger command [m]) for this
    tick; ``item_xyz`` maps item name → current centre (3,), ``touching`` is a callable
    ``name -> bool`` (the item touches both fingers).
    """

    def __init__(self, items, *, params: GraspParams = GraspParams()) -> None:
        self.items = {it.name: it for it in items}
        self.p = params
        self.status = GraspStatus(GraspPhase.IDLE)
        self._t0 = 0.0
        self._z = 0.0
        self._z_grasp = 0.0
        self._lift_ref: dict[str, float] = {}
        self._held_since: dict[str, float] = {}

    def start(self, t: float, xy, z_now: float, item_xyz: dict[str, np.ndarray]) -> None:
        """Begin a grasp at sim time t [s] from the TCP at (xy, z_now)."""
        near = None
        best = self.p.capture_radius
        for name, pos in item_xyz.items():
            dist = float(np.hypot(pos[0] - xy[0], pos[1] - xy[1]))
            if dist <= best:
                near, best = name, dist
        self._z_grasp = self.items[near].grasp_z if near else self.p.empty_z
        self._z = z_now
        self._t0 = t
        self._lift_ref = {n: float(p[2]) for n, p in item_xyz.items()}
        self._held_since = {}
        self.status = GraspStatus(GraspPhase.DESCEND)

    @property
    def active(self) -> bool:
        return self.status.phase not in (GraspPhase.IDLE,) and not self.status.phase.finished

    def step(self, t: float, dt: float, z_plane: float, item_xyz, touching) -> tuple[float, float]:
        p = self.p
        ph = self.status.phase
        closed = 0.0
        if ph is GraspPhase.DESCEND:
            self._z = max(self._z - p.descend_speed * dt, self._z_grasp)
            if self._z <= self._z_grasp and t - self._t0 > 0.1:
                self._t0 = t
                self.status = GraspStatus(GraspPhase.CLOSE)
            return self._z, p.finger_open
        if ph is GraspPhase.CLOSE:
            if t - self._t0 >= p.close_time:
                self.status = GraspStatus(GraspPhase.LIFT)
            return self._z, closed
        if ph is GraspPhase.LIFT:
            self._z = min(self._z + p.lift_speed * dt, z_plane)
            if self._z >= z_plane:
                self._t0 = t
                self.status = GraspStatus(GraspPhase.HOLD)
            return self._z, closed
        if ph is GraspPhase.HOLD:
            for name, pos in item_xyz.items():
                ok = pos[2] - self._lift_ref[name] >= p.min_lift and touching(name)
                if ok:
                    self._held_since.setdefault(name, t)
                    if t - self._held_since[name] >= p.hold_time:
                        self.status = GraspStatus(GraspPhase.GRASPED, name, t)
                        return self._z, closed
                else:
                    self._held_since.pop(name, None)
            if t - self._t0 >= p.hold_time + 0.5:
                self.status = GraspStatus(GraspPhase.MISSED, None, t)
            return self._z, closed
        if ph is GraspPhase.GRASPED:
            return z_plane, closed
        return z_plane, p.finger_open  # IDLE or MISSED: fingers open, TCP in the plane
