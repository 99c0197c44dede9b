"""Short garbage-collector pauses in the server process, so no tab's input or scene waits.

Python's cyclic collector stops every thread of a process while it scans. In the server, the
first session imports the heavy modules (MuJoCo, pinocchio, trimesh, the scene's meshes), whose
objects every full collection would scan again, holding the event loop, every publisher and
every input hop meanwhile: the tail of the input→state latency (figures in benchmarks/README.md).

:func:`settle_heap` runs once at start-up, before the server listens: it loads what every
session's scene needs (MuJoCo, the engine's modules, the Panda's meshes), collects, and moves
everything alive then into the collector's permanent generation (:func:`gc.freeze`). Later
collections scan only what sessions create. Frozen objects are still freed when their last
reference goes; only reference cycles among them would stay, and start-up makes none worth
counting.
"""

from __future__ import annotations

import gc
import logging
import time

log = logging.getLogger("iagf.app.web.heap")


#: Optional modules that viser's image encoder and imageio's Pillow plugin try to import on
#: *every* encoded image (``import cv2``, then ``pillow_heif`` twice): absent, each try walks
#: ``sys.path`` again, for every inset image of every tab. See :func:`remember_missing`.
PROBED_OPTIONAL_MODULES = ("cv2", "pillow_heif")


def remember_missing(names: tuple[str, ...] = PROBED_OPTIONAL_MODULES) -> list[str]:
    """Mark the modules of ``names`` that are not installed as missing in ``sys.modules``
    (``None``: Python then raises ImportError at once, without searching ``sys.path``), so
    code that probes for them on every call pays no search; installed ones are untouched.
    Returns the names marked."""
    import importlib.util
    import sys

    marked = []
    for name in names:
        if name in sys.modules:
            continue
        try:
            missing = importlib.util.find_spec(name) is None
        except (ImportError, ValueError):
            missing = True
        if missing:
            sys.modules[name] = None  # type: ignore[assignment]
            marked.append(name)
    return marked


def warm_session_modules() -> None:
    """Import and load, once per process, what the first session's scene would load lazily."""
    import mujoco  # noqa: F401  (the loop's model arrives pickled; drawing reads it)

    remember_missing()  # the inset's PNG encoder probes for them on every image

    import app.session.trial_engine  # noqa: F401  (the default engine factory and the desk's scene)
    from app.view.robot_visuals import panda_visuals

    panda_visuals()  # trimesh, COLLADA, the meshes as GLB (cached for every session)


def settle_heap() -> int:
    """:func:`warm_session_modules`, a full collection, then :func:`gc.freeze`; returns the
    number of objects frozen."""
    t0 = time.perf_counter()
    warm_session_modules()
    gc.collect()
    gc.freeze()
    n = gc.get_freeze_count()
    log.info("heap settled: %d objects frozen in %.2f s", n, time.perf_counter() - t0)
    return n
