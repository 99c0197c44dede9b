"""The field overlay of one tab's scene: the IAGF's shape about the gripper, and the directions.

Planar mode (paper, Fig. "Representations of the IAGF"): the closed curve d(φ)·u(φ) of Eq. 2
drawn flat on the desk around the gripper's footprint (under the drop line of
:mod:`app.view.aids`, where neither the hand nor the labels cover it), at
:data:`app.view.style.FIELD_SCALE_M` metres of drawing per unit of d: the isotropic d1 = 2 is a
circle of 14 cm radius, the strongest anisotropy (d2 = d1) runs from 0 to 28 cm. A thin grey
circle of radius d1 (the isotropic field) is drawn with it, so where the curve lies inside it
(the field yields less) or outside (more) reads at a glance. The human direction is the red
arrow of length d_h along v_h, the robot's intended direction the dark-green arrow along v_r.
Each of IntGF, SinGF, fused and the arrows is shown while its :class:`app.view.flags.OverlayFlags`
toggle is on; colours and line styles are :mod:`app.view.style`'s.

With the stick released the field's curve is still drawn (its standing shape,
:mod:`iagf.field_shape`: Eq. 2 is defined for every direction; only d_h needs v_h), without the
red arrow. Where no force acts (f_c = 0: :attr:`iagf.methods.Method.applies_field` false) the
curve is what *would* act, drawn greyed and thinner and labelled "would act — not applied in
SA". An overlay that must not name the method (``method_visible`` False) draws every method
alike.

3-D mode (a snapshot whose x has three components): the radial surface d(u)·u over the sphere
of directions, drawn about the end-effector itself (the TCP, not its footprint) at the same
scale, its vertices moved only when the field's shape changed (:mod:`app.view.field_geometry`).
The fused field is a translucent filled surface, IntGF and SinGF translucent wireframes on
coarser lattices; the v_h and v_r arrows are the 3-D directions (v_h's tip lies on the surface:
length d_h). The flat curves are hidden meanwhile and come back in 2-D.

Invariant: what is sent changes only with the fields (the decision rate), the toggles, the
method's style and the mode; the overlay frame follows the TCP at every update.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.session.engine import FIELD_KEYS, Snapshot
from app.view.field_geometry import (field_shape_key, in_space, outline_points, segments,
                                     sphere_directions, sphere_faces, surface_points, unit_circle)
from app.view.flags import OverlayFlags
from app.view.pose import set_pose
from app.view.style import (ARROW_SIZE, COLOR_HUMAN, COLOR_PASSIVE, COLOR_REFERENCE, COLOR_ROBOT,
                            FIELD_SCALE_M, FIELD_STYLE, NOT_APPLIED_OPACITY,
                            NOT_APPLIED_THICKNESS, OUTLINE_POINTS, OVERLAY_Z, SURFACE_OPACITY,
                            SURFACE_POINTS, field_applied, mode_color, not_applied_note)
from iagf.field import FieldSample


class FieldOverlay:
    """The overlay's scene nodes under ``/overlay`` (built once, then updated from snapshots)."""

    def __init__(self, *, method_visible: bool = True) -> None:
        """``method_visible`` False: draw the overlay alike in every method (no greying, no
        "not applied" note)."""
        self.scene: Any = None  # the tab's viser scene API, from build()
        self.method_visible = method_visible
        self.dims = 2  # the mode drawn now
        self.frame: Any = None  # the overlay frame: at the footprint (2-D) or the TCP (3-D)
        self.lines: dict[str, Any] = {}
        self.arrows: dict[str, Any] = {}
        self.surfaces: dict[str, Any] = {}  # built at the first 3-D snapshot
        self.reference: Any = None  # the isotropic circle d = d1
        self.note: Any = None
        self._applied: bool | None = None  # the style last drawn
        self._note_text = ""
        self._ref_d1: float | None = None
        self._shapes: dict[str, tuple] = {}  # field key -> shape last drawn
        self._arrow_key: tuple | None = None
        self._lines_shown: dict[str, bool] = {}
        self._arrows_shown: dict[str, bool] = {}
        self._surface_shapes: dict[str, tuple] = {}
        self._surface_shown: dict[str, bool] = {}

    def build(self, scene: Any, snap: Snapshot) -> None:
        """The overlay frame at the footprint and its nodes in ``scene`` (a viser scene API),
        all hidden until :meth:`update`."""
        self.scene = sc = scene
        self.frame = sc.add_frame("/overlay", show_axes=False,
                                  position=(snap.x[0], snap.x[1], OVERLAY_Z))
        ring = unit_circle(OUTLINE_POINTS) * 2.0 * FIELD_SCALE_M
        for key in FIELD_KEYS:
            thick, on, off = FIELD_STYLE[key]
            self.lines[key] = sc.add_line_segments(
                f"/overlay/{key}", segments(ring, on, off), COLOR_PASSIVE, thickness=thick,
                visible=False)
        zero = np.zeros((1, 2, 3))
        zero[0, 1, 0] = 1e-3
        for key, color in (("v_h", COLOR_HUMAN), ("v_r", COLOR_ROBOT)):
            shaft, head, head_len = ARROW_SIZE[2]
            self.arrows[key] = sc.add_arrows(
                f"/overlay/{key}", zero, color, shaft_radius=shaft, head_radius=head,
                head_length=head_len, visible=False)
        self.reference = sc.add_line_segments("/overlay/d1", segments(ring, 2, 2), COLOR_REFERENCE,
                                              thickness=0.002, visible=False)
        # below the curve on the operator's screen (−x is toward the viewer); its text is set only
        # where the method may be shown, so a study page's copy of the node says nothing
        self.note = sc.add_label("/overlay/note", "", position=(-4.3 * FIELD_SCALE_M, 0.0, 0.0),
                                 anchor="top-center", font_screen_scale=0.9, visible=False)

    def set_dims(self, dims: int) -> None:
        """Switch between the flat curves (2) and the surfaces about the TCP (3): the other
        mode's nodes hidden, the new mode's drawn afresh at the next update."""
        self.dims = dims
        self._arrow_key = None
        shaft, head, head_len = ARROW_SIZE[dims]
        for arrow in self.arrows.values():
            arrow.shaft_radius, arrow.head_radius, arrow.head_length = shaft, head, head_len
        if dims == 3:
            if not self.surfaces:
                self._build_surfaces()
            for key, line in self.lines.items():
                if self._lines_shown.get(key):
                    line.visible = False
                self._lines_shown[key] = False
            self._shapes.clear()
        else:
            for key, mesh in self.surfaces.items():
                if self._surface_shown.get(key):
                    mesh.visible = False
                self._surface_shown[key] = False
            self._surface_shapes.clear()
        self._applied = None  # restyle the mode's nodes at the next update

    def update(self, snap: Snapshot, flags: OverlayFlags) -> None:
        """Draw ``snap``'s fields (``snap.overlay_fields``) as ``flags`` ask, in the mode
        :meth:`set_dims` set last."""
        x = snap.x
        if self.dims == 3:  # the surface about the TCP itself
            set_pose(self.frame, [float(x[0]), float(x[1]), float(x[2])], None)
        else:
            set_pose(self.frame, [float(x[0]), float(x[1]), OVERLAY_Z], None)
        fields = snap.overlay_fields
        applied = field_applied(snap.method) or not self.method_visible
        restyle = applied != self._applied
        self._applied = applied
        shapes = {k: field_shape_key(f) for k, f in fields.items() if f is not None}
        for key in FIELD_KEYS:
            sample = fields.get(key)
            show = sample is not None and getattr(flags, key)
            if self.dims == 3:
                self._update_surface(key, sample, show, shapes.get(key), applied, restyle)
            else:
                self._update_line(key, sample, show, shapes.get(key), applied, restyle)
        drawn = self._surface_shown if self.dims == 3 else self._lines_shown
        shown = [fields[k] for k in FIELD_KEYS if drawn.get(k)]
        self._update_reference(shown[0].d1 if shown else None)
        self._update_note(snap, bool(shown))
        self._update_arrows(snap, flags, fields, shapes.get("fused"))

    def _update_line(self, key: str, sample: FieldSample | None, show: bool,
                     shape: tuple | None, applied: bool, restyle: bool) -> None:
        """Field ``key``'s flat curve: its points and colour (only when the field's shape or
        the style changed: the decision rate); shown while the field exists and its toggle is on."""
        line = self.lines[key]
        if show:
            assert sample is not None
            if self._shapes.get(key) != shape or restyle:
                self._shapes[key] = shape  # type: ignore[assignment]
                thick, on, off = FIELD_STYLE[key]
                line.points = segments(outline_points(sample), on, off)
                line.colors = np.array(mode_color(sample.mode, applied=applied),
                                       dtype=np.uint8)  # viser casts arrays only
                if restyle:
                    line.thickness = thick if applied else thick * NOT_APPLIED_THICKNESS
        if self._lines_shown.get(key) != show:
            self._lines_shown[key] = show
            line.visible = show

    def _build_surfaces(self) -> None:
        """One mesh per field over its lattice's fixed triangles (:func:`sphere_faces`); an
        isotropic sphere of radius d1 = 2 until the first field is drawn."""
        for key in FIELD_KEYS:
            n = SURFACE_POINTS[key]
            wire = key != "fused"
            self.surfaces[key] = self.scene.add_mesh_simple(
                f"/overlay/surface_{key}", (sphere_directions(n) * 2.0 * FIELD_SCALE_M)
                .astype(np.float32), sphere_faces(n), color=COLOR_PASSIVE, wireframe=wire,
                opacity=SURFACE_OPACITY[key], side="front", flat_shading=False,
                cast_shadow=False, receive_shadow=False, visible=False)

    def _update_surface(self, key: str, sample: FieldSample | None, show: bool,
                        shape: tuple | None, applied: bool, restyle: bool) -> None:
        """Field ``key``'s surface: its vertices (only when the field's shape changed: the
        decision rate) and its mode's colour; shown while the field exists and its toggle is on."""
        mesh = self.surfaces[key]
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
        mesh = self.surfaces.get(key)
        if mesh is None:
            return None
        centre = np.asarray(self.frame.position, dtype=float)
        return centre + np.asarray(mesh.vertices, dtype=float)

    def _update_reference(self, d1: float | None) -> None:
        """The isotropic circle d = d1 (thin grey) under the curves; hidden with them."""
        if d1 is not None and d1 != self._ref_d1:
            self._ref_d1 = d1
            self.reference.points = segments(unit_circle(OUTLINE_POINTS) * d1 * FIELD_SCALE_M, 2, 2)
        if bool(self.reference.visible) != (d1 is not None):
            self.reference.visible = d1 is not None

    def _update_note(self, snap: Snapshot, shown: bool) -> None:
        """The "not applied" label just below the curve on the operator's screen (its −x
        side), only where the method may be shown."""
        text = not_applied_note(snap.method) if self.method_visible else ""
        show = shown and bool(text)
        if show and self.dims == 3:
            x_min = min(float(np.asarray(self.surfaces[k].vertices)[:, 0].min())
                        for k in FIELD_KEYS if self._surface_shown.get(k)) - 0.015
            if abs(x_min - float(self.note.position[0])) > 0.005:
                self.note.position = (x_min, 0.0, 0.0)
        elif show:
            pts = [self.lines[k].points for k in FIELD_KEYS if self._lines_shown.get(k)]
            x_min = min(float(p[:, :, 0].min()) for p in pts) - 0.015
            if abs(x_min - float(self.note.position[0])) > 0.005:
                self.note.position = (x_min, 0.0, 0.0)
        if text != self._note_text:
            self._note_text = text
            self.note.text = text
        if bool(self.note.visible) != show:
            self.note.visible = show

    def _update_arrows(self, snap: Snapshot, flags: OverlayFlags,
                       fields: dict[str, FieldSample | None], fused_shape: tuple | None) -> None:
        """v_r (green) wherever the fused curve is drawn; v_h (red, length d_h) only while the
        human gives a direction (the acting field, ``snap.fields``)."""
        fused = fields.get("fused")
        acting = snap.fields.get("fused")
        if self.dims == 3:
            speed = float(np.linalg.norm(snap.v_h))
        else:
            speed = math.hypot(float(snap.v_h[0]), float(snap.v_h[1]))
        show_r = flags.arrows and fused is not None
        show_h = show_r and acting is not None and speed > 1e-9
        key = None if fused is None else (fused_shape, show_h,
                                          None if acting is None else (acting.d_h, tuple(acting.v_h.tolist())))
        if show_r and key != self._arrow_key:  # the arrows change with the field (decision rate)
            assert fused is not None
            self._arrow_key = key
            tip = in_space(fused.v_r) * fused.d1 * FIELD_SCALE_M  # a direction
            self.arrows["v_r"].points = np.array([[[0.0, 0.0, 0.0], tip]])
            if show_h:
                assert acting is not None
                tip = in_space(acting.v_h) * acting.d_h * FIELD_SCALE_M  # on the curve/surface
                self.arrows["v_h"].points = np.array([[[0.0, 0.0, 0.0], tip]])
        for k, show in (("v_r", show_r), ("v_h", show_h)):
            if self._arrows_shown.get(k) != show:
                self._arrows_shown[k] = show
                self.arrows[k].visible = show

    def describe(self) -> dict[str, Any]:
        """The overlay's nodes as drawn now (for the API and the tests; keys in this order)."""
        return {
            "overlay": {k: {"visible": bool(h.visible), "segments": int(len(h.points)),
                            "color": [int(c) for c in np.asarray(h.colors).reshape(-1, 3)[0]],
                            "thickness": float(h.thickness)}
                        for k, h in self.lines.items()},
            "overlay_xyz": None if self.frame is None else [float(v) for v in self.frame.position],
            "note": None if self.note is None else {"text": self._note_text,
                                                    "visible": bool(self.note.visible)},
            "arrows": {k: bool(h.visible) for k, h in self.arrows.items()},
            "arrow_tips": {k: [float(v) for v in np.asarray(h.points)[0, 1]]
                           for k, h in self.arrows.items()},
            "dims": self.dims,
            # the 3-D overlay's surfaces (None until a 3-D snapshot came)
            "surface": {k: {"visible": bool(h.visible), "vertices": int(len(h.vertices)),
                            "faces": int(len(h.faces)), "color": [int(c) for c in h.color],
                            "opacity": float(h.opacity), "wireframe": bool(h.wireframe)}
                        for k, h in self.surfaces.items()} or None,
        }
