"""The field overlay's geometry: pure functions from a field sample to points in metres.

Planar mode: the field's closed curve d(φ)·u(φ) of Eq. 2, in the overlay frame's plane (z = 0),
scaled by :data:`app.view.style.FIELD_SCALE_M` metres of drawing per unit of d, and cut into
line segments (solid, dashed, dotted). 3-D mode: the radial surface d(u)·u over the sphere of
directions u, its vertices the points of :func:`iagf.field.field_outline` on the Fibonacci
lattice of directions and its triangles that lattice's convex hull (the same for every field
with d ≥ 0, the surface being star-shaped about its centre). No scene, no state: the overlay
(:mod:`app.view.overlay`) draws what these return.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.view.style import FIELD_SCALE_M, OUTLINE_POINTS, SURFACE_POINTS
from iagf.field import FieldMode, FieldSample


def segments(loop: NDArray[np.float64], on: int, off: int = 0) -> NDArray[np.float64]:
    """Closed polyline (n, 3) -> line segments (m, 2, 3): ``on`` segments kept, ``off`` left out
    (off = 0: solid, m = n)."""
    nxt = np.roll(loop, -1, axis=0)
    seg = np.stack([loop, nxt], axis=1)
    if off <= 0:
        return seg.copy()
    keep = (np.arange(len(seg)) % (on + off)) < on
    return seg[keep].copy()


def unit_circle(n: int = OUTLINE_POINTS) -> NDArray[np.float64]:
    """The unit circle about the origin in the plane z = 0, as n points (n, 3) from φ = −π,
    counter-clockwise (times d1·scale: the isotropic field's curve d = d1)."""
    a = np.linspace(-np.pi, np.pi, n, endpoint=False)
    return np.column_stack([np.cos(a), np.sin(a), np.zeros(n)])


def outline_points(sample: FieldSample, *, n: int = OUTLINE_POINTS,
                   scale: float = FIELD_SCALE_M) -> NDArray[np.float64]:
    """The field's closed curve d(φ)·u(φ) in the plane, scaled to metres, as (n, 3) at z = 0
    (the overlay frame's plane, :data:`app.view.style.OVERLAY_Z` above the desk)."""
    pts = sample.outline(n) * scale
    return np.column_stack([pts[:, :2], np.zeros(len(pts))])


@functools.cache
def sphere_faces(n: int) -> NDArray[np.uint32]:
    """Triangles (F, 3) over the n directions of :func:`iagf.field.field_outline`'s 3-D lattice
    (their convex hull: the lattice is on the unit sphere, so every point is a hull vertex),
    wound counter-clockwise seen from outside. A radial surface d(u)·u with d ≥ 0 is star-shaped
    about its centre, so the same triangles mesh every field's surface. Computed once per n;
    the array is read-only."""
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
    """What decides a field's drawn outline (mode, lengths, v_r; a hybrid's parts and α): two
    samples with equal keys draw the same points."""
    return (sample.mode, sample.d1, sample.d2, tuple(sample.v_r.tolist()), sample.alpha,
            tuple(field_shape_key(c) for c in sample.components))


def in_space(v: Any) -> NDArray[np.float64]:
    """A planar direction (2,) in the overlay frame's plane (z = 0), a 3-D one (3,) as it is."""
    v = np.asarray(v, dtype=float)
    return v[:3].copy() if len(v) >= 3 else np.array([v[0], v[1], 0.0])
