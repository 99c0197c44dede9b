"""View aids of every tab: where the gripper is over the desk (paper, Sec. "User Study": the
participant aligns the gripper over the item before grasping).

* Drop line from the TCP straight down to the desk and the TCP's footprint on the desk: a ring
  of the grasp's capture radius (:data:`iagf.sim.grasp.CAPTURE_RADIUS`) with a cross whose
  y-arm ends where the open fingers (±40 mm) come down.
* The item a grasp would take (:func:`iagf.sim.grasp.item_under_gripper`, the criterion the
  grasp primitive itself uses) is ringed in green and the footprint turns green.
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
class CameraPreset:
    """A camera pose [m] (world frame, +z up)."""

    position: tuple[float, float, float]
    look_at: tuple[float, float, float]


#: Camera presets by label; the first is the default view.
CAMERA_PRESETS: dict[str, CameraPreset] = {
    # Behind the base and to its left: the arm does not hide the gripper's footprint, and the
    # desk around it (the field overlay, :mod:`app.scene`) fills the middle of the view.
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
        import mujoco

        self.client = client
        self.items = [n for n in body_names if n.startswith("item_")]
        self._item_index = [body_names.index(n) for n in self.items]
        self._finger_index = [body_names.index(n) for n in ("panda_leftfinger", "panda_rightfinger")
                              if n in body_names]
        self._geom: dict[str, int] = {}
        for n in self.items:
            b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n)
            self._geom[n] = next(g for g in range(model.ngeom) if model.geom_bodyid[g] == b)
        self.model = model
        self.graspable: str | None = None
        self._updates = 0
        self._inset_key: tuple | None = None
        self._drop_z: float | None = None
        self._grid = None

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
        from app.scene import set_pose

        x, y, z = float(snap.x[0]), float(snap.x[1]), float(snap.z)
        set_pose(self.footprint, [x, y, DESK_Z], None)
        if self._drop_z is None or abs(z - self._drop_z) > 0.002:  # z changes only while grasping
            self._drop_z = z
            self.drop_line.points = np.array([[[0.0, 0.0, 0.0], [0.0, 0.0, max(z - DESK_Z, 1e-3)]]])
        items = self.item_xyz(snap)
        near = item_under_gripper((x, y), items)
        if near is not None:
            p = items[near]
            set_pose(self.highlight, [float(p[0]), float(p[1]), DESK_Z], None)
        if near != self.graspable:
            if near is not None:
                r = _item_radius(self.model, self._geom[f"item_{near}"]) + 0.008
                self.highlight.points = _ring(r)  # viser's line segments have no scale
            self.highlight.visible = near is not None
            self.footprint_lines.colors = np.array(COLOR_GRASPABLE if near else COLOR_FOOTPRINT, dtype=np.uint8)
            self.graspable = near
            self.status.content = self._status_text()
        self._updates += 1
        if self._updates % INSET_EVERY == 0:
            key = (round(x, 3), round(y, 3), near,
                   tuple(round(float(v), 3) for p in items.values() for v in p[:2]))
            if key != self._inset_key:
                self._inset_key = key
                self.inset.image = self._draw_inset(snap)

    def _status_text(self) -> str:
        if self.graspable:
            return f"<span style='color:#16a34a'>■</span> a grasp now takes **{self.graspable}**"
        return "<span style='color:#888'>■</span> no item within reach of a grasp"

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
