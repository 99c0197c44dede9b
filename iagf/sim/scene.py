"""The desk scene: stationery items A, B, C, named layouts, and the MuJoCo model built in code.

Frames and units: the robot base (``panda_link0``) is the world origin and stands on the desk
top (z = 0); +x points away from the base over the desk, +z up; lengths [m], masses [kg].
The operator moves the TCP in the *task plane* z = ``Layout.plane_z`` above the desk.

The MuJoCo model is generated as MJCF from the example-robot-data URDF: the URDF's link tree
becomes the body tree (body names = URDF link names, fixed links kept as bodies), the
collision STLs become mesh geoms (MuJoCo reads neither ``package://`` URIs nor ``.dae``), and
the scene adds the desk, the items as free bodies, a TCP site ``tcp``, seven torque motors with
the URDF effort limits (87 / 12 N·m) and two position-controlled finger actuators.
MuJoCo's sleeping is enabled (``<flag sleep="enable"/>``): items resting on the desk sleep,
and their contacts cost nothing, until a finger touches them.

The manipulability m(q) (6-D, :mod:`iagf.robot.kinematics`) each layout gives under the
controller's posture task is documented next to the layout (:data:`DEFAULT_LAYOUT`,
:data:`SINGULAR_LAYOUT`, :data:`SHELF_LAYOUT`); the tests hold it.

3-D mode: items may stand on shelves (:class:`Shelf`, static boxes; ``Item.base_z``),
a layout says which modes it supports (``Layout.dims``) and the height range of its 3-D
workspace volume (``Layout.z_range``); an item's 3-D goal is its pre-grasp point
(:func:`goal_point`). :data:`SHELF_LAYOUT` puts B on a raised tray in line with A on the desk.
A layout without shelves adds no shelf bodies to the MJCF.
"""

from __future__ import annotations

import copy
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, fields, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from iagf.errors import IAGFError
from iagf.robot.model import collision_mesh_path, panda_urdf_path

ITEM_NAMES: tuple[str, ...] = ("A", "B", "C")


@dataclass(frozen=True)
class Item:
    """One graspable stationery item standing on the desk or on a shelf.

    shape: ``"cylinder"`` (size = (radius, half-height)) or ``"box"`` (size = half-extents
    (hx, hy, hz)) [m]; mass [kg]; xy: centre in the desk plane [m]; rgba colour; base_z: height
    [m] above the desk top of the surface the item stands on (0: the desk; else a
    :class:`Shelf`'s ``top_z``).
    """

    name: str
    label: str
    shape: str
    size: tuple[float, ...]
    mass: float
    xy: tuple[float, float]
    rgba: tuple[float, float, float, float]
    base_z: float = 0.0

    def __post_init__(self) -> None:
        if self.shape not in ("cylinder", "box"):
            raise IAGFError(f"Item.shape must be 'cylinder' or 'box', got {self.shape!r}")
        want = 2 if self.shape == "cylinder" else 3
        if len(self.size) != want or min(self.size) <= 0:
            raise IAGFError(f"Item {self.name}: a {self.shape} needs {want} positive sizes, got {self.size}")
        if not self.mass > 0:
            raise IAGFError(f"Item {self.name}: mass must be > 0 [kg], got {self.mass}")
        if not (math.isfinite(self.base_z) and 0.0 <= self.base_z <= 0.5):
            raise IAGFError(f"Item {self.name}: base_z must lie in [0, 0.5] m above the desk, got {self.base_z}")

    @property
    def height(self) -> float:
        """Height of the item standing upright [m]."""
        return 2.0 * self.size[-1]

    @property
    def top_z(self) -> float:
        """Height of the item's top above the desk top [m], standing where it was placed."""
        return self.base_z + self.height

    @property
    def grip_width(self) -> float:
        """Width between the fingers when grasped (fingers close along world y) [m]."""
        return 2.0 * (self.size[0] if self.shape == "cylinder" else self.size[1])

    @property
    def grasp_z(self) -> float:
        """TCP height for grasping [m above the desk]: 2 cm below the item's top, never lower
        than 12.5 mm (finger tips) above the surface it stands on."""
        return self.base_z + max(self.height - 0.02, 0.0125)


#: Height [m] of an item's 3-D goal point (its pre-grasp point) above the item's top. The
#: criterion: a grasp begun there lifts every item by at least the grasp's success lift
#: (``GraspParams.min_lift`` = 5 cm) plus 1 cm of margin for the item slipping in the fingers —
#: the lift returns to the goal point's height, and the shortest item (B, 25 mm, grasped
#: 12.5 mm above its bottom) rises 1.25 cm + GRASP_APPROACH_Z; the fingertip pads (9.5 mm
#: below the TCP) are then 4 cm above the item's top.
GRASP_APPROACH_Z = 0.05


def goal_point(item: Item, centre_xyz: ArrayLike | None = None) -> NDArray[np.float64]:
    """The 3-D goal of ``item`` (3,) [m]: its pre-grasp point, the point from which the grasp
    primitive takes it — the item's centre x, y and z = its top + :data:`GRASP_APPROACH_Z`.

    ``centre_xyz`` (3,) is the item's current centre [m] (e.g. ``SimArm.item_positions()``);
    None: where the layout places it. What policies, operators, metrics and the switching
    planes use as the goal position in 3-D.
    """
    if centre_xyz is None:
        return np.array([float(item.xy[0]), float(item.xy[1]), item.top_z + GRASP_APPROACH_Z])
    c = np.asarray(centre_xyz, dtype=np.float64)
    if c.shape != (3,) or not np.all(np.isfinite(c)):
        raise IAGFError(f"goal_point: centre_xyz must be a finite (3,) position [m], got {centre_xyz!r}")
    return np.array([c[0], c[1], c[2] + 0.5 * item.height + GRASP_APPROACH_Z])


@dataclass(frozen=True)
class Shelf:
    """A static box on the desk (a raised tray or shelf block) items can stand on.

    centre_xy: centre of its footprint [m]; size: half extents (x, y, z) [m]; top_z: height of
    its top face above the desk top [m] (the box spans top_z − 2·size[2] … top_z; top_z =
    2·size[2] stands it on the desk). Rendered as the world geom ``shelf_<name>``; the hand
    and the items collide with it as with the desk.
    """

    name: str
    centre_xy: tuple[float, float]
    size: tuple[float, float, float]
    top_z: float
    rgba: tuple[float, float, float, float] = (0.55, 0.42, 0.30, 1.0)

    def __post_init__(self) -> None:
        if not self.name.isidentifier():
            raise IAGFError(f"Shelf.name must be an identifier, got {self.name!r}")
        vals = (*self.centre_xy, *self.size, self.top_z)
        if len(self.centre_xy) != 2 or len(self.size) != 3 or not all(math.isfinite(v) for v in vals):
            raise IAGFError(f"Shelf {self.name}: centre_xy (2,) and size (3,) must be finite, "
                            f"got {self.centre_xy}, {self.size}")
        if min(self.size) <= 0:
            raise IAGFError(f"Shelf {self.name}: half extents must be > 0 [m], got {self.size}")
        if not 2.0 * self.size[2] - 1e-12 <= self.top_z <= 0.5:
            raise IAGFError(f"Shelf {self.name}: top_z must lie in [2·size_z, 0.5] m (on or above the desk), "
                            f"got {self.top_z}")

    def holds(self, xy: ArrayLike) -> bool:
        """Whether the point ``xy`` [m] lies on the shelf's top face (its footprint)."""
        return (abs(float(xy[0]) - self.centre_xy[0]) <= self.size[0]
                and abs(float(xy[1]) - self.centre_xy[1]) <= self.size[1])


@dataclass(frozen=True)
class SwitchLine:
    """The virtual switching line of scenarios S2/S3: points x with n·(x − p) = 0 in the plane
    (2-D), or the switching plane with the same equation in 3-D.

    ``normal`` n (unit) points from the start side toward the items; point and normal have the
    dimension (2 or 3) of the positions the line was drawn between.
    """

    point: tuple[float, ...]
    normal: tuple[float, ...]

    def signed_distance(self, x: ArrayLike) -> float:
        """n·(x − p) [m]; negative on the start side. ``x`` has the line's dimension."""
        x = np.asarray(x, dtype=np.float64)
        if x.shape != (len(self.normal),):
            raise IAGFError(f"SwitchLine.signed_distance: x must have shape ({len(self.normal)},), got {x.shape}")
        return float(np.dot(np.asarray(self.normal), x - np.asarray(self.point)))

    def crossed(self, x_prev: ArrayLike, x_now: ArrayLike) -> bool:
        """True when the TCP moved from the start side (< 0) onto or past the line (≥ 0)."""
        return self.signed_distance(x_prev) < 0.0 <= self.signed_distance(x_now)


@dataclass(frozen=True)
class Layout:
    """A named desk layout: items, start pose of the TCP, task-plane height, switching line.

    start_xy: TCP start position in the plane [m]; plane_z: TCP height while the operator
    steers [m] (in 3-D: the start height); workspace: (x_min, x_max, y_min, y_max) [m], the box over the desk the TCP is
    kept in (commands that would leave it slide along its edge); reach: the largest horizontal
    distance [m] of the TCP from the base's z axis it is kept within as well — the arm straightens
    beyond it (at the task plane under the posture task m(q) falls from ≈ 0.077 at 0.77 m to
    ≈ 0.037 at 0.80 m and 0 at 0.81 m, along every heading); 0.78 m keeps the stretched singular
    pose out of reach of every method while the box's corners lie farther out; jitter: half-width [m] of the uniform perturbation ``jittered`` applies to
    every item and to the start position ("varied initial conditions").

    3-D mode: shelves: static boxes items may stand on (an item with base_z > 0
    stands on the shelf whose top is at that height and whose footprint holds its centre);
    dims: the modes the layout supports (2: the paper's planar protocol, 3: the 3-D field
    mode); z_range: (z_min, z_max) [m] of the 3-D workspace volume the TCP is kept in (it
    holds the start height and every item's goal point).
    """

    name: str
    items: tuple[Item, ...]
    start_xy: tuple[float, float]
    plane_z: float
    switch_fraction: float = 0.4
    jitter: float = 0.015
    workspace: tuple[float, float, float, float] = (0.22, 0.82, -0.45, 0.45)
    reach: float = 0.78
    shelves: tuple[Shelf, ...] = ()
    dims: tuple[int, ...] = (2, 3)
    z_range: tuple[float, float] = (0.05, 0.45)

    def __post_init__(self) -> None:
        names = tuple(i.name for i in self.items)
        if names != ITEM_NAMES:
            raise IAGFError(f"Layout {self.name!r} must hold items {ITEM_NAMES} in order, got {names}")
        if not 0.0 < self.switch_fraction < 1.0:
            raise IAGFError(f"Layout.switch_fraction must lie in (0, 1), got {self.switch_fraction}")
        if not 0.05 <= self.plane_z <= 0.5:
            raise IAGFError(f"Layout.plane_z must lie in [0.05, 0.5] m, got {self.plane_z}")
        x_lo, x_hi, y_lo, y_hi = self.workspace
        if not (0.15 <= x_lo < x_hi <= 0.85 and -0.85 <= y_lo < y_hi <= 0.85):
            raise IAGFError(
                f"Layout.workspace (x_min, x_max, y_min, y_max) must be a box inside the reach, "
                f"got {self.workspace}"
            )
        if not 0.3 <= self.reach <= 0.85:
            raise IAGFError(f"Layout.reach must lie in [0.3, 0.85] m, got {self.reach}")
        for it in self.items:
            if not (x_lo <= it.xy[0] <= x_hi and y_lo <= it.xy[1] <= y_hi):
                raise IAGFError(f"Layout {self.name!r}: item {it.name} at {it.xy} lies outside the workspace")
        try:  # stored as tuples (the compiled-model cache hashes the layout's fields)
            object.__setattr__(self, "dims", tuple(self.dims))
            object.__setattr__(self, "z_range", tuple(float(v) for v in self.z_range))
            object.__setattr__(self, "shelves", tuple(self.shelves))
        except (TypeError, ValueError) as exc:
            raise IAGFError(f"Layout {self.name!r}: dims, z_range and shelves must be sequences, got "
                            f"{self.dims!r}, {self.z_range!r}, {self.shelves!r}") from exc
        if len(self.z_range) != 2:
            raise IAGFError(f"Layout {self.name!r}: z_range must be (z_min, z_max) [m], got {self.z_range}")
        if not all(isinstance(sh, Shelf) for sh in self.shelves):
            raise IAGFError(f"Layout {self.name!r}: shelves must be Shelf objects, got {self.shelves!r}")
        dims = self.dims
        if not dims or len(set(dims)) != len(dims) or not set(dims) <= {2, 3}:
            raise IAGFError(f"Layout {self.name!r}: dims must be distinct values of (2, 3), got {self.dims}")
        z_lo, z_hi = (float(v) for v in self.z_range)
        if not (0.0 < z_lo < z_hi <= 0.6):
            raise IAGFError(f"Layout {self.name!r}: z_range (z_min, z_max) must satisfy 0 < z_min < z_max <= 0.6 m, "
                            f"got {self.z_range}")
        names = [sh.name for sh in self.shelves]
        if len(set(names)) != len(names):
            raise IAGFError(f"Layout {self.name!r}: shelf names must be distinct, got {names}")
        for it in self.items:
            if it.base_z > 0.0 and not any(abs(sh.top_z - it.base_z) <= 1e-9 and sh.holds(it.xy)
                                           for sh in self.shelves):
                raise IAGFError(f"Layout {self.name!r}: item {it.name} at {it.xy} with base_z={it.base_z} m "
                                f"stands on no shelf (none has its top there under the item)")
        if 3 in dims:
            if not z_lo <= self.plane_z <= z_hi:
                raise IAGFError(f"Layout {self.name!r}: plane_z={self.plane_z} m (the 3-D start height) lies "
                                f"outside z_range {self.z_range}")
            for it in self.items:
                gz = it.top_z + GRASP_APPROACH_Z
                if not z_lo <= gz <= z_hi:
                    raise IAGFError(f"Layout {self.name!r}: item {it.name}'s goal point z={gz:.3f} m lies "
                                    f"outside z_range {self.z_range}")

    def item(self, name: str) -> Item:
        for it in self.items:
            if it.name == name:
                return it
        raise IAGFError(f"no item {name!r}; valid: {ITEM_NAMES}")

    @property
    def start(self) -> NDArray[np.float64]:
        """TCP start position (3,) [m]."""
        return np.array([self.start_xy[0], self.start_xy[1], self.plane_z])

    @property
    def workspace_volume(self) -> tuple[float, float, float, float, float, float]:
        """(x_min, x_max, y_min, y_max, z_min, z_max) [m]: the workspace box × z_range (3-D)."""
        return (*(float(v) for v in self.workspace), float(self.z_range[0]), float(self.z_range[1]))

    def goal_point(self, name: str, centre_xyz: ArrayLike | None = None) -> NDArray[np.float64]:
        """The 3-D goal (pre-grasp point, (3,) [m]) of the item ``name``: where the layout places
        it, or with its centre at ``centre_xyz`` (3,) [m] (module function :func:`goal_point`)."""
        return goal_point(self.item(name), centre_xyz)

    def switch_line(self, toward: ArrayLike, *, origin: ArrayLike | None = None,
                    dims: int | None = None) -> SwitchLine:
        """The virtual switching line on the way from ``origin`` (default: the start) to ``toward``.

        Perpendicular to origin → toward, at ``switch_fraction`` of the way; its normal points
        toward the goal. The paper's line lies across the path to the first goal (S2, S3); for
        S3's second prompt the trial draws the same line on the way from where the first prompt
        was heard to the second goal. Positions are plane points (2,) [m]; items may be named.

        In 3-D (``dims=3``, or 3-D positions given) the same construction in space gives the
        switching *plane*: origin and toward are (3,) points (default origin: :attr:`start`; a
        named item: its :meth:`goal_point`). ``dims`` None: the dimension of the positions
        given (2 when there are none).
        """
        given = [np.asarray(v, dtype=np.float64) for v in (toward, origin)
                 if v is not None and not isinstance(v, str)]
        if dims is None:
            dims = given[0].size if given else 2
        if dims not in (2, 3):
            raise IAGFError(f"switch_line: dims must be 2 or 3, got {dims!r}")
        for v in given:
            if v.shape != (dims,):
                raise IAGFError(f"switch_line: positions must have shape ({dims},), got {v.shape}")
        if dims == 2:
            s = np.asarray(self.start_xy if origin is None else origin, dtype=np.float64)
            g = np.asarray(self.item(toward).xy if isinstance(toward, str) else toward, dtype=np.float64)
        else:
            s = self.start if origin is None else np.asarray(origin, dtype=np.float64)
            g = self.goal_point(toward) if isinstance(toward, str) else np.asarray(toward, dtype=np.float64)
        d = g - s
        n = float(np.linalg.norm(d))
        if n < 1e-6:
            raise IAGFError(f"switch_line: origin {s.tolist()} and goal {g.tolist()} coincide")
        p = s + self.switch_fraction * d
        return SwitchLine(point=tuple(float(v) for v in p), normal=tuple(float(v / n) for v in d))

    def jittered(self, seed: int) -> "Layout":
        """This layout with items and start moved by U(−jitter, jitter) per axis (seeded)."""
        rng = np.random.default_rng(seed)
        j = self.jitter
        items = tuple(
            replace(it, xy=tuple(float(v) for v in np.asarray(it.xy) + rng.uniform(-j, j, 2)))
            for it in self.items
        )
        start = tuple(float(v) for v in np.asarray(self.start_xy) + rng.uniform(-j, j, 2))
        return replace(self, name=f"{self.name}~{seed}", items=items, start_xy=start)


def _items(a_xy, b_xy, c_xy) -> tuple[Item, ...]:
    return (
        # A UHU-type 21 g glue stick standing on its cap: Ø 24 mm, 95 mm tall.
        Item("A", "glue stick", "cylinder", (0.012, 0.0475), 0.030, a_xy, (0.95, 0.80, 0.10, 1)),
        # A pencil sharpener with shavings box: 50 × 30 × 25 mm, 25 g.
        Item("B", "sharpener box", "box", (0.025, 0.015, 0.0125), 0.025, b_xy, (0.15, 0.45, 0.85, 1)),
        # A whiteboard marker standing on its cap: Ø 18 mm, 120 mm tall, 18 g.
        Item("C", "marker", "cylinder", (0.009, 0.06), 0.018, c_xy, (0.85, 0.15, 0.15, 1)),
    )


#: The default layout: the TCP starts in the well-conditioned middle of the desk; A (left) and
#: B (far) are comfortable; C stands near the base column on the right, so the straight route
#: start → C folds the arm and m(q) falls below m_th (``tests/test_sim_arm.py``).
DEFAULT_LAYOUT = Layout(
    name="default",
    items=_items((0.60, 0.25), (0.70, -0.05), (0.34, -0.22)),
    start_xy=(0.56, 0.0),
    plane_z=0.20,
)

#: Free play where SinGF can be felt (workspace as the default's). C stands by the base column
#: at (0.33, −0.06): m ≈ 0.029 with the TCP over it (SinGF-D, m_crit < m ≤ m_th), and 2–5 cm
#: further toward the base m ≤ m_crit = 0.025 (SinGF-S; the elbow's joint limit stops the TCP
#: at x ≈ 0.27–0.29 m with m ≈ 0.022–0.024). On the way there m falls below m_th = 0.05 at
#: x ≈ 0.47 m. B stands near the edge of reach at (0.76, −0.06) (m ≈ 0.08 over it); 4 cm
#: beyond, the stretching arm drops to m ≈ 0.002 within 3 mm. Values measured with the
#: controller's posture task at plane_z = 0.2 m (``tests/test_sim_singular.py``). The learned
#: policies were trained on the default and mirrored layouts: here they are outside their data.
SINGULAR_LAYOUT = Layout(
    name="singular",
    items=_items((0.62, 0.22), (0.76, -0.06), (0.33, -0.06)),
    start_xy=(0.52, 0.0),
    plane_z=0.20,
)

def _on_shelf(items: tuple[Item, ...], name: str, shelf: Shelf) -> tuple[Item, ...]:
    """``items`` with the item ``name`` standing on ``shelf`` (base_z = its top)."""
    return tuple(replace(it, base_z=shelf.top_z) if it.name == name else it for it in items)


#: The tray of :data:`SHELF_LAYOUT`: a block standing on the desk, its top 0.27 m above it.
#: Footprint ±45 mm × ±50 mm around B, so B (50 × 30 mm) stays on it under the ±15 mm jitter;
#: its near edge (x = 0.675 m) lies 28 mm beyond the Panda hand (±32 mm along x around the TCP)
#: grasping A at its most jittered, so the tray never blocks the approach to A from above.
SHELF_TRAY = Shelf("tray", centre_xy=(0.72, 0.0), size=(0.045, 0.05, 0.135), top_z=0.27)

#: The 3-D layout (dims (3,)): A (glue stick) on the desk at (0.60, 0.02), B
#: (sharpener box) on :data:`SHELF_TRAY` at (0.72, 0.0), 27 cm above the desk, and C (marker)
#: near the base column at (0.34, −0.22) as in the default layout. From the start (0.47, 0.0),
#: 0.27 m above the desk, the horizontal headings to A and B differ by 8.7° (A 8.7°, B 0°):
#: only the vertical component separates them — A's goal point lies 43° below the horizontal,
#: B's 17° above. The straight line start → B passes the tray's near edge with the fingertips
#: ~5 cm above its top. Goal points (pre-grasp, :func:`goal_point`): A (0.60, 0.02, 0.145),
#: B (0.72, 0.0, 0.345), C (0.34, −0.22, 0.17) m. m(q) with the controller's posture
#: task, TCP driven there by ``SimArm.tick`` (seeds None, 1, 2, 11–13; tests/test_sim_3d.py
#: grasps each item from its goal point): start 0.061–0.065, A 0.075–0.082, B 0.080–0.089 (the
#: straight routes to A and B stay ≥ 0.061), C 0.028–0.031 (m_crit < m < m_th: SinGF-D, as the
#: default layout's C).
SHELF_LAYOUT = Layout(
    name="shelf",
    items=_on_shelf(_items((0.60, 0.02), (0.72, 0.0), (0.34, -0.22)), "B", SHELF_TRAY),
    start_xy=(0.47, 0.0),
    plane_z=0.27,
    shelves=(SHELF_TRAY,),
    dims=(3,),
)

#: All layouts by name.
LAYOUTS: dict[str, Layout] = {
    "default": DEFAULT_LAYOUT,
    # Mirror image: C near the base on the left.
    "mirrored": Layout(
        name="mirrored",
        items=_items((0.60, -0.25), (0.70, 0.05), (0.34, 0.22)),
        start_xy=(0.56, 0.0),
        plane_z=0.20,
    ),
    "singular": SINGULAR_LAYOUT,
    "shelf": SHELF_LAYOUT,
}


def get_layout(name: str) -> Layout:
    """The layout called ``name``; :class:`IAGFError` lists the valid names otherwise."""
    try:
        return LAYOUTS[name]
    except KeyError:
        raise IAGFError(f"unknown layout {name!r}; valid: {sorted(LAYOUTS)}") from None


# ---------------------------------------------------------------------------------- MJCF


def _rpy_to_quat(rpy: list[float]) -> list[float]:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = (math.cos(r / 2), math.sin(r / 2), math.cos(p / 2), math.sin(p / 2),
                              math.cos(y / 2), math.sin(y / 2))
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]


def _fmt(v) -> str:
    return " ".join(f"{float(x):.10g}" for x in v)


def _origin(el) -> tuple[list[float], list[float]]:
    o = el.find("origin") if el is not None else None
    if o is None:
        return [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]
    xyz = [float(v) for v in o.get("xyz", "0 0 0").split()]
    rpy = [float(v) for v in o.get("rpy", "0 0 0").split()]
    return xyz, _rpy_to_quat(rpy)


#: Joint armature [kg·m²] (reflected rotor inertia; the Panda's is of this order) — it also
#: keeps the 1 ms explicit integration of the light wrist stable.
ARM_ARMATURE = 0.1
#: Gripper: finger position servo [N/m], its damping [N·s/m] and force limit [N] per finger.
#: The Franka Hand's geometry comes from the URDF of example-robot-data unchanged: stroke 80 mm
#: (finger joints 0–0.04 m each, libfranka's ``max_width`` ≈ 0.08 m) and per finger a rubber
#: fingertip pad of 17.5 × 15.2 × 18.5 mm (width across the closing direction × thickness ×
#: height), its gripping face flush with the finger's joint frame, its centre at the TCP
#: (0.1034 m below the hand flange). mujoco_menagerie's ``franka_emika_panda/hand.xml`` models
#: the same pad as 17 × 8 × 17 mm. The force limit is libfranka/frankx's default grasp force
#: (20 N), inside the Hand's 70 N continuous rating.
FINGER_KP, FINGER_KV, FINGER_FORCE = 1000.0, 30.0, 20.0


def _robot_mjcf(urdf: ET.Element) -> tuple[str, str]:
    """(assets, body tree) MJCF strings from the URDF link/joint tree."""
    links = {l.get("name"): l for l in urdf.findall("link")}
    children: dict[str, list[ET.Element]] = {}
    for j in urdf.findall("joint"):
        children.setdefault(j.find("parent").get("link"), []).append(j)
    meshes = []

    def link_xml(name: str, indent: str) -> str:
        link = links[name]
        out = []
        inert = link.find("inertial")
        if inert is not None:
            mass = float(inert.find("mass").get("value"))
            if mass > 0:
                pos, _ = _origin(inert)
                I = inert.find("inertia")
                full = [float(I.get(k)) for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")]
                out.append(f'{indent}<inertial pos="{_fmt(pos)}" mass="{mass:.10g}" fullinertia="{_fmt(full)}"/>')
        finger = name.endswith("finger")
        for c in link.findall("collision"):
            pos, quat = _origin(c)
            g = c.find("geometry")
            if g.find("mesh") is not None:
                mesh = g.find("mesh").get("filename").rsplit("/", 1)[-1].removesuffix(".stl")
                meshes.append(mesh)
                cls = "hand" if name == "panda_hand" else "link"
                out.append(f'{indent}<geom class="{cls}" type="mesh" mesh="{mesh}" pos="{_fmt(pos)}" quat="{_fmt(quat)}"/>')
            elif g.find("box") is not None:
                half = [float(v) / 2 for v in g.find("box").get("size").split()]
                cls = "pad" if finger else "link"
                out.append(f'{indent}<geom class="{cls}" type="box" size="{_fmt(half)}" pos="{_fmt(pos)}" quat="{_fmt(quat)}"/>')
        if name == "panda_hand_tcp":
            out.append(f'{indent}<site name="tcp" size="0.005" rgba="1 0 0 1"/>')
        for j in children.get(name, []):
            child = j.find("child").get("link")
            pos, quat = _origin(j)
            out.append(f'{indent}<body name="{child}" pos="{_fmt(pos)}" quat="{_fmt(quat)}">')
            jtype = j.get("type")
            if jtype in ("revolute", "prismatic"):
                lim = j.find("limit")
                axis = j.find("axis").get("xyz")
                cls = "arm" if jtype == "revolute" else "finger"
                rng = f'{float(lim.get("lower")):.10g} {float(lim.get("upper")):.10g}'
                out.append(f'{indent}  <joint name="{j.get("name")}" class="{cls}" type="{"hinge" if jtype == "revolute" else "slide"}" axis="{axis}" range="{rng}"/>')
            out.append(link_xml(child, indent + "  "))
            out.append(f"{indent}</body>")
        return "\n".join(x for x in out if x)

    body = f'<body name="panda_link0">\n{link_xml("panda_link0", "  ")}\n</body>'
    assets = "\n".join(f'<mesh name="{m}" file="{collision_mesh_path(m)}"/>' for m in dict.fromkeys(meshes))
    return assets, body


def _item_mjcf(item: Item) -> str:
    x, y = item.xy
    z = item.base_z + item.height / 2
    size = _fmt(item.size)
    return (
        f'<body name="item_{item.name}" pos="{x:.10g} {y:.10g} {z:.10g}">'
        f'<freejoint name="item_{item.name}_free"/>'
        f'<geom name="item_{item.name}_geom" class="item" type="{item.shape}" size="{size}" mass="{item.mass:.10g}" rgba="{_fmt(item.rgba)}"/>'
        "</body>"
    )


def _shelf_mjcf(shelf: Shelf) -> str:
    x, y = shelf.centre_xy
    z = shelf.top_z - shelf.size[2]
    return (f'<geom name="shelf_{shelf.name}" type="box" size="{_fmt(shelf.size)}" pos="{x:.10g} {y:.10g} {z:.10g}" '
            f'contype="1" conaffinity="3" rgba="{_fmt(shelf.rgba)}"/>')


def build_mjcf(layout: Layout) -> str:
    """The MJCF text of the whole scene for ``layout`` (see the module docstring).

    Shelves are world geoms after the desk; a layout without shelves has none, and its text is
    fixed byte for byte (tests/test_sim_3d.py holds its digest).
    """
    urdf = ET.parse(panda_urdf_path()).getroot()
    assets, robot = _robot_mjcf(urdf)
    motors = []
    for j in urdf.findall("joint"):
        if j.get("type") == "revolute":
            eff = float(j.find("limit").get("effort"))
            motors.append(f'<motor name="{j.get("name")}" joint="{j.get("name")}" ctrlrange="{-eff:.10g} {eff:.10g}"/>')
    fingers = "\n".join(
        f'<position name="{n}" joint="{n}" kp="{FINGER_KP}" kv="{FINGER_KV}" ctrlrange="0 0.04" forcerange="{-FINGER_FORCE} {FINGER_FORCE}"/>'
        for n in ("panda_finger_joint1", "panda_finger_joint2")
    )
    items = "\n".join(_item_mjcf(it) for it in layout.items)
    shelves = "".join(f"\n    {_shelf_mjcf(sh)}" for sh in layout.shelves)
    return f"""<mujoco model="iagf_desk_{layout.name.split('~')[0]}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast"><flag sleep="enable"/></option>
  <size memory="4M"/>
  <default>
    <joint damping="0.003"/>
    <default class="arm"><joint armature="{ARM_ARMATURE}" damping="0.1"/></default>
    <default class="finger"><joint armature="0.01" damping="0.3"/></default>
    <default class="link"><geom contype="0" conaffinity="0" group="2" rgba="0.9 0.9 0.9 1"/></default>
    <default class="hand"><geom contype="2" conaffinity="1" group="3" rgba="0.9 0.9 0.9 1"/></default>
    <default class="pad"><geom contype="2" conaffinity="1" group="3" condim="4" friction="1.5 0.01 0.001" rgba="0.2 0.2 0.2 1"/></default>
    <default class="item"><geom contype="1" conaffinity="3" condim="4" friction="1.0 0.01 0.001"/></default>
  </default>
  <asset>
{assets}
  </asset>
  <worldbody>
    <light pos="0.4 0 1.5" dir="0 0 -1"/>
    <geom name="desk" type="plane" size="0.55 0.7 0.01" pos="0.45 0 0" contype="1" conaffinity="3" rgba="0.72 0.58 0.42 1"/>{shelves}
{robot}
{items}
  </worldbody>
  <actuator>
{chr(10).join(motors)}
{fingers}
  </actuator>
</mujoco>"""


def compile_model(layout: Layout = DEFAULT_LAYOUT):
    """``build_mjcf(layout)`` compiled by MuJoCo (a fresh compile every call; :func:`build_model`
    copies a cached one)."""
    import mujoco

    return mujoco.MjModel.from_xml_string(build_mjcf(layout))


_COMPILED: dict[tuple, object] = {}  # shape key -> a compiled model (items anywhere)


def _shape_key(layout: Layout) -> tuple:
    """Everything of ``layout`` the compiled model depends on, except where the items stand."""
    items = tuple(tuple((f.name, getattr(it, f.name)) for f in fields(it) if f.name != "xy")
                  for it in layout.items)
    rest = tuple((f.name, getattr(layout, f.name)) for f in fields(layout)
                 if f.name not in ("name", "items", "start_xy"))
    return layout.name.split("~")[0], items, rest


def build_model(layout: Layout = DEFAULT_LAYOUT):
    """The compiled ``mujoco.MjModel`` of the scene (1 ms step; see the module docstring).

    Equal to :func:`compile_model` field by field (tested; only ``stat.center`` / ``extent``,
    which frame MuJoCo's own viewer, keep the first compile's values): a layout's model is
    compiled once, then each call copies it and places the items — their body positions and
    their free joints' initial ``qpos0``, rounded as the MJCF text rounds them. Trials of one
    layout differ only there (``Layout.jittered``).
    """
    import mujoco

    key = _shape_key(layout)
    base = _COMPILED.get(key)
    if base is None:
        base = _COMPILED.setdefault(key, compile_model(layout))
    model = copy.copy(base)
    for it in layout.items:
        x, y = (float(f"{v:.10g}") for v in it.xy)
        b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"item_{it.name}")
        j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"item_{it.name}_free")
        model.body_pos[b, :2] = (x, y)
        adr = model.jnt_qposadr[j]
        model.qpos0[adr:adr + 2] = (x, y)
        model.qpos_spring[adr:adr + 2] = (x, y)
    mujoco.mj_setConst(model, mujoco.MjData(model))  # what depends on them (light_poscom0, …)
    return model
