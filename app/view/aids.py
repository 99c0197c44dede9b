"""View aids of every tab: where the gripper is over the desk (paper, Sec. "User Study": the
participant aligns the gripper over the item before grasping).

* Drop line from the TCP straight down to the desk and the TCP's footprint on the desk: a ring
  of the grasp's capture radius (:data:`iagf.sim.grasp.CAPTURE_RADIUS`) with a cross whose
  y-arm ends where the open fingers (±40 mm) come down.
* The item a grasp would take (:func:`iagf.sim.grasp.item_under_gripper`, the criterion the
  grasp primitive itself uses) is ringed in green and the footprint turns green.
* 3-D field mode (a snapshot whose x has three components): the footprint lies on what is under
  the TCP (the desk or a shelf's top), the drop line ends there, and an item counts as taken by
  a grasp only from its capture band of heights (:func:`iagf.sim.grasp.item_under_gripper` with
  the TCP height); over an item but out of its band, the status says which way to go.
* Camera presets: the operator's view from behind the base (the default), top-down, side.
* A top-down inset in the GUI: a server-drawn image of the desk around the TCP, 16 cm across,
  +x (away from the base) up and +y to the left, as the operator sees the desk from behind
  the base. viser 1.1.1 has one camera per client, so the inset is drawn with numpy and sent
  with ``gui.add_image`` — at most :data:`INSET_EVERY`-th publish and only when it changed.

Everything here is computed from the bodies' current MuJoCo poses and the TCP: it is the same
for every method (study mode stays blind).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.view.pose import set_pose
from iagf.sim.grasp import CAPTURE_RADIUS, item_under_gripper

#: Colours (RGB 0-255) of the footprint and of the "graspable" highlight.
COLOR_FOOTPRINT = (30, 30, 30)
COLOR_GRASPABLE = (22, 200, 60)
#: Half span [m] of the open fingers along the closing axis (world y; Franka Hand 2 × 40 mm).
FINGER_HALF_SPAN = 0.04
#: Height [m] above the desk at which the footprint is drawn (above the desk, below items).
DESK_Z = 0.002
#: Top-down inset: side [m] of the desk square shown around the TCP, and its size [px].
INSET_SPAN_M = 0.16
INSET_PX = 176
#: GUI order of the "View" folder: right under the panel's first line, above its other folders.
VIEW_ORDER = 0.5
#: Redraw the inset at most every n-th update (10 Hz at the 40 Hz publish rate).
INSET_EVERY = 4


@dataclass(frozen=True)
class ItemSize:
    """What :func:`iagf.sim.grasp.capture_band` reads of an item: its height [m] (from the
    model's geom, so the aids need no layout)."""

    height: float


@dataclass(frozen=True)
class CameraPreset:
    """A camera pose [m] (world frame, +z up)."""

    position: tuple[float, float, float]
    look_at: tuple[float, float, float]


#: Camera presets by label; the first is the default view.
CAMERA_PRESETS: dict[str, CameraPreset] = {
    # Behind the base and to its left: the arm does not hide the gripper's footprint, and the
    # desk around it (the field overlay, :mod:`app.view.overlay`) fills the middle of the view.
    "Operator (behind the base)": CameraPreset((-0.30, 0.42, 1.08), (0.52, -0.02, 0.0)),
    # 1 cm behind the vertical keeps viser's +z-up orbit camera defined; +x points up on screen.
    "Top-down": CameraPreset((0.49, 0.0, 1.45), (0.5, 0.0, 0.0)),
    "Side": CameraPreset((0.5, -1.25, 0.35), (0.5, 0.0, 0.08)),
}


def apply_camera(client: Any, label: str) -> None:
    """Move ``client``'s camera to the preset ``label``; ValueError lists the valid labels."""
    preset = CAMERA_PRESETS.get(label)
    if preset is None:
        raise ValueError(f"unknown camera preset {label!r}; valid: {list(CAMERA_PRESETS)}")
    client.camera.up_direction = (0.0, 0.0, 1.0)
    client.camera.position = preset.position
    client.camera.look_at = preset.look_at


def _ring(radius: float, n: int = 48) -> NDArray[np.float64]:
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    p = np.column_stack([radius * np.cos(a), radius * np.sin(a), np.zeros(n)])
    return np.stack([p, np.roll(p, -1, axis=0)], axis=1)


def _footprint_segments() -> NDArray[np.float64]:
    """Capture ring, cross and finger ticks in the footprint's frame (z = 0), (k, 2, 3)."""
    r, f, t = CAPTURE_RADIUS, FINGER_HALF_SPAN, 0.009
    cross = np.array([
        [[-r, 0, 0], [r, 0, 0]], [[0, -f, 0], [0, f, 0]],
        [[-t, f, 0], [t, f, 0]], [[-t, -f, 0], [t, -f, 0]],  # where the fingertips land
    ], dtype=float)
    return np.concatenate([_ring(r), cross])


def _item_height(model: Any, geom: int) -> float:
    """Height [m] of an item geom (box, cylinder, capsule, sphere)."""
    import mujoco

    s, t = model.geom_size[geom], model.geom_type[geom]
    if t == mujoco.mjtGeom.mjGEOM_BOX:
        return float(2 * s[2])
    if t == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return float(2 * s[1])
    if t == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return float(2 * (s[1] + s[0]))
    return float(2 * s[0])


def _item_radius(model: Any, geom: int) -> float:
    """Planar radius [m] of an item geom (a box's half diagonal)."""
    import mujoco

    s = model.geom_size[geom]
    if model.geom_type[geom] == mujoco.mjtGeom.mjGEOM_BOX:
        return float(math.hypot(s[0], s[1]))
    return float(s[0])


class GripperAids:
    """The scene nodes and GUI of the view aids of one client (built once, then updated)."""

    def __init__(self, client: Any, *, model: Any, body_names: tuple[str, ...]) -> None:
        self.client = client
        self.set_model(model, body_names=body_names)
        self.graspable: str | None = None
        self._over: str | None = None  # 3-D: the item under the TCP, at any height
        self._floor_z = DESK_Z
        self._updates = 0
        self._drop_z: float | None = None
        self._grid = None

    def set_model(self, model: Any, *, body_names: tuple[str, ...]) -> None:
        """The items' shapes from ``model`` (at build, and when a layout switch brought
        another model); ``body_names`` the snapshots' bodies."""
        import mujoco

        self.items = [n for n in body_names if n.startswith("item_")]
        self._item_index = [body_names.index(n) for n in self.items]
        self._finger_index = [body_names.index(n) for n in ("panda_leftfinger", "panda_rightfinger")
                              if n in body_names]
        self._geom: dict[str, int] = {}
        for n in self.items:
            b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n)
            self._geom[n] = next(g for g in range(model.ngeom) if model.geom_bodyid[g] == b)
        self.model = model
        self._sizes = {n[5:]: ItemSize(_item_height(model, self._geom[n])) for n in self.items}
        # the world's boxes (shelves) as (x_lo, x_hi, y_lo, y_hi, top) [m], axis-aligned
        self._tops = []
        for g in range(model.ngeom):
            if model.geom_bodyid[g] == 0 and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
                (cx, cy, cz), (sx, sy, sz) = model.geom_pos[g], model.geom_size[g][:3]
                self._tops.append((cx - sx, cx + sx, cy - sy, cy + sy, float(cz + sz)))
        self._inset_key: tuple | None = None  # redraw the inset

    # ------------------------------------------------------------------ build
    def build(self, snap: Any) -> None:
        sc = self.client.scene
        x, y, z = float(snap.x[0]), float(snap.x[1]), float(snap.z)
        self.footprint = sc.add_frame("/aids/footprint", show_axes=False, position=(x, y, DESK_Z))
        self.footprint_lines = sc.add_line_segments(
            "/aids/footprint/marks", _footprint_segments(), COLOR_FOOTPRINT, thickness=0.0025)
        self.drop_line = sc.add_line_segments(
            "/aids/footprint/drop", np.array([[[0.0, 0.0, 0.0], [0.0, 0.0, z - DESK_Z]]]),
            COLOR_FOOTPRINT, thickness=0.0015)
        self._drop_z = z
        self.highlight = sc.add_line_segments(
            "/aids/graspable", _ring(1.0), COLOR_GRASPABLE, thickness=0.005,
            position=(x, y, DESK_Z), visible=False)
        gui = self.client.gui
        with gui.add_folder("View", order=VIEW_ORDER):
            self.camera = gui.add_dropdown("Camera", tuple(CAMERA_PRESETS),
                                           initial_value=next(iter(CAMERA_PRESETS)),
                                           hint="Operator's view, top-down or side.")
            self.inset = gui.add_image(self._draw_inset(snap), label="Top-down around the gripper",
                                       format="png")
            self.status = gui.add_markdown(self._status_text())

        @self.camera.on_update
        def _(_: Any) -> None:
            if self.camera.value in CAMERA_PRESETS:
                apply_camera(self.client, self.camera.value)

        self.update(snap)

    # ------------------------------------------------------------------ update
    def item_xyz(self, snap: Any) -> dict[str, NDArray[np.float64]]:
        """Item name ("A", …) → current centre (3,) [m] from the snapshot's body poses."""
        return {n[5:]: snap.body_pos[i] for n, i in zip(self.items, self._item_index)}

    def update(self, snap: Any) -> None:
        x, y, z = float(snap.x[0]), float(snap.x[1]), float(snap.z)
        dims3 = len(snap.x) == 3
        floor = self._floor(x, y) if dims3 else DESK_Z
        set_pose(self.footprint, [x, y, floor], None)
        if (self._drop_z is None or abs(z - self._drop_z) > 0.002  # z changes only while grasping
                or floor != self._floor_z):  # (and in 3-D)
            self._drop_z = z
            self._floor_z = floor
            self.drop_line.points = np.array([[[0.0, 0.0, 0.0], [0.0, 0.0, max(z - floor, 1e-3)]]])
        items = self.item_xyz(snap)
        if dims3:
            near = item_under_gripper((x, y), items, tcp_z=z, items=self._sizes)
            over = near or item_under_gripper((x, y), items)
            if over != self._over:
                self._over = over
                if near == self.graspable:
                    self.status.content = self._status_text(z, items)
        else:
            near = item_under_gripper((x, y), items)
        if near is not None:
            p = items[near]
            hz = (float(p[2]) - 0.5 * self._sizes[near].height + DESK_Z) if dims3 else DESK_Z
            set_pose(self.highlight, [float(p[0]), float(p[1]), hz], None)
        if near != self.graspable:
            if near is not None:
                r = _item_radius(self.model, self._geom[f"item_{near}"]) + 0.008
                self.highlight.points = _ring(r)  # viser's line segments have no scale
            self.highlight.visible = near is not None
            self.footprint_lines.colors = np.array(COLOR_GRASPABLE if near else COLOR_FOOTPRINT, dtype=np.uint8)
            self.graspable = near
            self.status.content = self._status_text(z, items) if dims3 else self._status_text()
        self._updates += 1
        if self._updates % INSET_EVERY == 0:
            key = (round(x, 3), round(y, 3), near,
                   tuple(round(float(v), 3) for p in items.values() for v in p[:2]))
            if key != self._inset_key:
                self._inset_key = key
                self.inset.image = self._draw_inset(snap)

    def _status_text(self, z: float | None = None, items: dict | None = None) -> str:
        if self.graspable:
            return f"<span style='color:#16a34a'>■</span> a grasp now takes **{self.graspable}**"
        over = self._over if z is not None else None
        if over is not None and items is not None:
            from iagf.sim.grasp import capture_band

            lo, hi = capture_band(self._sizes[over], float(items[over][2]))
            way = "lower" if z > hi else "raise"
            return (f"<span style='color:#b45309'>■</span> over **{over}**: {way} the gripper "
                    f"to grasp it ({lo:.2f}–{hi:.2f} m)")
        return "<span style='color:#888'>■</span> no item within reach of a grasp"

    def _floor(self, x: float, y: float) -> float:
        """Height [m] at which the footprint is drawn under (x, y): the top of the highest
        world box (a shelf) whose footprint holds it, else the desk (+ :data:`DESK_Z`)."""
        top = 0.0
        for x0, x1, y0, y1, t in self._tops:
            if x0 <= x <= x1 and y0 <= y <= y1 and t > top:
                top = t
        return top + DESK_Z

    # ------------------------------------------------------------------ inset
    def _draw_inset(self, snap: Any) -> NDArray[np.uint8]:
        """The top-down inset (INSET_PX², RGB): desk, items, fingers' landing, capture ring.

        Each item and finger pad is evaluated only on the rows and columns its bounding circle
        covers (none when it is out of the inset), and the ring and cross — fixed in the TCP's
        frame — from a mask made once: the same pixels as testing every pixel for every shape,
        at a fraction of the server's CPU (the inset is redrawn up to 10 times a second per tab).
        """
        n = INSET_PX
        px = INSET_SPAN_M / n
        if self._grid is None:
            s = (np.arange(n) + 0.5) / n * INSET_SPAN_M - INSET_SPAN_M / 2
            # offsets [m] of each pixel from the TCP: rows +x up (row 0 = far side), columns +y left
            self._grid = (np.broadcast_to(-s[:, None], (n, n)), np.broadcast_to(-s[None, :], (n, n)))
            self._axis = -s  # the offset of each row (along x) and each column (along y) [m]
            gx, gy = self._grid
            d = np.sqrt(gx * gx + gy * gy)
            self._marks = ((np.abs(d - CAPTURE_RADIUS) <= px * 0.7)
                           | ((np.abs(gx) <= px * 0.6) & (np.abs(gy) <= FINGER_HALF_SPAN))
                           | ((np.abs(gy) <= px * 0.6) & (np.abs(gx) <= CAPTURE_RADIUS)))
        dx, dy = self._grid
        x, y = float(snap.x[0]), float(snap.x[1])
        img = np.empty((n, n, 3), dtype=np.uint8)
        img[:] = (184, 148, 107)  # the desk's colour
        items = self.item_xyz(snap)
        near = item_under_gripper((x, y), items)
        m = self.model
        import mujoco

        for name, p in items.items():
            g = self._geom[f"item_{name}"]
            ox, oy = float(p[0]) - x, float(p[1]) - y
            size = m.geom_size[g]
            is_box = m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
            reach = math.hypot(size[0], size[1]) if is_box else float(size[0])
            if name == near:
                reach = max(reach, _item_radius(m, g) + 0.006 + 0.0012)
            win = self._window(ox, oy, reach, reach)
            if win is None:
                continue
            ex, ey = dx[win] - ox, dy[win] - oy
            part = img[win]  # a view: what is set in it is set in the image
            if is_box:
                bq = snap.body_quat[self._item_index[self.items.index(f"item_{name}")]]
                yaw = math.atan2(2 * (bq[0] * bq[3] + bq[1] * bq[2]), 1 - 2 * (bq[2] ** 2 + bq[3] ** 2))
                c, s_ = math.cos(yaw), math.sin(yaw)
                inside = (np.abs(c * ex + s_ * ey) <= size[0]) & (np.abs(-s_ * ex + c * ey) <= size[1])
            else:
                inside = ex * ex + ey * ey <= size[0] ** 2
            part[inside] = (np.asarray(m.geom_rgba[g][:3]) * 255).astype(np.uint8)
            if name == near:
                r = _item_radius(m, g) + 0.006
                d = np.sqrt(ex * ex + ey * ey)
                part[np.abs(d - r) <= 0.0012] = COLOR_GRASPABLE
        img[self._marks] = COLOR_GRASPABLE if near else COLOR_FOOTPRINT
        for i in self._finger_index:  # the fingers' pads where they are now (17.5 × 15.2 mm)
            f = snap.body_pos[i]
            ox, oy = float(f[0]) - x, float(f[1]) - y
            win = self._window(ox, oy, 0.00875, 0.0076)
            if win is None:
                continue
            fx, fy = dx[win] - ox, dy[win] - oy
            img[win][(np.abs(fx) <= 0.00875) & (np.abs(fy) <= 0.0076)] = (60, 60, 60)
        return img

    def _window(self, ox: float, oy: float, half_x: float, half_y: float) -> tuple | None:
        """The inset's rows and columns within ``half_x`` / ``half_y`` [m] (and a µm more) of
        the offset (ox, oy) [m] from the TCP, as an index for the grid; None when none are."""
        rows = np.flatnonzero(np.abs(self._axis - ox) <= half_x + 1e-6)
        cols = np.flatnonzero(np.abs(self._axis - oy) <= half_y + 1e-6)
        if not len(rows) or not len(cols):
            return None
        return (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
