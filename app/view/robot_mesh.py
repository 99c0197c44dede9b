"""A light Panda for browsers that draw WebGL in software: the visual meshes decimated.

A page without a GPU (SwiftShader, llvmpipe) draws every triangle of the 3-D scene on the CPU.
The Panda's visual meshes (``.dae`` of example-robot-data,
:func:`app.view.robot_visuals.panda_visuals`) are many parts of many triangles, whose vertex
work and overdraw a software renderer pays on every frame (``benchmarks.frame_gaps`` measures
it). This module makes, once per process, a light copy of each link's visual: its parts merged into one mesh per link (one draw call), each part's colour kept as
vertex colours, the surface simplified by vertex clustering with quadric placement
(Lindstrom 2000, "Out-of-core simplification of large polygonal models"), and smooth normals
that keep creases (corners whose faces turn by more than :data:`CREASE_DEG` get their own
normal). Poses are unchanged: the light link is drawn under the same frame, at the same
offset, as the full one.

Vertex clustering: space is cut into cubes of edge ``cell``; all vertices of one part that fall
in one cube become one vertex, placed where the sum of squared distances to the planes of the
faces around it is least (its quadric), pulled toward the cube's mean where that is ill-posed
(a flat or singly-curved patch), and never outside the cube's neighbourhood. Triangles whose
corners fall in fewer than three cubes vanish. Parts are clustered separately, so colours do
not bleed.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

#: Edge [m] of the clustering cubes for a software client's Panda. Criterion: the link shells
#: (radii 4–7 cm) keep their outline to within a few millimetres and the arm reads as a Panda
#: from the operator's camera at ~1.5 m, at under a fifth of the visual meshes' triangles.
SOFTWARE_CELL_M = 0.008
#: Faces that meet at a vertex at more than this angle [deg] keep separate normals there
#: (an edge of the base, the flange) instead of being shaded as one smooth surface.
CREASE_DEG = 40.0
#: Share of a cluster quadric's mean eigenvalue added toward the cluster's mean position: the
#: regularisation that keeps a flat patch's vertex at its mean (criterion: a plane has a
#: rank-1 quadric, so any point on it is optimal; the mean keeps the triangles even).
QUADRIC_REGULARISATION = 1e-3


@dataclass(frozen=True)
class Part:
    """One coloured piece of a link's mesh, in the link visual's frame [m]."""

    vertices: NDArray[np.float64]  # (V, 3)
    faces: NDArray[np.int64]  # (F, 3), counter-clockwise seen from outside
    rgba: tuple[int, int, int, int]  # 0-255


@dataclass(frozen=True)
class LightMesh:
    """A decimated link mesh: GLB bytes and its triangle counts."""

    glb: bytes
    triangles: int  # after decimation
    full_triangles: int  # of the parts it was made from


def glb_parts(glb: bytes) -> list[Part]:
    """The parts of a GLB scene, their node transforms applied, with their base colours."""
    import trimesh

    scene = trimesh.load(io.BytesIO(glb), file_type="glb", force="scene")
    out = []
    for node in scene.graph.nodes_geometry:
        transform, name = scene.graph[node]
        geom = scene.geometry[name]
        if not isinstance(geom, trimesh.Trimesh) or len(geom.faces) == 0:
            continue
        rgba = (255, 255, 255, 255)
        mat = getattr(geom.visual, "material", None)
        color = getattr(mat, "baseColorFactor", None)
        if color is not None:
            rgba = tuple(int(c) for c in np.asarray(color).ravel()[:4])  # type: ignore[assignment]
        out.append(Part(trimesh.transform_points(geom.vertices, transform).astype(np.float64),
                        np.asarray(geom.faces, dtype=np.int64), rgba))  # type: ignore[arg-type]
    return out


def cluster_decimate(vertices: NDArray[np.float64], faces: NDArray[np.int64], cell: float
                     ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Vertex clustering with quadric placement (see the module docstring).

    ``vertices`` (V, 3) [m], ``faces`` (F, 3) indices; returns the simplified (V', 3) and
    (F', 3), F' ≤ F, with no degenerate or repeated triangle and only used vertices; the
    winding of every kept triangle is its original one.
    """
    if not (math.isfinite(cell) and cell > 0):
        raise ValueError(f"cell must be a positive length [m], got {cell!r}")
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"vertices must be (V, 3) and faces (F, 3), got {v.shape} and {f.shape}")
    if len(f) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    key = np.floor(v / cell).astype(np.int64)
    _, cl = np.unique(key, axis=0, return_inverse=True)
    cl = cl.ravel()
    n = int(cl.max()) + 1
    counts = np.bincount(cl, minlength=n).astype(np.float64)
    mean = np.zeros((n, 3))
    np.add.at(mean, cl, v)
    mean /= counts[:, None]
    # face planes n·x + d = 0, area-weighted quadrics summed into the clusters of their corners
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    cross = np.cross(b - a, c - a)
    dbl_area = np.linalg.norm(cross, axis=1)
    ok = dbl_area > 0
    nrm = np.zeros_like(cross)
    nrm[ok] = cross[ok] / dbl_area[ok, None]
    d = -np.einsum("ij,ij->i", nrm, a)
    w = 0.5 * dbl_area
    qa = w[:, None, None] * nrm[:, :, None] * nrm[:, None, :]  # (F, 3, 3)
    qb = (w * d)[:, None] * nrm  # (F, 3)
    A = np.zeros((n, 3, 3))
    B = np.zeros((n, 3))
    for k in range(3):
        np.add.at(A, cl[f[:, k]], qa)
        np.add.at(B, cl[f[:, k]], qb)
    lam = QUADRIC_REGULARISATION * np.trace(A, axis1=1, axis2=2) / 3.0 + 1e-18
    A_reg = A + lam[:, None, None] * np.eye(3)
    rhs = -B + lam[:, None] * mean
    pos = np.linalg.solve(A_reg, rhs[:, :, None])[:, :, 0]
    far = np.linalg.norm(pos - mean, axis=1) > cell  # never outside the cube's neighbourhood
    pos[far] = mean[far]
    nf = cl[f]
    keep = (nf[:, 0] != nf[:, 1]) & (nf[:, 1] != nf[:, 2]) & (nf[:, 0] != nf[:, 2])
    nf = nf[keep]
    _, first = np.unique(np.sort(nf, axis=1), axis=0, return_index=True)
    nf = nf[np.sort(first)]
    used = np.unique(nf)
    remap = np.full(n, -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return pos[used], remap[nf]


def crease_normals(vertices: NDArray[np.float64], faces: NDArray[np.int64],
                   crease_deg: float = CREASE_DEG
                   ) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64],
                              NDArray[np.int64]]:
    """Per-corner smooth normals that keep creases, as a mesh three.js can draw.

    A corner's normal is the area-weighted mean of the normals of the faces at its vertex
    that turn by at most ``crease_deg`` from its own face. Corners of one vertex with the same
    normal share one output vertex. Returns ``(vertices', faces', normals', source)``: unit
    normals (V', 3) and, per output vertex, the input vertex it copies.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    cross = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])  # |cross| = 2 area
    length = np.linalg.norm(cross, axis=1)
    unit = cross / np.maximum(length, 1e-300)[:, None]
    corner_v = f.ravel()
    corner_f = np.repeat(np.arange(len(f)), 3)
    order = np.argsort(corner_v, kind="stable")
    starts = np.flatnonzero(np.r_[True, corner_v[order][1:] != corner_v[order][:-1]])
    ends = np.r_[starts[1:], len(order)]
    cos_crease = math.cos(math.radians(crease_deg))
    normal = np.zeros((len(corner_v), 3))
    for s, e in zip(starts.tolist(), ends.tolist()):
        idx = order[s:e]
        fs = corner_f[idx]
        u = unit[fs]
        near = (u @ u.T) >= cos_crease  # (k, k): which faces smooth into which corner
        normal[idx] = near.astype(np.float64) @ cross[fs]  # area-weighted (|cross| = 2 area)
    normal /= np.maximum(np.linalg.norm(normal, axis=1), 1e-300)[:, None]
    q = np.round(normal * 1e4).astype(np.int64)
    _, first, inverse = np.unique(np.column_stack([corner_v, q]), axis=0, return_index=True,
                                  return_inverse=True)
    source = corner_v[first]
    return v[source], inverse.ravel().reshape(-1, 3), normal[first], source


def light_glb(parts: list[Part], *, cell: float = SOFTWARE_CELL_M,
              crease_deg: float = CREASE_DEG) -> LightMesh:
    """The parts decimated (:func:`cluster_decimate`, each part alone), merged into one mesh
    with vertex colours and crease normals (:func:`crease_normals`), as GLB (one primitive:
    one draw call; matte like the source: metallic 0, roughness 1)."""
    import trimesh

    verts, faces, colors = [], [], []
    offset = 0
    full = 0
    for p in parts:
        full += len(p.faces)
        pv, pf = cluster_decimate(p.vertices, p.faces, cell)
        if len(pf) == 0:
            continue
        verts.append(pv)
        faces.append(pf + offset)
        colors.append(np.tile(np.array(p.rgba, dtype=np.uint8), (len(pv), 1)))
        offset += len(pv)
    if not faces:
        raise ValueError("nothing left of the mesh after decimation (cell too large?)")
    v = np.concatenate(verts)
    f = np.concatenate(faces)
    col = np.concatenate(colors)
    v2, f2, n2, src = crease_normals(v, f, crease_deg)
    mesh = trimesh.Trimesh(vertices=v2, faces=f2, vertex_normals=n2, process=False)
    mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=col[src])
    glb = trimesh.Scene(mesh).export(file_type="glb", include_normals=True,
                                     tree_postprocessor=_matte)
    return LightMesh(glb=glb, triangles=int(len(f2)), full_triangles=int(full))


def _matte(tree: dict) -> None:
    """Give every primitive one matte material (glTF's default one is fully metallic, which
    draws black without an environment map): white base colour times the vertex colours,
    metallic 0, roughness 1, as the source meshes' materials."""
    tree["materials"] = [{"pbrMetallicRoughness": {"baseColorFactor": [1.0, 1.0, 1.0, 1.0],
                                                   "metallicFactor": 0.0, "roughnessFactor": 1.0}}]
    for mesh in tree.get("meshes", []):
        for prim in mesh.get("primitives", []):
            prim["material"] = 0


def glb_triangles(glb: bytes) -> int:
    """Triangles a GLB scene draws (every instance of every mesh)."""
    import trimesh

    scene = trimesh.load(io.BytesIO(glb), file_type="glb", force="scene")
    return sum(len(scene.geometry[name].faces) for node in scene.graph.nodes_geometry
               for _, name in [scene.graph[node]])
