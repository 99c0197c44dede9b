"""The study session's snapshot: what a participant's page is sent, the same under every method.

Blinding: every message to the participant's page (:meth:`StudySnapshot.to_json`, the input
socket's :meth:`StudySnapshot.input_feedback`) is the whitelist projection
:func:`app.session.engine.participant_state` of the snapshot, so it has the same fields with
the same meaning under NA, SA and IAGF-SA: the block's "Mode k" label instead of the method,
no field quantity (no ``resistance``), and a ``rumble`` that is 0 unless the study turns it on
for every method alike (:func:`motion_rumble`: the arm's motion and the participant's own
command only).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.session.engine import Snapshot, participant_state
from iagf.records import project


def motion_rumble(v_h: NDArray[np.float64], x_dot: NDArray[np.float64], live: bool) -> float:
    """A rumble strength in [0, 1] from the arm's motion and the participant's own command only:
    the share of the commanded speed ``|v_h|`` [m/s] the end-effector's velocity ``x_dot``
    [m/s] does not deliver along it, ``clip(1 − (x_dot · v_h) / |v_h|², 0, 1)``. The same rule
    under every method (it reads nothing of the field), so it tells the participant nothing
    their eyes do not; 0 without a live command."""
    speed2 = float(v_h @ v_h)
    if not live or speed2 < 1e-12:
        return 0.0
    return float(np.clip(1.0 - float(x_dot @ v_h) / speed2, 0.0, 1.0))


@dataclass(frozen=True, eq=False)
class StudySnapshot(Snapshot):
    """A study session's snapshot: what its page is sent is the same under every method.

    ``method`` stays the real method for the server's own use; the page is sent the mode
    label instead, and no field quantity (no ``resistance``). ``study`` is the public trial
    state; ``rumble_on``: the study's rumble setting (:func:`motion_rumble`, else 0).
    """

    mode_label: str = ""
    study: dict[str, Any] = field(default_factory=dict)
    rumble_on: bool = False

    def to_json(self) -> dict[str, Any]:
        return participant_state(self).to_json()

    def input_feedback(self, *, t_echo: float) -> dict[str, Any]:
        rumble = motion_rumble(self.v_h, self.x_dot, self.lease.live) if self.rumble_on else 0.0
        return participant_state(self, rumble=rumble).input_feedback(t_echo=t_echo)


def study_snapshot(trial: Any, names: tuple[str, ...], ids: Any, *, method: str, grasp: bool,
                   lease: Any, mode_label: str, study: dict[str, Any],
                   rumble_on: bool) -> StudySnapshot:
    """The snapshot of a study session's ``iagf.trial.Trial`` now (read on the loop thread).

    The trial's state (:attr:`iagf.trial.Trial.state`) projected by field name (t, x, x_dot,
    z, v_h, m, f_c, dims), plus the rendered bodies' poses (``names``/``ids``:
    :func:`app.session.trial_engine.rendered_bodies`) and the study's parts. The robot's
    inference is not shown to a participant, so the posterior is uniform, no goal is inferred,
    C = β = 0 and no events or outcome are carried, whatever the method.
    """
    from iagf.sim.scene import ITEM_NAMES

    st = trial.state  # (reads arm.x first: the kinematics below are of this state)
    d = trial.arm.data
    goals = tuple(ITEM_NAMES)
    return project(
        st, StudySnapshot, method=method, body_names=names,
        body_pos=d.xpos[ids].copy(), body_quat=d.xquat[ids].copy(), goals=goals,
        goal_pos=np.array([trial.goal_positions[g] for g in goals]),
        posterior=np.full(len(goals), 1.0 / len(goals)), g_star=None, C=0.0, beta=0.0,
        fields={"IntGF": None, "SinGF": None, "fused": st.field}, grasp=grasp, lease=lease,
        events=(), outcome=None, mode_label=mode_label, study=study, rumble_on=rumble_on)


__all__ = ["StudySnapshot", "motion_rumble", "study_snapshot"]
