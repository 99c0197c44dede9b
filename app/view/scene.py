"""One tab's 3-D scene of a session: the Panda, the desk, the items, the goals, the aids, the field.

Robot: the Panda's visual meshes (:mod:`app.view.robot_visuals`) under one frame per MuJoCo body,
named by the URDF link; each update sets the frames from the snapshot's ``body_pos`` /
``body_quat`` (body frame = URDF link frame). Desk and items: drawn from the MuJoCo model's own
geoms (:mod:`app.view.desk`), so the picture is the simulated scene; a layout switch redraws
them from the new model. Goals: a marker under each item, coloured by its posterior P(g) from
grey to green, and a label above it. Aids (:mod:`app.view.aids`): the drop line, the footprint,
the graspable item, the camera presets, the top-down inset. Field: :mod:`app.view.overlay`,
shown as the tab's :class:`app.view.flags.OverlayFlags` ask.

A tab whose browser draws WebGL in software gets a light scene instead
(:meth:`SceneView.use_software_lighting`): the Panda decimated, two lights, no shadows, no
environment map; same bodies, same poses. A view that must not name the method (a study
spectator with the method hidden) draws every method alike (``method_visible`` False).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from app.session.engine import Snapshot
from app.view.aids import CAMERA_PRESETS, GripperAids, apply_camera
from app.view.desk import add_item_geoms, add_static_geoms, half_height
from app.view.flags import OverlayFlags
from app.view.overlay import FieldOverlay
from app.view.pose import set_pose
from app.view.robot_visuals import light_panda_visuals, panda_visuals
from app.view.style import COLOR_GOAL_LOW, LABEL_Z, goal_color

#: A software-rendering client's two lights (:meth:`SceneView.use_software_lighting`):
#: (key directional, sky hemisphere) intensities, in place of the key (1.4), the sky (1.2) and
#: viser's default directional lights (3.0 from above, 0.4 from below). Criterion: the desk and
#: the arm's white shells about as bright as on a GPU page, the shells' shading still showing
#: their form (checked on screenshots).
SOFTWARE_LIGHTS = (4.0, 1.5)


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
        self.overlay = FieldOverlay(method_visible=method_visible)
        self._frames: dict[str, Any] = {}  # body name -> its frame node
        self._markers: list[Any] = []
        self._marker_colors: list[tuple[int, int, int] | None] = []
        self._labels: list[Any] = []
        self.aids: GripperAids | None = None  # built with the scene
        self._key_light: Any = None
        self._hemisphere: Any = None
        self.software_lighting = False  # use_software_lighting() was applied
        #: the arm's visual nodes: (link, triangles drawn, handle); the full meshes, or the
        #: light ones once use_software_lighting() swapped them
        self._visuals: list[tuple[str, int, Any]] = []
        self._goal_body: list[int] = []
        self._goal_half_h: list[float] = []  # item half heights [m] (3-D: markers at the item's base)
        self._static: list[Any] = []  # the world geoms' nodes (desk, shelves)
        self._last_snap: Snapshot | None = None
        self._item_nodes: list[Any] = []

    def use_software_lighting(self) -> bool:
        """Make the scene light for a browser that draws WebGL in software (no GPU); False
        (nothing changed) until the scene is built, True once done (idempotent).

        * No shadow maps and no environment map. Criterion: shadow passes redraw every mesh
          once more per light, and in software they and the environment map's lighting cost
          most of a frame (``benchmarks.frame_gaps``); the drop line and footprint
          (:mod:`app.view.aids`) still show where the gripper is.
        * Two lights instead of four: viser's default lights (two directional) are off, the
          key light and the sky take their share (:data:`SOFTWARE_LIGHTS`). Criterion: every
          lit pixel evaluates every light, and the desk fills most of the canvas.
        * The light Panda (:func:`app.view.robot_visuals.light_panda_visuals`) in place of the
          visual meshes: the same links under the same body frames (their poses are set as
          before), one mesh per link at under a fifth of the triangles.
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

    def body_positions(self) -> dict[str, list[float]]:
        """Each body's frame position [m] as sent to the client (world frame)."""
        return {name: [float(v) for v in h.position] for name, h in self._frames.items()}

    def build(self, snap: Snapshot) -> None:
        sc = self.client.scene
        sc.set_up_direction("+z")
        apply_camera(self.client, next(iter(CAMERA_PRESETS)))  # the operator's view
        self._hemisphere = sc.add_light_hemisphere(
            "/light/sky", sky_color=(255, 255, 255), ground_color=(90, 80, 70), intensity=1.2)
        self._key_light = sc.add_light_directional("/light/key", color=(255, 255, 255), intensity=1.4,
                                                   position=(0.5, -0.6, 1.6), cast_shadow=True)
        self._static = add_static_geoms(sc, self.model)
        for name, pos, quat in zip(snap.body_names, snap.body_pos, snap.body_quat):
            self._frames[name] = sc.add_frame(f"/world/{name}", show_axes=False,
                                              position=pos, wxyz=quat)
        self._swap_visuals([(v.link, v.triangles, v.glb, v.position, v.wxyz)
                            for v in panda_visuals()], "visual")
        self._item_nodes = add_item_geoms(sc, self.model, snap.body_names)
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
            self._goal_half_h.append(half_height(self.model, body))
        aids = GripperAids(self.client, model=self.model, body_names=snap.body_names)
        aids.build(snap)
        self.aids = aids  # published built: describe() on another thread never sees it half-made
        self.overlay.build(sc, snap)
        self.update(snap)

    def set_model(self, model: Any) -> None:
        """Draw another layout's desk: its world geoms (shelves) and its items' geoms, and the
        aids' item shapes (a layout switch: the session's loop built a new model)."""
        if model is self.model:
            return
        for h in (*self._static, *self._item_nodes):
            h.remove()
        self._static, self._item_nodes = [], []
        self.model = model
        sc = self.client.scene
        self._static = add_static_geoms(sc, model)
        if self._last_snap is not None:
            self._item_nodes = add_item_geoms(sc, model, self._last_snap.body_names)
            names = self._last_snap.body_names
            self._goal_half_h = [half_height(model, f"item_{g}") for g in self._last_snap.goals]
            if self.aids is not None:
                self.aids.set_model(model, body_names=names)

    def describe(self) -> dict[str, Any]:
        """Which nodes this client's scene holds (for the API and the tests)."""
        aids = self.aids
        return {
            "bodies": sorted(self._frames),
            **self.overlay.describe(),
            "static": sorted(h.name for h in self._static),
            "arm_triangles": self.arm_triangles(),  # per link, as drawn now
            "goals": len(self._markers),
            "goal_xy": [[float(v) for v in m.position[:2]] for m in self._markers],
            "aids": None if aids is None else {
                "footprint_xy": [float(v) for v in aids.footprint.position[:2]],
                "drop_z": float(aids.drop_line.points[0, 1, 2]),
                "graspable": aids.graspable,
                "highlight": bool(aids.highlight.visible),
                # the drawn ring's radius [m] about its node (what the browser draws)
                "highlight_radius": float(np.max(np.linalg.norm(
                    np.asarray(aids.highlight.points)[..., :2], axis=-1))),
            },
        }

    def update_aids(self, snap: Snapshot) -> None:
        """What every tab shows alike (free play and study, every method): the goal markers and
        labels at the items' current poses, and the gripper aids (:mod:`app.view.aids`). In 3-D the
        marker lies under the item where it stands (on a shelf too), its label above it."""
        dims3 = self.overlay.dims == 3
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
        """Draw ``snap``: the bodies' poses, the aids, the overlay, the goals' colours (and,
        with ``labels``, their posterior numbers and the ★ of g*)."""
        frames = self._frames
        for name, pos, quat in zip(snap.body_names, snap.body_pos.tolist(),
                                   snap.body_quat.tolist()):
            f = frames.get(name)
            if f is not None:
                set_pose(f, pos, quat)
        self._last_snap = snap
        dims = len(snap.x)
        if dims != self.overlay.dims:
            self.overlay.set_dims(dims)
        self.update_aids(snap)
        self.overlay.update(snap, self.flags)
        for i, marker in enumerate(self._markers):
            color = goal_color(snap.posterior[i])
            if self._marker_colors[i] != color:
                self._marker_colors[i] = color
                marker.color = color
        if labels:
            for i, label in enumerate(self._labels):
                star = " ★" if snap.g_star == i else ""
                label.text = f"{snap.goals[i]}  {snap.posterior[i]:.2f}{star}"
