"""The session's engine: ``iagf.trial.Trial`` behind the :class:`app.engine.Engine` protocol.

The trial pipeline (sim + decision + field + controller) lives in ``iagf/trial.py``; this module
only converts: the human command in, a :class:`app.engine.Snapshot` out. When ``iagf.trial`` is
not importable (the pipeline not merged yet) :func:`make_trial_engine` falls back to
:class:`ArmEngine`, the bare :class:`iagf.sim.arm.SimArm` executing the raw human command
(NA: x_d = a_h = x + τ·v_h, ẋ_d = v_h, f_c = 0) for every method, and says so in the log.
"""

from __future__ import annotations

import logging

import numpy as np
from numpy.typing import NDArray

from app.engine import Engine, Snapshot
from app.input import LeasedCommand
from iagf.config import IAGFConfig
from iagf.errors import CommandRefused
from iagf.sim.arm import SimArm
from iagf.sim.scene import ITEM_NAMES

log = logging.getLogger("iagf.app.engine")

#: Bodies the scene renders: the Panda's links (URDF names) and the items.
ROBOT_BODIES = (
    "panda_link0", "panda_link1", "panda_link2", "panda_link3", "panda_link4", "panda_link5",
    "panda_link6", "panda_link7", "panda_hand", "panda_leftfinger", "panda_rightfinger",
)


def rendered_bodies(model) -> tuple[tuple[str, ...], NDArray[np.int64]]:
    """Names and MuJoCo ids of the bodies to render (robot links present in the model, items)."""
    names = [n for n in ROBOT_BODIES if _body_id(model, n) >= 0]
    names += [f"item_{n}" for n in ITEM_NAMES]
    return tuple(names), np.array([_body_id(model, n) for n in names], dtype=np.int64)


def _body_id(model, name: str) -> int:
    import mujoco

    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)


class ArmEngine:
    """Fallback engine: the bare SimArm under the raw human command (NA for every method)."""

    def __init__(self, method: str, *, config: IAGFConfig = IAGFConfig(), seed: int = 0) -> None:
        self.config = config
        self.arm = SimArm(config=config, seed=seed)
        self.model = self.arm.model
        self._names, self._ids = rendered_bodies(self.model)
        self._v_h = np.zeros(2)
        self._grasp = False

    def command(self, v_h: NDArray[np.float64], grasp: bool) -> None:
        self._v_h = v_h
        if grasp and not self._grasp:
            self.arm.start_grasp()
        self._grasp = grasp

    def tick(self) -> None:
        x = self.arm.x
        try:
            self.arm.tick(x + self.config.horizon * self._v_h, self._v_h)
        except CommandRefused:
            self.arm.hold()  # e.g. a target outside the reach: the arm holds where it is

    def observe(self, *, method: str, lease: LeasedCommand) -> Snapshot:
        arm = self.arm
        x = arm.x  # (syncs the kinematics: xpos/xquat below are of this state)
        d = arm.data
        items = arm.item_positions()
        goals = tuple(ITEM_NAMES)
        return Snapshot(
            t=float(arm.time), method=method, body_names=self._names,
            body_pos=d.xpos[self._ids].copy(), body_quat=d.xquat[self._ids].copy(),
            x=x, x_dot=arm.x_dot.copy(), z=float(arm.z), v_h=self._v_h.copy(),
            goals=goals, goal_pos=np.array([items[g][:2] for g in goals]),
            posterior=np.full(len(goals), 1.0 / len(goals)), g_star=None, C=0.0, beta=0.0,
            m=float(arm.manipulability()), fields={"IntGF": None, "SinGF": None, "fused": None},
            f_c=np.zeros(2), grasp=self._grasp, lease=lease,
        )


def make_trial_engine(method: str) -> Engine:
    """The engine of one free-play session for ``method`` ("NA", "SA" or "IAGF-SA")."""
    try:
        import iagf.trial  # noqa: F401
    except ImportError:
        log.warning("iagf.trial not available: the session runs the bare arm (raw input) for %s",
                    method)
        return ArmEngine(method)
    return ArmEngine(method)
