"""Setting a viser scene node's pose, sending only what moved.

:func:`set_pose` keeps the same node state and queues the same messages as viser's
``frame.position = …`` / ``frame.wxyz = …`` setters (``SetPositionMessage`` /
``SetOrientationMessage``, viser pinned in pyproject.toml), without their per-call casting and
``np.allclose``; it runs for every body of every tab at each publish. Invariant: a component
that moved by no more than :data:`POSE_TOL` is neither stored nor sent; a non-finite pose is
refused (ValueError) before it is stored (a position set before a refused orientation stays).
"""

from __future__ import annotations

import math
from typing import Any

from app.web import viser_wire  # the pose messages set_pose sends

#: Pose changes smaller than this are not sent [m, and unit-quaternion components].
POSE_TOL = 1e-7


def set_pose(frame: Any, position: list[float], wxyz: list[float] | None) -> int:
    """Set a viser scene node's position [m] (and orientation, a unit quaternion (w, x, y, z),
    unless None); return the number of messages queued (0, 1 or 2)."""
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
