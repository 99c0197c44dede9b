"""One free-play tab of a session: its scene and its researcher panel, drawn by its publisher.

:class:`SessionView` is the session's :class:`app.session.plan.View`: built once on the
session's publisher thread from the first snapshot, then updated with every snapshot (the
plots at their own rate). It composes :class:`app.view.scene.SceneView` and
:class:`app.view.panel.ResearcherPanel` over one :class:`app.view.flags.OverlayFlags` (the
panel's toggles, the scene's overlay), and follows a layout switch by drawing the new layout's
desk. Every update is one atomic viser batch, so a tab never shows half an update.
"""

from __future__ import annotations

import threading
from typing import Any

from app.session.engine import Snapshot
from app.view.flags import OverlayFlags
from app.view.panel import ResearcherPanel
from app.view.scene import SceneView


def first_snapshot(session: Any) -> Snapshot | None:
    """Wait (publisher thread) for the session's first snapshot; None if it ended first."""
    snap = None
    while snap is None and session.alive:
        snap = session.snapshot()
        if snap is None:
            threading.Event().wait(0.01)
    return snap


class SessionView:
    """Scene + researcher panel of one session (the session's :class:`app.session.plan.View`)."""

    def __init__(self, client: Any, session: Any) -> None:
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
            out["panel"] = self._panel.describe()
        return out

    def close(self) -> None:
        pass
