"""The desk, its shelves and the items, drawn from the MuJoCo model's own geoms.

The picture is the simulated scene: every world geom (body 0) that is a plane or a box becomes a
viser box (the desk plane 2 cm thick under its top; a layout's shelf, ``iagf.sim.scene.Shelf``),
and every geom of an ``item_*`` body a box, cylinder, sphere or capsule-long cylinder under the
item's body frame (``/world/item_X``, posed by the scene from the snapshot). Sizes are MuJoCo's
(half extents [m]); colours its ``geom_rgba`` as RGB 0-255. Plain functions over a viser scene
API and a model: they add nodes and return their handles, they keep no state.
"""

from __future__ import annotations

from typing import Any


def add_static_geoms(scene: Any, model: Any) -> list[Any]:
    """The model's world geoms as boxes: the desk plane (2 cm thick under its top) and the
    layout's box geoms (a shelf); their nodes, in geom order."""
    import mujoco

    m = model
    out = []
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
            out.append(scene.add_box(
                f"/static/{name}", color=color, dimensions=(2 * sx, 2 * sy, 0.02),
                position=pos, wxyz=m.geom_quat[g], cast_shadow=False, receive_shadow=True))
        elif m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
            out.append(scene.add_box(
                f"/static/{name}", color=color, dimensions=tuple(2 * m.geom_size[g][:3]),
                position=m.geom_pos[g], wxyz=m.geom_quat[g], cast_shadow=True,
                receive_shadow=True))
    return out


def add_item_geoms(scene: Any, model: Any, body_names: tuple[str, ...]) -> list[Any]:
    """The geoms of each ``item_*`` body among ``body_names`` under its body frame
    (``/world/<body>/geom<g>``, at the geom's pose in the body); their nodes."""
    import mujoco

    m = model
    out = []
    for name in body_names:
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
                h = scene.add_box(path, color=color, dimensions=tuple(2 * size[:3]), **kw)
            elif t == mujoco.mjtGeom.mjGEOM_CYLINDER:
                h = scene.add_cylinder(path, radius=float(size[0]), height=float(2 * size[1]),
                                       color=color, **kw)
            elif t in (mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_ELLIPSOID):
                h = scene.add_icosphere(path, radius=float(size[0]), color=color, **kw)
            elif t == mujoco.mjtGeom.mjGEOM_CAPSULE:
                h = scene.add_cylinder(path, radius=float(size[0]),
                                       height=float(2 * size[1] + 2 * size[0]), color=color, **kw)
            if h is not None:
                out.append(h)
    return out


def half_height(model: Any, body: str) -> float:
    """Half the height [m] of ``body``'s first geom (0 where there is none)."""
    import mujoco

    m = model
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
