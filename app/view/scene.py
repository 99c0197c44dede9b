"""Render a session into its tab's viser scene: the Panda, the desk, the items, the field overlay.

Robot: the Panda's visual meshes (``.dae`` of example-robot-data, loaded once per process with
trimesh + pycollada and sent as GLB) under one frame per MuJoCo body, named by the URDF link;
each publish sets the frames from ``data.xpos`` / ``data.xquat`` (body frame = URDF link frame).
Desk and items: drawn from the MuJoCo model's own geoms, so the picture is the simulated scene.
A tab whose browser draws WebGL in software gets a light scene instead
(:meth:`SceneView.use_software_lighting`): the Panda decimated (:mod:`app.view.robot_mesh`), two
lights, no shadows, no environment map; same bodies, same poses.

Field overlay (paper, Fig. "Representations of the IAGF"): the closed curve d(φ)·u(φ) of
Eq. 2 drawn flat on the desk around the gripper's footprint (under the drop line of
:mod:`app.view.aids`, where neither the hand nor the labels cover it), scaled by
:data:`FIELD_SCALE_M` metres of drawing per unit of d: the isotropic d1 = 2 is a circle of
14 cm radius, the strongest anisotropy (d2 = d1) runs from 0 to 28 cm; a thin grey circle of
radius d1 (the isotropic field) is drawn with it, so where the curve lies inside it (the field
yields less) or outside (more) reads at a glance. Style encodes the
mode: a *damping* (passive) field is blue, a *stiffness* (active) field is orange; the fused
field the controller uses is drawn solid and thick, IntGF dashed, SinGF dotted. The human
direction is the red arrow of length d_h along v_h, the robot's intended direction the
dark-green arrow along v_r — as in the paper's figure. Each of IntGF, SinGF, fused and the
arrows can be toggled in the researcher panel.

With the stick released the field's curve is still drawn (its standing shape,
:mod:`iagf.field_shape`: Eq. 2 is defined for every direction; only d_h needs v_h), without the
red arrow. In SA and NA no force acts (f_c = 0): the curve is what *would* act in IAGF-SA,
drawn greyed and thinner and labelled "would act — not applied in SA". A view that must not
name the method (a study spectator with the method hidden) draws every method alike.

3-D field mode (issue #19, a snapshot whose x has three components): the field is the radial
surface d(u)·u over the sphere of directions u (Eq. 2 with 3-D unit vectors), drawn around the
end-effector itself (the TCP, not its footprint) at the same :data:`FIELD_SCALE_M`: its
vertices are :func:`iagf.field.field_outline`'s points on the Fibonacci lattice of directions
(triangulated once, :func:`sphere_faces`), scaled, in the overlay frame at the TCP; each
publish only moves the vertices (when the field's shape changed) and sets the mode's colour.
The fused field is a translucent filled surface, IntGF and SinGF translucent wireframes on
coarser lattices; the same blue / orange by mode, greyed where the field is not applied; the
v_h and v_r arrows are the 3-D directions (v_h's tip lies on the surface: length d_h). The
flat curves are hidden meanwhile (and come back in 2-D).
"""

from __future__ import annotations

import functools
import logging
import math
import threading
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.web import viser_wire  # the pose messages set_pose sends
from app.view.aids import CAMERA_PRESETS, GripperAids, apply_camera
from app.session.engine import FIELD_KEYS, Snapshot
from iagf.field import FieldMode, FieldSample
from iagf.robot.model import panda_urdf_path, visual_mesh_path

log = logging.getLogger("iagf.app.view.scene")

#: Display scale of the field: metres of drawing per unit of radial length d (d1 = 2 -> 14 cm).
FIELD_SCALE_M = 0.07
#: Height [m] of the field overlay's plane above the desk (above the footprint's marks).
OVERLAY_Z = 0.004
#: Height [m] of the item labels above the desk.
LABEL_Z = 0.14
#: Points on each field outline (a dash or dot is a few of its segments: ~0.5 cm at d = d1).
OUTLINE_POINTS = 144
#: Colours (RGB 0-255). Damping = blue, stiffness = orange; arrows as in the paper's figure.
COLOR_PASSIVE = (37, 99, 235)
COLOR_ACTIVE = (234, 88, 12)
COLOR_HUMAN = (220, 38, 38)
COLOR_ROBOT = (21, 128, 61)
COLOR_GOAL_LOW = (190, 190, 190)
COLOR_GOAL_HIGH = (22, 163, 74)
#: Line style per field: (thickness [m], segments on, segments off): solid, dashed, dotted.
FIELD_STYLE = {"fused": (0.007, 1, 0), "IntGF": (0.0045, 4, 3), "SinGF": (0.0065, 1, 2)}
#: A field that is not applied (SA, NA) is drawn at this share of the thickness, its colour
#: mixed this much toward :data:`COLOR_NOT_APPLIED`.
NOT_APPLIED_THICKNESS = 0.6
NOT_APPLIED_GREY = 0.6
COLOR_NOT_APPLIED = (150, 150, 150)
#: The isotropic reference circle d = d1.
COLOR_REFERENCE = (110, 110, 110)
#: 3-D overlay: directions of each field's surface (points of the Fibonacci lattice of
#: :func:`iagf.field.field_outline`). Criterion: the fused surface's facets stay under ~10°
#: (≈ sqrt(4π/n) rad; ~2.5 cm at d = d1) so its silhouette reads as a smooth body, at
#: 12 bytes per vertex per shape change; the wireframes of IntGF and SinGF are coarser so that
#: their cages stay readable over the filled surface.
SURFACE_POINTS = {"fused": 400, "IntGF": 160, "SinGF": 160}
#: 3-D overlay: opacity of each field's surface, and its share where the field is not applied.
#: Criterion: the arm, the items and the arrows inside the surface stay visible through it, and
#: the fused surface (what the controller uses) reads first: the wireframes of its parts are
#: fainter (IntGF is the fused field itself wherever SinGF is off, its cage then lies on it).
#: Only the faces toward the camera are drawn (one translucent layer over the arrows).
SURFACE_OPACITY = {"fused": 0.4, "IntGF": 0.22, "SinGF": 0.3}
NOT_APPLIED_OPACITY = 0.6
#: A software-rendering client's two lights (:meth:`SceneView.use_software_lighting`):
#: (key directional, sky hemisphere) intensities, in place of the key (1.4), the sky (1.2) and
#: viser's default directional lights (3.0 from above, 0.4 from below). Criterion: the desk and
#: the arm's white shells about as bright as on a GPU page, the shells' shading still showing
#: their form (checked on screenshots).
SOFTWARE_LIGHTS = (4.0, 1.5)
#: Arrows' (shaft radius, head radius, head length) [m] on the desk (2-D) and in space (3-D).
#: Criterion: in 3-D they are seen through the translucent surface, so they are drawn thicker.
ARROW_SIZE = {2: (0.004, 0.011, 0.022), 3: (0.006, 0.016, 0.03)}


@dataclass(frozen=True)
class LinkVisual:
    """One visual mesh of a URDF link: GLB bytes and its pose in the link frame."""

    link: str
    glb: bytes
    position: tuple[float, float, float]
    wxyz: tuple[float, float, float, float]
    triangles: int = 0  # the mesh's triangles (every instance of its parts)


def _rpy_to_wxyz(r: float, p: float, y: float) -> tuple[float, float, float, float]:
    cr, sr = np.cos(r / 2), np.sin(r / 2)
    cp, sp = np.cos(p / 2), np.sin(p / 2)
    cy, sy = np.cos(y / 2), np.sin(y / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


@functools.cache
def panda_visuals() -> tuple[LinkVisual, ...]:
    """The Panda's visual meshes by link, from the installed URDF (loaded once per process)."""
    import trimesh

    root = ET.parse(panda_urdf_path()).getroot()
    out: list[LinkVisual] = []
    glb_cache: dict[str, bytes] = {}
    tri_cache: dict[str, int] = {}
    for link in root.findall("link"):
        for vis in link.findall("visual"):
            mesh = vis.find("geometry/mesh")
            if mesh is None:
                continue
            fname = mesh.get("filename", "").rsplit("/", 1)[-1]
            if fname not in glb_cache:
                scene = trimesh.load(visual_mesh_path(fname.rsplit(".", 1)[0]), force="scene")
                glb_cache[fname] = scene.export(file_type="glb")
                tri_cache[fname] = sum(len(scene.geometry[g].faces)
                                       for node in scene.graph.nodes_geometry
                                       for _, g in [scene.graph[node]])
            origin = vis.find("origin")
            xyz = (0.0, 0.0, 0.0)
            wxyz = (1.0, 0.0, 0.0, 0.0)
            if origin is not None:
                xyz = tuple(float(v) for v in origin.get("xyz", "0 0 0").split())  # type: ignore
                wxyz = _rpy_to_wxyz(*(float(v) for v in origin.get("rpy", "0 0 0").split()))
            out.append(LinkVisual(link.get("name", ""), glb_cache[fname], xyz, wxyz,  # type: ignore
                                  tri_cache[fname]))
    return tuple(out)


@dataclass(frozen=True)
class LightVisual:
    """A link's light visual for a software-rendering client (:mod:`app.view.robot_mesh`): its
    visuals' parts decimated and merged into one mesh, at the link visual's pose."""

    link: str
    glb: bytes
    position: tuple[float, float, float]
    wxyz: tuple[float, float, float, float]
    triangles: int
    full_triangles: int


@functools.cache
def light_panda_visuals() -> tuple[LightVisual, ...]:
    """:func:`panda_visuals`, each decimated by :func:`app.view.robot_mesh.light_glb` (made once
    per process, ~1 s, at the first software-rendering client)."""
    from app.view.robot_mesh import glb_parts, light_glb

    made: dict[bytes, Any] = {}
    out = []
    for v in panda_visuals():
        if v.glb not in made:  # the two fingers share one mesh
            made[v.glb] = light_glb(glb_parts(v.glb))
        lm = made[v.glb]
        out.append(LightVisual(v.link, lm.glb, v.position, v.wxyz, lm.triangles,
                               lm.full_triangles))
    return tuple(out)


def _segments(loop: NDArray[np.float64], on: int, off: int = 0) -> NDArray[np.float64]:
    """Closed polyline (n, 3) -> line segments (m, 2, 3): ``on`` segments kept, ``off`` left out
    (off = 0: solid)."""
    nxt = np.roll(loop, -1, axis=0)
    seg = np.stack([loop, nxt], axis=1)
    if off <= 0:
        return seg.copy()
    keep = (np.arange(len(seg)) % (on + off)) < on
    return seg[keep].copy()


def outline_points(sample: FieldSample, *, n: int = OUTLINE_POINTS,
                   scale: float = FIELD_SCALE_M) -> NDArray[np.float64]:
    """The field's closed curve d(φ)·u(φ) in the plane, scaled to metres, as (n, 3) at z = 0
    (the overlay frame's plane, :data:`OVERLAY_Z` above the desk)."""
    pts = sample.outline(n) * scale
    return np.column_stack([pts[:, :2], np.zeros(len(pts))])


@functools.cache
def sphere_faces(n: int) -> NDArray[np.uint32]:
    """Triangles (F, 3) over the n directions of :func:`iagf.field.field_outline`'s 3-D lattice
    (their convex hull: the lattice is on the unit sphere, so every point is a hull vertex),
    wound counter-clockwise seen from outside. A radial surface d(u)·u with d ≥ 0 is star-shaped
    about its centre, so the same triangles mesh every field's surface. Computed once per n."""
    from scipy.spatial import ConvexHull

    u = sphere_directions(n)
    faces = ConvexHull(u).simplices.astype(np.int64)
    a, b, c = u[faces[:, 0]], u[faces[:, 1]], u[faces[:, 2]]
    inward = np.einsum("ij,ij->i", np.cross(b - a, c - a), a + b + c) < 0
    faces[inward] = faces[inward][:, [0, 2, 1]]
    out = faces.astype(np.uint32)
    out.flags.writeable = False
    return out


def sphere_directions(n: int) -> NDArray[np.float64]:
    """The n unit directions (n, 3) of :func:`iagf.field.field_outline` in 3-D (its isotropic
    field d = 1), in its order."""
    from iagf.field import field_outline

    return field_outline((0.0, 0.0, 1.0), d1=1.0, d2=0.0, mode=FieldMode.PASSIVE, n=n)


def surface_points(sample: FieldSample, *, n: int = SURFACE_POINTS["fused"],
                   scale: float = FIELD_SCALE_M) -> NDArray[np.float64]:
    """The 3-D field's surface d(u)·u scaled to metres, (n, 3) about its centre (the TCP):
    ``sample.outline(n)`` (:func:`iagf.field.field_outline`; hybrids fused pointwise)."""
    return sample.outline(n) * scale


def field_shape_key(sample: FieldSample) -> tuple:
    """What decides a field's drawn outline (mode, lengths, v_r; a hybrid's parts and α)."""
    return (sample.mode, sample.d1, sample.d2, tuple(sample.v_r.tolist()), sample.alpha,
            tuple(field_shape_key(c) for c in sample.components))


#: Pose changes smaller than this are not sent [m, and unit-quaternion components].
POSE_TOL = 1e-7


def set_pose(frame: Any, position: list[float], wxyz: list[float] | None) -> int:
    """Set a viser scene node's position (and orientation unless None); return messages queued.

    The same state and the same messages as viser's ``frame.position = …`` / ``frame.wxyz = …``
    setters (``SetPositionMessage`` / ``SetOrientationMessage``, viser pinned in
    pyproject.toml), without their per-call casting and ``np.allclose``: at 40 publishes/s per
    tab, times ~14 bodies, those setters were a quarter of the server's CPU with four tabs.
    A component that moved by no more than :data:`POSE_TOL` is not sent.
    """
    impl = frame._impl
    sent = 0
    for cur, new, make in ((impl.position, position, viser_wire.SetPositionMessage),
                           (impl.wxyz, wxyz, viser_wire.SetOrientationMessage)):
        if new is None:
            continue
        old = cur.tolist()
        if all(abs(a - b) <= POSE_TOL for a, b in zip(old, new)):
            continue
        if not all(math.isfinite(v) for v in new):
            raise ValueError(f"{impl.name}: non-finite pose {new!r}")
        cur[:] = new
        impl.api._queue_scene_message(make(impl.name, tuple(new)))
        sent += 1
    return sent


def first_snapshot(session) -> Snapshot | None:
    """Wait (publisher thread) for the session's first snapshot; None if it ended first."""
    snap = None
    while snap is None and session.alive:
        snap = session.snapshot()
        if snap is None:
            threading.Event().wait(0.01)
    return snap


def mode_color(mode: FieldMode, *, applied: bool = True) -> tuple[int, int, int]:
    """Blue (passive) or orange (active); mixed toward grey where the field is not applied."""
    c = COLOR_PASSIVE if mode is FieldMode.PASSIVE else COLOR_ACTIVE
    if applied:
        return c
    w = NOT_APPLIED_GREY
    return tuple(round((1 - w) * a + w * g) for a, g in zip(c, COLOR_NOT_APPLIED))  # type: ignore


def not_applied_note(method: str) -> str:
    """The overlay's label where no guidance force acts ("" where it does)."""
    return "" if method == "IAGF-SA" else f"would act — not applied in {method} (f_c = 0)"


def goal_color(p: float) -> tuple[int, int, int]:
    """Marker colour for posterior probability ``p``: grey (0) to green (1)."""
    p = min(1.0, max(0.0, float(p)))
    lo, hi = COLOR_GOAL_LOW, COLOR_GOAL_HIGH
    return (round(lo[0] + (hi[0] - lo[0]) * p), round(lo[1] + (hi[1] - lo[1]) * p),
            round(lo[2] + (hi[2] - lo[2]) * p))


@dataclass
class OverlayFlags:
    """Which overlay parts are shown (the researcher panel's toggles)."""

    IntGF: bool = True
    SinGF: bool = True
    fused: bool = True
    arrows: bool = True


class SceneView:
    """The 3-D scene of one tab (built once, then updated from snapshots)."""

    def __init__(self, client: Any, *, model: Any, flags: OverlayFlags,
                 method_visible: bool = True) -> None:
        """``method_visible`` False: draw the overlay alike in every method (no greying, no
        "not applied" note) — for a view that must not tell the method."""
        self.client = client
        self.model = model
        self.flags = flags
        self.method_visible = method_visible
        self._applied: bool | None = None  # the style last drawn
        self._note_text = ""
        self._frames: dict[str, Any] = {}
        self._lines: dict[str, Any] = {}
        self._arrows: dict[str, Any] = {}
        self._markers: list[Any] = []
        self._marker_colors: list[tuple[int, int, int] | None] = []
        self._labels: list[Any] = []
        self._shapes: dict[str, tuple] = {}  # field key -> shape last drawn
        self._arrow_key: tuple | None = None
        self._lines_shown: dict[str, bool] = {}
        self._arrows_shown: dict[str, bool] = {}
        self.aids: Any = None  # app.view.aids.GripperAids, built with the scene
        self._key_light: Any = None
        self._hemisphere: Any = None
        self.software_lighting = False  # use_software_lighting() was applied
        #: the arm's visual nodes: (link, triangles drawn, handle); the full meshes, or the
        #: light ones once use_software_lighting() swapped them
        self._visuals: list[tuple[str, int, Any]] = []
        self._goal_body: list[int] = []
        self._goal_half_h: list[float] = []  # item half heights [m] (3-D: markers at the item's base)
        #: 3-D overlay (built at the first 3-D snapshot): the fields' surfaces, as the 2-D lines
        self._dims = 2  # the mode drawn now
        self._surfaces: dict[str, Any] = {}
        self._surface_shapes: dict[str, tuple] = {}
        self._surface_shown: dict[str, bool] = {}
        self._static: list[Any] = []  # the world geoms' nodes (desk, shelves)
        self._last_snap: Snapshot | None = None
        self._item_nodes: list[Any] = []

    def use_software_lighting(self) -> bool:
        """Make the scene light for a browser that draws WebGL in software (no GPU); False
        (nothing changed) until the scene is built, True once done (idempotent).

        * No shadow maps and no environment map. Criterion: shadow passes redraw every mesh
          once more per light, and in software they, with the environment map's lighting, took
          the frame rate below one frame per second on a 2-core machine
          (``benchmarks.frame_gaps``); the drop line and footprint (app.view.aids) still show where
          the gripper is.
        * Two lights instead of four: viser's default lights (two directional) are off, the
          key light and the sky take their share (:data:`SOFTWARE_LIGHTS`). Criterion: every
          lit pixel evaluates every light, and the desk fills most of the canvas.
        * The light Panda (:func:`light_panda_visuals`) in place of the visual meshes: the same
          links under the same body frames (their poses are set as before), one mesh per link
          at under a fifth of the triangles.
        """
        if self._key_light is None:
            return False
        if self.software_lighting:
            return True
        sc = self.client.scene
        sc.configure_default_lights(enabled=False, cast_shadow=False)
        sc.configure_environment_map(hdri=None)
        key, sky = SOFTWARE_LIGHTS
        self._key_light.cast_shadow = False
        self._key_light.intensity = key
        self._hemisphere.intensity = sky
        self._swap_visuals([(v.link, v.triangles, v.glb, v.position, v.wxyz)
                            for v in light_panda_visuals()], "light")
        self.software_lighting = True
        return True

    def _swap_visuals(self, visuals: list[tuple[str, int, bytes, Any, Any]], kind: str) -> None:
        """Draw the arm's links with ``visuals`` (link, triangles, GLB, position, wxyz in the
        link frame) instead of the nodes drawn now (removed first)."""
        for _, _, h in self._visuals:
            h.remove()
        self._visuals = []
        sc = self.client.scene
        for i, (link, tris, glb, pos, wxyz) in enumerate(visuals):
            if link in self._frames:
                h = sc.add_glb(f"/world/{link}/{kind}{i}", glb, position=pos, wxyz=wxyz,
                               cast_shadow=kind == "visual", receive_shadow=kind == "visual")
                self._visuals.append((link, tris, h))

    def arm_triangles(self) -> dict[str, int]:
        """Triangles drawn per link of the arm now (the full visual meshes or the light ones)."""
        out: dict[str, int] = {}
        for link, tris, _ in self._visuals:
            out[link] = out.get(link, 0) + tris
        return out

    def build(self, snap: Snapshot) -> None:
        sc = self.client.scene
        sc.set_up_direction("+z")
        apply_camera(self.client, next(iter(CAMERA_PRESETS)))  # the operator's view
        self._hemisphere = sc.add_light_hemisphere(
            "/light/sky", sky_color=(255, 255, 255), ground_color=(90, 80, 70), intensity=1.2)
        self._key_light = sc.add_light_directional("/light/key", color=(255, 255, 255), intensity=1.4,
                                                   position=(0.5, -0.6, 1.6), cast_shadow=True)
        self._add_static_geoms()
        for name, pos, quat in zip(snap.body_names, snap.body_pos, snap.body_quat):
            self._frames[name] = sc.add_frame(f"/world/{name}", show_axes=False,
                                              position=pos, wxyz=quat)
        self._swap_visuals([(v.link, v.triangles, v.glb, v.position, v.wxyz)
                            for v in panda_visuals()], "visual")
        self._add_item_geoms(snap)
        for i, g in enumerate(snap.goals):
            gx, gy = snap.goal_pos[i][:2]
            self._markers.append(sc.add_cylinder(
                f"/goals/{g}/marker", radius=0.05, height=0.003, color=COLOR_GOAL_LOW,
                position=(gx, gy, 0.0015), cast_shadow=False, receive_shadow=False))
            self._marker_colors.append(COLOR_GOAL_LOW)
            self._labels.append(sc.add_label(
                f"/goals/{g}/label", f"{g}", position=(gx, gy, LABEL_Z), anchor="bottom-center",
                font_screen_scale=1.1))
            body = f"item_{g}"
            self._goal_body.append(snap.body_names.index(body) if body in snap.body_names else -1)
            self._goal_half_h.append(self._half_height(body))
        aids = GripperAids(self.client, model=self.model, body_names=snap.body_names)
        aids.build(snap)
        self.aids = aids  # published built: describe() on another thread never sees it half-made
        self._frames["__overlay"] = sc.add_frame("/overlay", show_axes=False,
                                                 position=(snap.x[0], snap.x[1], OVERLAY_Z))
        ring = np.column_stack([np.cos(np.linspace(-np.pi, np.pi, OUTLINE_POINTS, endpoint=False)),
                                np.sin(np.linspace(-np.pi, np.pi, OUTLINE_POINTS, endpoint=False)),
                                np.zeros(OUTLINE_POINTS)]) * 2.0 * FIELD_SCALE_M
        for key in FIELD_KEYS:
            thick, on, off = FIELD_STYLE[key]
            self._lines[key] = sc.add_line_segments(
                f"/overlay/{key}", _segments(ring, on, off), COLOR_PASSIVE, thickness=thick,
                visible=False)
        zero = np.zeros((1, 2, 3))
        zero[0, 1, 0] = 1e-3
        for key, color in (("v_h", COLOR_HUMAN), ("v_r", COLOR_ROBOT)):
            shaft, head, head_len = ARROW_SIZE[2]
            self._arrows[key] = sc.add_arrows(
                f"/overlay/{key}", zero, color, shaft_radius=shaft, head_radius=head,
                head_length=head_len, visible=False)
        self._ref_d1: float | None = None
        self._ref = sc.add_line_segments("/overlay/d1", _segments(ring, 2, 2), COLOR_REFERENCE,
                                         thickness=0.002, visible=False)
        # below the curve on the operator's screen (−x is toward the viewer); its text is set only
        # where the method may be shown, so a study page's copy of the node says nothing
        self._note = sc.add_label("/overlay/note", "", position=(-4.3 * FIELD_SCALE_M, 0.0, 0.0),
                                  anchor="top-center", font_screen_scale=0.9, visible=False)
        self.update(snap)

    def _add_static_geoms(self) -> None:
        """World geoms of the model as boxes: the desk plane (2 cm thick under its top) and
        the layout's box geoms (a shelf, ``iagf.sim.scene.Shelf``)."""
        import mujoco

        m = self.model
        for g in range(m.ngeom):
            if m.geom_bodyid[g] != 0:
                continue
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}"
            rgba = m.geom_rgba[g]
            color = tuple(int(c * 255) for c in rgba[:3])
            if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE:
                sx, sy = m.geom_size[g][:2]
                pos = m.geom_pos[g].copy()
                pos[2] -= 0.01
                self._static.append(self.client.scene.add_box(
                    f"/static/{name}", color=color, dimensions=(2 * sx, 2 * sy, 0.02),
                    position=pos, wxyz=m.geom_quat[g], cast_shadow=False, receive_shadow=True))
            elif m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
                self._static.append(self.client.scene.add_box(
                    f"/static/{name}", color=color, dimensions=tuple(2 * m.geom_size[g][:3]),
                    position=m.geom_pos[g], wxyz=m.geom_quat[g], cast_shadow=True,
                    receive_shadow=True))

    def set_model(self, model: Any) -> None:
        """Draw another layout's desk: its world geoms (shelves) and its items' geoms, and the
        aids' item shapes (a layout switch: the session's loop built a new model)."""
        if model is self.model:
            return
        for h in (*self._static, *self._item_nodes):
            h.remove()
        self._static, self._item_nodes = [], []
        self.model = model
        self._add_static_geoms()
        if self._last_snap is not None:
            self._add_item_geoms(self._last_snap)
            names = self._last_snap.body_names
            self._goal_half_h = [self._half_height(f"item_{g}") for g in self._last_snap.goals]
            if self.aids is not None:
                self.aids.set_model(model, body_names=names)

    def _half_height(self, body: str) -> float:
        """Half the height [m] of ``body``'s first geom (0 where there is none)."""
        import mujoco

        m = self.model
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
        for g in range(m.ngeom):
            if b >= 0 and m.geom_bodyid[g] == b:
                t, size = m.geom_type[g], m.geom_size[g]
                if t == mujoco.mjtGeom.mjGEOM_BOX:
                    return float(size[2])
                if t in (mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_CAPSULE):
                    return float(size[1] + (size[0] if t == mujoco.mjtGeom.mjGEOM_CAPSULE else 0))
                return float(size[0])
        return 0.0

    def _add_item_geoms(self, snap: Snapshot) -> None:
        import mujoco

        m = self.model
        sc = self.client.scene
        for name in snap.body_names:
            if not name.startswith("item_"):
                continue
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
            for g in range(m.ngeom):
                if m.geom_bodyid[g] != b:
                    continue
                color = tuple(int(c * 255) for c in m.geom_rgba[g][:3])
                size = m.geom_size[g]
                path = f"/world/{name}/geom{g}"
                kw = dict(position=m.geom_pos[g], wxyz=m.geom_quat[g])
                t = m.geom_type[g]
                h = None
                if t == mujoco.mjtGeom.mjGEOM_BOX:
                    h = sc.add_box(path, color=color, dimensions=tuple(2 * size[:3]), **kw)
                elif t == mujoco.mjtGeom.mjGEOM_CYLINDER:
                    h = sc.add_cylinder(path, radius=float(size[0]), height=float(2 * size[1]),
                                        color=color, **kw)
                elif t in (mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_ELLIPSOID):
                    h = sc.add_icosphere(path, radius=float(size[0]), color=color, **kw)
                elif t == mujoco.mjtGeom.mjGEOM_CAPSULE:
                    h = sc.add_cylinder(path, radius=float(size[0]),
                                        height=float(2 * size[1] + 2 * size[0]), color=color, **kw)
                if h is not None:
                    self._item_nodes.append(h)

    def describe(self) -> dict[str, Any]:
        """Which nodes this client's scene holds (for the API and the tests)."""
        return {
            "bodies": sorted(k for k in self._frames if not k.startswith("__")),
            "overlay": {k: {"visible": bool(h.visible), "segments": int(len(h.points)),
                            "color": [int(c) for c in np.asarray(h.colors).reshape(-1, 3)[0]],
                            "thickness": float(h.thickness)}
                        for k, h in self._lines.items()},
            "overlay_xyz": [float(v) for v in self._frames["__overlay"].position]
            if "__overlay" in self._frames else None,
            "note": {"text": self._note_text, "visible": bool(self._note.visible)}
            if hasattr(self, "_note") else None,
            "arrows": {k: bool(h.visible) for k, h in self._arrows.items()},
            "arrow_tips": {k: [float(v) for v in np.asarray(h.points)[0, 1]]
                           for k, h in self._arrows.items()},
            "dims": self._dims,
            # the 3-D overlay's surfaces (None until a 3-D snapshot came)
            "surface": {k: {"visible": bool(h.visible), "vertices": int(len(h.vertices)),
                            "faces": int(len(h.faces)), "color": [int(c) for c in h.color],
                            "opacity": float(h.opacity), "wireframe": bool(h.wireframe)}
                        for k, h in self._surfaces.items()} or None,
            "static": sorted(h.name for h in self._static),
            "arm_triangles": self.arm_triangles(),  # per link, as drawn now
            "goals": len(self._markers),
            "goal_xy": [[float(v) for v in m.position[:2]] for m in self._markers],
            "aids": None if self.aids is None else {
                "footprint_xy": [float(v) for v in self.aids.footprint.position[:2]],
                "drop_z": float(self.aids.drop_line.points[0, 1, 2]),
                "graspable": self.aids.graspable,
                "highlight": bool(self.aids.highlight.visible),
                # the drawn ring's radius [m] about its node (what the browser draws)
                "highlight_radius": float(np.max(np.linalg.norm(
                    np.asarray(self.aids.highlight.points)[..., :2], axis=-1))),
            },
        }

    def update_aids(self, snap: Snapshot) -> None:
        """What every tab shows alike (free play and study, every method): the goal markers and
        labels at the items' current poses, and the gripper aids (:mod:`app.view.aids`). In 3-D the
        marker lies under the item where it stands (on a shelf too), its label above it."""
        dims3 = self._dims == 3
        for i, b in enumerate(self._goal_body):
            if b < 0:
                continue
            p = snap.body_pos[b]
            base = float(p[2]) - self._goal_half_h[i] if dims3 else 0.0
            set_pose(self._markers[i], [float(p[0]), float(p[1]), base + 0.0015], None)
            set_pose(self._labels[i], [float(p[0]), float(p[1]), base + LABEL_Z], None)
        if self.aids is not None:
            self.aids.update(snap)

    def update(self, snap: Snapshot, *, labels: bool = False) -> None:
        frames = self._frames
        for name, pos, quat in zip(snap.body_names, snap.body_pos.tolist(),
                                   snap.body_quat.tolist()):
            f = frames.get(name)
            if f is not None:
                set_pose(f, pos, quat)
        self._last_snap = snap
        dims = len(snap.x)
        if dims != self._dims:
            self._set_dims(dims)
        self.update_aids(snap)
        if dims == 3:  # the surface about the TCP itself
            set_pose(frames["__overlay"], [float(snap.x[0]), float(snap.x[1]), float(snap.x[2])],
                     None)
        else:
            set_pose(frames["__overlay"], [float(snap.x[0]), float(snap.x[1]), OVERLAY_Z], None)
        fields = snap.overlay_fields
        applied = snap.method == "IAGF-SA" or not self.method_visible
        restyle = applied != self._applied
        self._applied = applied
        shapes = {k: field_shape_key(f) for k, f in fields.items() if f is not None}
        for key in FIELD_KEYS:
            sample = fields.get(key)
            show = sample is not None and getattr(self.flags, key)
            if dims == 3:
                self._update_surface(key, sample, show, shapes.get(key), applied, restyle)
                continue
            line = self._lines[key]
            if show:
                assert sample is not None
                shape = shapes[key]
                if self._shapes.get(key) != shape or restyle:  # changes at the decision rate
                    self._shapes[key] = shape
                    thick, on, off = FIELD_STYLE[key]
                    line.points = _segments(outline_points(sample), on, off)
                    line.colors = np.array(mode_color(sample.mode, applied=applied),
                                           dtype=np.uint8)  # viser casts arrays only
                    if restyle:
                        line.thickness = thick if applied else thick * NOT_APPLIED_THICKNESS
            if self._lines_shown.get(key) != show:
                self._lines_shown[key] = show
                line.visible = show
        drawn = self._surface_shown if dims == 3 else self._lines_shown
        shown = [fields[k] for k in FIELD_KEYS if drawn.get(k)]
        self._update_reference(shown[0].d1 if shown else None)
        self._update_note(snap, bool(shown))
        self._update_arrows(snap, fields, shapes.get("fused"))
        for i, marker in enumerate(self._markers):
            color = goal_color(snap.posterior[i])
            if self._marker_colors[i] != color:
                self._marker_colors[i] = color
                marker.color = color
        if labels:
            for i, label in enumerate(self._labels):
                star = " ★" if snap.g_star == i else ""
                label.text = f"{snap.goals[i]}  {snap.posterior[i]:.2f}{star}"

    # ------------------------------------------------------------------ 3-D overlay
    def _set_dims(self, dims: int) -> None:
        """Switch the overlay between the flat curves (2) and the surfaces about the TCP (3):
        the other mode's nodes hidden, the new mode's drawn afresh at the next update."""
        self._dims = dims
        self._arrow_key = None
        shaft, head, head_len = ARROW_SIZE[dims]
        for arrow in self._arrows.values():
            arrow.shaft_radius, arrow.head_radius, arrow.head_length = shaft, head, head_len
        if dims == 3:
            if not self._surfaces:
                self._build_surfaces()
            for key, line in self._lines.items():
                if self._lines_shown.get(key):
                    line.visible = False
                self._lines_shown[key] = False
            self._shapes.clear()
        else:
            for key, mesh in self._surfaces.items():
                if self._surface_shown.get(key):
                    mesh.visible = False
                self._surface_shown[key] = False
            self._surface_shapes.clear()
        self._applied = None  # restyle the mode's nodes at the next update

    def _build_surfaces(self) -> None:
        """One mesh per field over its lattice's fixed triangles (:func:`sphere_faces`); an
        isotropic sphere of radius d1 = 2 until the first field is drawn."""
        sc = self.client.scene
        for key in FIELD_KEYS:
            n = SURFACE_POINTS[key]
            wire = key != "fused"
            self._surfaces[key] = sc.add_mesh_simple(
                f"/overlay/surface_{key}", (sphere_directions(n) * 2.0 * FIELD_SCALE_M)
                .astype(np.float32), sphere_faces(n), color=COLOR_PASSIVE, wireframe=wire,
                opacity=SURFACE_OPACITY[key], side="front", flat_shading=False,
                cast_shadow=False, receive_shadow=False, visible=False)

    def _update_surface(self, key: str, sample: FieldSample | None, show: bool,
                        shape: tuple | None, applied: bool, restyle: bool) -> None:
        """Field ``key``'s surface: its vertices (only when the field's shape changed: the
        decision rate) and its mode's colour; shown while the field exists and its toggle is on."""
        mesh = self._surfaces[key]
        if show:
            assert sample is not None
            if self._surface_shapes.get(key) != shape or restyle:
                self._surface_shapes[key] = shape  # type: ignore[assignment]
                mesh.vertices = surface_points(sample, n=SURFACE_POINTS[key]).astype(np.float32)
                mesh.color = mode_color(sample.mode, applied=applied)
                if restyle:
                    op = SURFACE_OPACITY[key]
                    mesh.opacity = op if applied else op * NOT_APPLIED_OPACITY
        if self._surface_shown.get(key) != show:
            self._surface_shown[key] = show
            mesh.visible = show

    def surface_vertices(self, key: str) -> NDArray[np.float64] | None:
        """World positions (n, 3) [m] of field ``key``'s drawn surface: the overlay frame's
        position (the TCP) + its vertices; None before the first 3-D snapshot."""
        mesh = self._surfaces.get(key)
        if mesh is None:
            return None
        centre = np.asarray(self._frames["__overlay"].position, dtype=float)
        return centre + np.asarray(mesh.vertices, dtype=float)

    def _update_reference(self, d1: float | None) -> None:
        """The isotropic circle d = d1 (thin grey) under the curves; hidden with them."""
        if d1 is not None and d1 != self._ref_d1:
            self._ref_d1 = d1
            a = np.linspace(-np.pi, np.pi, OUTLINE_POINTS, endpoint=False)
            ring = np.column_stack([np.cos(a), np.sin(a), np.zeros(len(a))]) * d1 * FIELD_SCALE_M
            self._ref.points = _segments(ring, 2, 2)
        if bool(self._ref.visible) != (d1 is not None):
            self._ref.visible = d1 is not None

    def _update_note(self, snap: Snapshot, shown: bool) -> None:
        """The "not applied" label just below the curve on the operator's screen (its −x
        side), only where the method may be shown."""
        text = not_applied_note(snap.method) if self.method_visible else ""
        show = shown and bool(text)
        if show and self._dims == 3:
            x_min = min(float(np.asarray(self._surfaces[k].vertices)[:, 0].min())
                        for k in FIELD_KEYS if self._surface_shown.get(k)) - 0.015
            if abs(x_min - float(self._note.position[0])) > 0.005:
                self._note.position = (x_min, 0.0, 0.0)
        elif show:
            pts = [self._lines[k].points for k in FIELD_KEYS if self._lines_shown.get(k)]
            x_min = min(float(p[:, :, 0].min()) for p in pts) - 0.015
            if abs(x_min - float(self._note.position[0])) > 0.005:
                self._note.position = (x_min, 0.0, 0.0)
        if text != self._note_text:
            self._note_text = text
            self._note.text = text
        if bool(self._note.visible) != show:
            self._note.visible = show

    def _update_arrows(self, snap: Snapshot, fields: dict[str, FieldSample | None],
                       fused_shape: tuple | None) -> None:
        """v_r (green) wherever the fused curve is drawn; v_h (red, length d_h) only while the
        human gives a direction (the acting field, ``snap.fields``)."""
        fused = fields.get("fused")
        acting = snap.fields.get("fused")
        if self._dims == 3:
            speed = float(np.linalg.norm(snap.v_h))
        else:
            speed = math.hypot(float(snap.v_h[0]), float(snap.v_h[1]))
        show_r = self.flags.arrows and fused is not None
        show_h = show_r and acting is not None and speed > 1e-9
        key = None if fused is None else (fused_shape, show_h,
                                          None if acting is None else (acting.d_h, tuple(acting.v_h.tolist())))
        if show_r and key != self._arrow_key:  # the arrows change with the field (decision rate)
            assert fused is not None
            self._arrow_key = key
            tip = _in_space(fused.v_r) * fused.d1 * FIELD_SCALE_M  # a direction
            self._arrows["v_r"].points = np.array([[[0.0, 0.0, 0.0], tip]])
            if show_h:
                assert acting is not None
                tip = _in_space(acting.v_h) * acting.d_h * FIELD_SCALE_M  # on the curve/surface
                self._arrows["v_h"].points = np.array([[[0.0, 0.0, 0.0], tip]])
        for k, show in (("v_r", show_r), ("v_h", show_h)):
            if self._arrows_shown.get(k) != show:
                self._arrows_shown[k] = show
                self._arrows[k].visible = show


def _in_space(v: Any) -> NDArray[np.float64]:
    """A planar direction (2,) in the overlay frame's plane (z = 0), a 3-D one (3,) as it is."""
    v = np.asarray(v, dtype=float)
    return v[:3].copy() if len(v) >= 3 else np.array([v[0], v[1], 0.0])


class SessionView:
    """Scene + researcher panel of one session (the session's :class:`app.session.session.View`)."""

    def __init__(self, client: Any, session: Any) -> None:
        from app.view.panel import ResearcherPanel

        self.client = client
        self.session = session
        self.flags = OverlayFlags()
        self._scene: SceneView | None = None
        self._panel = ResearcherPanel(client, session, self.flags)
        self._lock = threading.Lock()
        self._layout: str | None = None

    def build(self) -> None:
        snap = first_snapshot(self.session)
        if snap is None:
            return
        model = self.session.engine_model()
        self._layout = getattr(self.session, "layout", None)  # the desk the model has
        with self.client.atomic():
            self._panel.build(snap)
            self._scene = SceneView(self.client, model=model, flags=self.flags)
            self._scene.build(snap)
        self.client.flush()

    def update(self, snap: Snapshot, *, plots: bool) -> None:
        if self._scene is None:
            return
        with self.client.atomic():
            fresh = self._panel.new_round(snap)  # header renamed, plots emptied
            self._follow_layout()  # (a new round on the same time base is not seen as fresh)
            self._scene.update(snap, labels=plots or fresh)
            self._panel.update_outcome(snap)
            self._panel.update(snap, plots=plots)
        self.client.flush()

    def _follow_layout(self) -> None:
        """Another desk layout asked for (the panel's menu, the 3-D toggle): draw its static
        geoms (a shelf) and items from its model, compiled here once per layout
        (``iagf.sim.scene.build_model`` caches it): the loop sends its first model only."""
        layout = getattr(self.session, "layout", None)
        if layout is None or layout == self._layout or self._scene is None:
            return
        from iagf.sim.scene import build_model, get_layout

        self._layout = layout
        self._scene.set_model(build_model(get_layout(layout)))

    def use_software_lighting(self) -> bool:
        """:meth:`SceneView.use_software_lighting` of this session's scene (publisher thread)."""
        return self._scene is not None and self._scene.use_software_lighting()

    def describe(self) -> dict[str, Any]:
        scene = self._scene
        out: dict[str, Any] = {"built": scene is not None, "flags": dict(self.flags.__dict__),
                               "software_lighting": scene is not None and scene.software_lighting}
        if scene is not None:
            out.update(scene.describe())
            p = self._panel
            out["panel"] = {"header": p.header.content, "banner": p.banner.content,
                            "outcome_label": None if p._scene_banner is None
                            or not p._scene_banner.visible else p._scene_banner.text,
                            "plot_t": [float(v) for v in p._t],  # simulated times [s] plotted
                            "plot_points": int(len(p.plot_p.data[0]))}
        return out

    def close(self) -> None:
        pass
