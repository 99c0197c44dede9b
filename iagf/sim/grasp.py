"""The grasp primitive: centre – descend – close – lift – hold, a state machine advanced once per tick.

Pressing grasp starts the primitive at the TCP's current position. If an item's centre lies
within ``GraspParams.capture_radius`` of the TCP in the desk plane (:func:`item_under_gripper`,
the one criterion the primitive and the browser's "graspable" highlight share), the primitive
*centres* on it: while the TCP descends from the task plane, its planar target moves toward
the item's current centre at ``centre_speed``, and the fingertips stay ``clearance`` above the
item's top until the TCP is within ``align_tol`` of that centre; then it descends to the item's
``Item.grasp_z``, closes the fingers, lifts back to the plane and holds. This is the lateral
servo an operator's grasp button triggers on teleoperated arms with a wrist camera; the
capture radius is kept small (2 cm, well inside the 5 cm radius of the paper's alignment
time, :data:`iagf.metrics.ALIGNMENT_RADIUS`) so the fine-tuning near the target the paper
measures still has to be done by the person.

With no item in the capture radius the primitive still descends, closes and lifts (a visible
miss), but its fingertips stay ``clearance`` above the top of every item within
``hand_reach`` of the TCP, and at least ``empty_z`` above the desk: a miss never strikes,
squeezes or shoves an item.

The grasp *succeeds for an item* when that item has risen at least ``min_lift`` = 5 cm and
touches both fingers for ``hold_time`` = 0.5 s without interruption; otherwise the outcome
records "nothing". Which item ends up held is recorded, so a wrong item is visible as such
(``GraspStatus.item`` ≠ the target).

In the 3-D mode (``GraspPrimitive(..., dims=3)``) the TCP is not at a fixed task
plane: the grasp starts from the TCP's current height, an item is captured only when the TCP
is also at the right height — from the item's grasp height up to ``capture_height`` above its
pre-grasp point (:func:`iagf.sim.scene.goal_point`) — and after closing the lift returns to the
height where the grasp began (or to the item's pre-grasp point, if it began lower: the item
then rises at least ``min_lift``). A miss never descends onto a shelf or an item under the
hand, and never rises above where it began.

Frames and units: world frame of :mod:`iagf.sim.scene` (desk top z = 0), lengths [m], speeds
[m/s], times [s].
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from enum import Enum

import numpy as np
from numpy.typing import ArrayLike

from iagf.errors import IAGFError
from iagf.sim.scene import GRASP_APPROACH_Z


class GraspPhase(Enum):
    IDLE = "idle"
    DESCEND = "descend"  # includes the lateral centring on the captured item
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


#: Capture radius [m] of the centring servo: the operator must bring the TCP this close (in the
#: plane) to an item's centre. 2 cm: a TCP offset of 1.5 cm in any direction is grasped (the
#: tolerance a person can judge with the view aids), while the paper's alignment radius
#: (5 cm) stays 2.5× larger, so fine-tuning near the target remains the person's work.
CAPTURE_RADIUS = 0.02
#: Vertical capture tolerance [m] of a 3-D grasp: the TCP may be at most this far above an
#: item's pre-grasp point (and no lower than its grasp height). 2 cm, the horizontal capture
#: radius: the same tolerance in every direction, the paper's 5 cm alignment radius still 2.5×
#: larger, so the fine approach in height remains the person's work as it is in the plane.
CAPTURE_HEIGHT = 0.02
#: Half extents (x, y) [m] of the hand's footprint around the TCP with the tool down: the
#: panda_hand collision mesh spans ±32 mm along world x and ±106 mm along y (the finger axis);
#: rounded up to (35, 110) mm. A 3-D miss keeps the fingertips above a shelf this footprint
#: overlaps.
HAND_HALF_EXTENTS = (0.035, 0.11)


@dataclass(frozen=True)
class GraspParams:
    """Speeds [m/s], durations [s] and distances [m] of the primitive.

    descend_speed / lift_speed: vertical TCP speeds; centre_speed: speed of the planar target
    while centring (the Franka's Cartesian limit is 1.7 m/s; 0.1 m/s centres 1.5 cm in 0.15 s);
    close_time: time the fingers get to close (Franka Hand: 0.1 m/s max finger-width speed,
    80 mm stroke → 0.8 s from fully open; items are ≥ 18 mm wide, so ≤ 0.31 s of travel);
    align_tol: planar TCP error to the item's centre below which the fingers go past its top;
    clearance: fingertip gap above an item's top while centring or while missing;
    hand_reach: planar radius around the TCP within which an item lies under the hand (its
    body spans ±0.1 m along the finger axis); fingertip_depth: how far the fingertip pads reach
    below the TCP (URDF pad: 18.5 mm tall, centred 0.25 mm below the TCP → 9.5 mm);
    empty_z: TCP height of a grasp at nothing; finger_open: open finger position (40 mm per
    finger, the Franka Hand's 80 mm stroke); capture_height: the 3-D mode's vertical capture
    tolerance above the pre-grasp point (:data:`CAPTURE_HEIGHT`).
    """

    descend_speed: float = 0.2
    lift_speed: float = 0.2
    close_time: float = 0.4
    hold_time: float = 0.5
    min_lift: float = 0.05
    capture_radius: float = CAPTURE_RADIUS
    centre_speed: float = 0.1
    align_tol: float = 0.002
    clearance: float = 0.01
    hand_reach: float = 0.12
    fingertip_depth: float = 0.0095
    empty_z: float = 0.02
    finger_open: float = 0.04
    capture_height: float = CAPTURE_HEIGHT

    def __post_init__(self) -> None:
        for f in ("descend_speed", "lift_speed", "close_time", "hold_time", "min_lift", "capture_radius",
                  "centre_speed", "align_tol", "hand_reach", "empty_z", "finger_open", "capture_height"):
            v = getattr(self, f)
            if not (math.isfinite(v) and v > 0):
                raise IAGFError(f"GraspParams.{f} must be finite and > 0, got {v!r}")
        for f in ("clearance", "fingertip_depth"):
            v = getattr(self, f)
            if not (math.isfinite(v) and v >= 0):
                raise IAGFError(f"GraspParams.{f} must be finite and >= 0, got {v!r}")


def capture_band(item, centre_z: float, *, capture_height: float = CAPTURE_HEIGHT) -> tuple[float, float]:
    """(z_lo, z_hi) [m]: the TCP heights from which a 3-D grasp captures ``item`` (an
    :class:`iagf.sim.scene.Item`) whose centre is at height ``centre_z`` [m]: from its grasp
    height (2 cm below its top, at least 12.5 mm above its bottom) to ``capture_height`` above
    its pre-grasp point (top + :data:`iagf.sim.scene.GRASP_APPROACH_Z`)."""
    bottom = float(centre_z) - 0.5 * item.height
    top = bottom + item.height
    return bottom + max(item.height - 0.02, 0.0125), top + GRASP_APPROACH_Z + capture_height


def item_under_gripper(
    tcp_xy: ArrayLike, item_xyz: Mapping[str, ArrayLike], *, capture_radius: float = CAPTURE_RADIUS,
    tcp_z: float | None = None, items: Mapping | None = None, capture_height: float = CAPTURE_HEIGHT,
) -> str | None:
    """The item a grasp started at ``tcp_xy`` [m] would centre on and take, or ``None``.

    The nearest item whose centre (``item_xyz``: name → (3,) or (2,) [m], current poses) lies
    within ``capture_radius`` [m] of the TCP in the desk plane; ties go to the first in order.
    The grasp primitive and the browser's "graspable" highlight both use this function.

    3-D mode: given the TCP height ``tcp_z`` [m], an item counts only when that height lies in
    its :func:`capture_band`; ``items`` (name → :class:`iagf.sim.scene.Item`) gives their
    sizes and ``item_xyz`` must then hold (3,) centres.
    """
    x, y = float(tcp_xy[0]), float(tcp_xy[1])
    if tcp_z is not None:
        if items is None:
            raise IAGFError("item_under_gripper: the 3-D criterion (tcp_z given) needs items (name -> Item)")
        z = float(tcp_z)
    near, best = None, float(capture_radius)
    for name, pos in item_xyz.items():
        dist = math.hypot(float(pos[0]) - x, float(pos[1]) - y)
        if dist <= best:
            if tcp_z is not None:
                if len(pos) != 3:
                    raise IAGFError(f"item_under_gripper: item {name}'s centre must be (3,) in 3-D, got {len(pos)}")
                lo, hi = capture_band(items[name], float(pos[2]), capture_height=capture_height)
                if not lo <= z <= hi:
                    continue
            near, best = name, dist
    return near


class GraspPrimitive:
    """Drives the TCP target (plane and height) and the finger command; reads contacts to judge the grasp.

    ``start(t, xy, z_now, item_xyz)`` begins a grasp; ``step(t, dt, z_plane, tcp_xy, item_xyz,
    touching)`` returns (x_d, y_d, z_d [m], finger command [m]) for this tick (z_plane: the
    height the lift returns to — the task plane in 2-D, :attr:`lift_z` in 3-D). ``item_xyz``
    maps item name → current centre (3,) [m]; ``touching`` is a callable ``name -> bool`` (the
    item touches both fingers). Invariants: the planar target moves at most
    ``centre_speed · dt`` per tick and stays within ``capture_radius`` of where the grasp
    started; z_d never rises above the task plane (3-D: above ``lift_z``).
    ``dims`` 3 selects the 3-D capture and lift (module docstring); ``shelves`` (3-D) are the
    layout's :class:`iagf.sim.scene.Shelf` boxes a miss must stay above.
    """

    def __init__(self, items, *, params: GraspParams = GraspParams(), dims: int = 2, shelves=()) -> None:
        if dims not in (2, 3):
            raise IAGFError(f"GraspPrimitive: dims must be 2 or 3, got {dims!r}")
        self.items = {it.name: it for it in items}
        self.p = params
        self.dims = dims
        self.shelves = tuple(shelves)
        self.lift_z = 0.0  # 3-D: the height the lift returns to [m] (set by start)
        self.status = GraspStatus(GraspPhase.IDLE)
        self.target: str | None = None  # the item captured at start (None: a grasp at nothing)
        self._t0 = 0.0
        self._z = 0.0
        self._z_grasp = 0.0
        self._xy = np.zeros(2)
        self._lift_ref: dict[str, float] = {}
        self._held_since: dict[str, float] = {}

    def start(self, t: float, xy, z_now: float, item_xyz: Mapping[str, np.ndarray]) -> None:
        """Begin a grasp at sim time t [s] from the TCP at (xy, z_now) [m]."""
        if self.dims == 3:
            self._start3(xy, z_now, item_xyz)
        else:
            self._start2(xy, item_xyz)
        self._xy = np.array([float(xy[0]), float(xy[1])])
        self._z = z_now
        self._t0 = t
        self._lift_ref = {n: float(q[2]) for n, q in item_xyz.items()}
        self._held_since = {}
        self.status = GraspStatus(GraspPhase.DESCEND)

    def _start3(self, xy, z_now: float, item_xyz) -> None:
        """3-D: capture with the height criterion; lift back to z_now (or the pre-grasp point)."""
        p = self.p
        self.target = item_under_gripper(xy, item_xyz, capture_radius=p.capture_radius, tcp_z=z_now,
                                         items=self.items, capture_height=p.capture_height)
        if self.target is not None:
            it, cz = self.items[self.target], float(item_xyz[self.target][2])
            bottom = cz - 0.5 * it.height
            self._z_grasp = bottom + max(it.height - 0.02, 0.0125)
            self.lift_z = max(float(z_now), bottom + it.height + GRASP_APPROACH_Z)
            return
        z = p.empty_z
        for name, pos in item_xyz.items():
            if math.hypot(float(pos[0]) - xy[0], float(pos[1]) - xy[1]) <= p.hand_reach:
                top = float(pos[2]) + self.items[name].height / 2
                z = max(z, top + p.clearance + p.fingertip_depth)
        hx, hy = HAND_HALF_EXTENTS
        for sh in self.shelves:  # the hand's footprint over a shelf: never onto its top
            if (abs(float(xy[0]) - sh.centre_xy[0]) <= sh.size[0] + hx
                    and abs(float(xy[1]) - sh.centre_xy[1]) <= sh.size[1] + hy):
                z = max(z, sh.top_z + p.clearance + p.fingertip_depth)
        self._z_grasp = min(z, float(z_now))  # a miss never rises above where it began
        self.lift_z = float(z_now)

    def _start2(self, xy, item_xyz) -> None:
        p = self.p
        self.target = item_under_gripper(xy, item_xyz, capture_radius=p.capture_radius)
        if self.target is not None:
            self._z_grasp = self.items[self.target].grasp_z
        else:
            z = p.empty_z
            for name, pos in item_xyz.items():
                if math.hypot(float(pos[0]) - xy[0], float(pos[1]) - xy[1]) <= p.hand_reach:
                    top = float(pos[2]) + self.items[name].height / 2
                    z = max(z, top + p.clearance + p.fingertip_depth)
            self._z_grasp = z

    @property
    def active(self) -> bool:
        return self.status.phase is not GraspPhase.IDLE and not self.status.phase.finished

    def _centre(self, dt: float, tcp_xy, item_xyz) -> bool:
        """Move the planar target toward the captured item; True once the TCP is over its centre."""
        pos = item_xyz[self.target]
        ex, ey = float(pos[0]) - self._xy[0], float(pos[1]) - self._xy[1]
        n = math.hypot(ex, ey)
        step = self.p.centre_speed * dt
        if n <= step:
            self._xy[0], self._xy[1] = float(pos[0]), float(pos[1])
        else:
            self._xy[0] += ex * step / n
            self._xy[1] += ey * step / n
        return math.hypot(float(pos[0]) - float(tcp_xy[0]), float(pos[1]) - float(tcp_xy[1])) <= self.p.align_tol

    def step(self, t: float, dt: float, z_plane: float, tcp_xy, item_xyz, touching) -> tuple[float, float, float, float]:
        p = self.p
        ph = self.status.phase
        x, y = float(self._xy[0]), float(self._xy[1])
        closed = 0.0
        if ph is GraspPhase.DESCEND:
            floor = self._z_grasp
            if self.target is not None:
                over = self._centre(dt, tcp_xy, item_xyz)
                x, y = float(self._xy[0]), float(self._xy[1])
                if not over:  # fingertips stay above the item's top until centred
                    it = self.items[self.target]
                    top = float(item_xyz[self.target][2]) + it.height / 2
                    floor = max(floor, min(top + p.clearance + p.fingertip_depth, z_plane))
            self._z = max(self._z - p.descend_speed * dt, floor)
            if self._z <= self._z_grasp and t - self._t0 > 0.1:
                self._t0 = t
                self.status = GraspStatus(GraspPhase.CLOSE)
            return x, y, self._z, p.finger_open
        if ph is GraspPhase.CLOSE:
            if t - self._t0 >= p.close_time:
                self.status = GraspStatus(GraspPhase.LIFT)
            return x, y, self._z, closed
        if ph is GraspPhase.LIFT:
            self._z = min(self._z + p.lift_speed * dt, z_plane)
            if self._z >= z_plane:
                self._t0 = t
                self.status = GraspStatus(GraspPhase.HOLD)
            return x, y, self._z, closed
        if ph is GraspPhase.HOLD:
            for name, pos in item_xyz.items():
                ok = pos[2] - self._lift_ref[name] >= p.min_lift and touching(name)
                if ok:
                    self._held_since.setdefault(name, t)
                    if t - self._held_since[name] >= p.hold_time:
                        self.status = GraspStatus(GraspPhase.GRASPED, name, t)
                        return x, y, self._z, closed
                else:
                    self._held_since.pop(name, None)
            if t - self._t0 >= p.hold_time + 0.5:
                self.status = GraspStatus(GraspPhase.MISSED, None, t)
            return x, y, self._z, closed
        if ph is GraspPhase.GRASPED:
            return x, y, z_plane, closed
        return x, y, z_plane, p.finger_open  # IDLE or MISSED: fingers open, TCP in the plane
