"""The 3-D trial (beyond the paper): the shell of :mod:`iagf.trial.shell` on 3-vectors.

``Trial(TrialSpec(..., dims=3))`` builds a :class:`Trial3D`. Every plane vector of the planar
trial becomes a world vector (x, y, z) [m, m/s, N] with z up: the TCP position x =
``SimArm.position``, ẋ, v_h, a_h, a_g, a_r, a_SA, x_d, ẋ_d, f_c, v_r,I, v_r,S and ∇_x m; the
posterior is unchanged. The tool orientation stays held (pointing down). The pieces and the
tick are the planar trial's; what differs are the hooks below:

* Eq. 1 acts on x, y and z (``SimArm._tick_xyz``): M, K, D of :class:`iagf.config.IAGFConfig`
  per axis, and the field's f_c on all three axes.
* The decision loop is the 3-D one (``load_decision(policy, config, dims=3)``); the goal of an
  item, in the policies' observations, the switching planes, :attr:`Trial3D.goal_positions`
  (the simulated operator's view) and the metrics, is its pre-grasp point
  (``SimArm.goal_points``: item centre x, y; item top + the approach height), where it stands now.
* v_r,S is sign(Δm)·Δx over consecutive decision steps in 3-D and, where undefined, the full
  ∇_x m (3,) direction (:data:`SINGULARITY_GRADIENT`).
* x_d is kept inside the workspace *volume* (:data:`iagf.trial.workspace.WORKSPACE_CLAMP`).
* Switch prompts: the same rule, with the switching line a plane (normal along origin → goal
  point in 3-D); the first origin is the layout's 3-D start (start_xy, plane_z).
* The grasp primitive starts from the current height (``SimArm.start_grasp``); the metrics'
  alignment radius is a ball around the goal point (:data:`iagf.metrics.ALIGNMENT_RADIUS`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from iagf.policies.observation import PolicyObservation
from iagf.scenarios import GOALS
from iagf.trial.shell import TRIAL_OF_DIMS, Trial
from iagf.trial.workspace import ReachBall, VolumeWorkspace

SINGULARITY_GRADIENT = "full"
"""Where sign(Δm)·Δx is undefined, v_r,S is the direction of the full ∇_x m (3,) (the planar trial
projects it on the desk plane). Criterion: in 3-D the field acts on all three axes, so the
direction of steepest manipulability ascent is the one to guide along."""


def _norm(v) -> float:
    """‖v‖ of a 3-vector [same unit as v]."""
    return math.sqrt(float(v[0]) ** 2 + float(v[1]) ** 2 + float(v[2]) ** 2)


class Trial3D(Trial):
    """One 3-D trial of a :class:`~iagf.trial.spec.TrialSpec` with ``dims == 3`` (module docstring).

    Same interface as :class:`~iagf.trial.shell.Trial`; vectors are (3,). Not thread-safe.
    """

    dims = 3
    _command_shape = "a 3-D trial takes a 3-component command (x, y, z)"

    def _make_workspace(self) -> VolumeWorkspace:
        lay = self.arm.layout
        reach = float(lay.reach)
        return VolumeWorkspace(tuple(float(v) for v in lay.workspace_volume), reach,
                               ReachBall.of_arm(self.arm, reach))

    def _first_line_origin(self) -> NDArray[np.float64]:
        return np.asarray(self.arm.layout.start, dtype=float).copy()  # (start_xy, plane_z)

    def _position(self) -> NDArray[np.float64]:
        return self.arm.position

    def _velocity(self) -> NDArray[np.float64]:
        return self.arm.velocity

    def _height(self, x) -> float:
        return float(x[2])

    def _decision_inputs(self, gripper: float) -> tuple:
        """The planar hook's five on 3-vectors: x, m(q), ẋ, the (checked) observation and the goal points."""
        x = self.arm.position
        m = self.arm.manipulability()  # m(q), then ẋ on the same Jacobian
        x_dot = self.arm._velocity_of_jacobian()
        points = self.arm.goal_points()  # live: an item nudged is assisted where it stands now
        items = np.array([points[g] for g in GOALS], dtype=float)
        return x, m, x_dot, PolicyObservation.make(x, float(x[2]), gripper, items), items

    @staticmethod
    def _length(v) -> float:
        """‖v‖ of a 3-vector [same unit as v]."""
        return _norm(v)

    _command_speed = _length

    @property
    def goal_positions(self) -> dict[str, NDArray[np.float64]]:
        """Every item's current 3-D goal point [m] (its pre-grasp point, where it stands now):
        what the policies, the switching planes and the simulated operator see."""
        return {g: np.asarray(p, dtype=float).copy() for g, p in self.arm.goal_points().items()}


TRIAL_OF_DIMS[Trial3D.dims] = Trial3D
