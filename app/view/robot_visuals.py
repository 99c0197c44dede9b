"""The Panda's visual meshes as a viser scene draws them: one GLB per URDF link visual.

The meshes are the ``.dae`` files of example-robot-data (loaded with trimesh + pycollada, sent
as GLB), each at its URDF visual origin in its link's frame; the scene puts them under one frame
per MuJoCo body, named by the URDF link (body frame = URDF link frame), so the poses come from
``data.xpos`` / ``data.xquat`` alone. :func:`light_panda_visuals` is the same set decimated for a
browser that draws WebGL in software (:mod:`app.view.robot_mesh`): the same links at the same
poses, one mesh per link visual. Both are made once per process and never change.
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Any

import numpy as np

from iagf.robot.model import panda_urdf_path, visual_mesh_path


@dataclass(frozen=True)
class LinkVisual:
    """One visual mesh of a URDF link: GLB bytes and its pose in the link frame (position [m],
    unit quaternion (w, x, y, z))."""

    link: str
    glb: bytes
    position: tuple[float, float, float]
    wxyz: tuple[float, float, float, float]
    triangles: int = 0  # the mesh's triangles (every instance of its parts)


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


def _rpy_to_wxyz(r: float, p: float, y: float) -> tuple[float, float, float, float]:
    """URDF roll-pitch-yaw [rad] (fixed axes x, y, z) as a unit quaternion (w, x, y, z)."""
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


@functools.cache
def light_panda_visuals() -> tuple[LightVisual, ...]:
    """:func:`panda_visuals`, each decimated by :func:`app.view.robot_mesh.light_glb` (made once
    per process, at the first software-rendering client)."""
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
