"""The participant's 3-D scene in a study trial: the arm, the desk and the items — nothing else.

The same scene as free play (:class:`app.view.scene.SceneView`: the Panda's meshes, the desk, the
items from the MuJoCo model, the labels A, B, C), without what would tell the participant
about the method or the robot's inference: no field overlay (its nodes exist but never become
visible), no direction arrows, no posterior colours or numbers on the goals, no researcher
panel. Its only GUI is a short "how to steer" note (which also keeps viser's own server
controls — connection URL, scene tree — out of the participant's view); the trial's HUD is
HTML (``web_assets/study/study-live.js``). The switching line is never drawn anywhere.
"""

from __future__ import annotations

from typing import Any

from app.session.engine import Snapshot
from app.view.flags import OverlayFlags
from app.view.scene import SceneView
from app.view.session_view import first_snapshot


#: The participant's only GUI (the view is from behind the robot's base).
HOW_TO_STEER = """**How to steer**

- Push the stick (or the 3D mouse cap) **away from you** to move the gripper away from the
  robot's base; left and right move it sideways.
- Stop over the item and press **A** (gamepad) or the **left button** (3D mouse) to grasp.
- Use the device this block names; the other device and the keyboard do not move the arm
  here.
"""


class ParticipantScene(SceneView):
    """A :class:`SceneView` whose updates only move the bodies."""

    def __init__(self, client: Any, *, model: Any) -> None:
        super().__init__(client, model=model,
                         flags=OverlayFlags(IntGF=False, SinGF=False, fused=False, arrows=False))

    def update(self, snap: Snapshot, *, labels: bool = False) -> None:
        for name, pos, quat in zip(snap.body_names, snap.body_pos, snap.body_quat):
            f = self._frames.get(name)
            if f is not None:
                f.position = pos
                f.wxyz = quat
        self.update_aids(snap)  # drop line, footprint, graspable item, inset: alike for every method

    def describe(self) -> dict[str, Any]:
        out = super().describe()
        out["participant"] = True
        return out


class ParticipantView:
    """The study session's :class:`app.session.plan.View` (built and updated by its publisher)."""

    def __init__(self, client: Any, session: Any) -> None:
        self.client = client
        self.session = session
        self._scene: ParticipantScene | None = None

    def build(self) -> None:
        snap = first_snapshot(self.session)
        if snap is None:
            return
        with self.client.atomic():
            self.client.gui.configure_theme(control_layout="collapsible", control_width="small",
                                            show_logo=False, show_share_button=False,
                                            brand_color=(33, 78, 140))
            self.client.gui.add_markdown(HOW_TO_STEER)
            self._scene = ParticipantScene(self.client, model=self.session.engine_model())
            self._scene.build(snap)
        self.client.flush()

    def update(self, snap: Snapshot, *, plots: bool) -> None:
        if self._scene is None:
            return
        with self.client.atomic():
            self._scene.update(snap)
        self.client.flush()

    def use_software_lighting(self) -> bool:
        """:meth:`app.view.scene.SceneView.use_software_lighting` of the participant's scene: it
        depends on the participant's browser only, never on the method."""
        return self._scene is not None and self._scene.use_software_lighting()

    def describe(self) -> dict[str, Any]:
        scene = self._scene
        out: dict[str, Any] = {"built": scene is not None, "panel": False}
        if scene is not None:
            out.update(scene.describe())
        return out

    def close(self) -> None:
        pass
