"""Robot decision: the per-goal policies π_g and the command encoder of goal inference.

Paper, Sec. "Implementation Details" / "Robot Decision": a library of policies
``π_g : o_t ↦ a_{g,t}``, one per goal g, whose actions are the next end-effector position (the
robot-state format). Two interchangeable implementations share :class:`GoalPolicies`:

- :mod:`iagf.policies.act` — the learned ACT policies (the paper's method, default);
- :mod:`iagf.policies.analytic` — a straight line with a minimum-jerk speed profile (ablations,
  quick tests).

:mod:`iagf.policies.encoder` holds the 3-layer MLP command encoder behind ``sim_enc``.

Both libraries and the encoder exist for the planar protocol (``dims=2``, the default) and the
3-D mode (``dims=3``: 3-D positions, goal points and actions; weights ``act3`` and
``encoder3``, :func:`iagf.policies.store.weights_available`).
"""

from iagf.policies.observation import GoalPolicies, PolicyObservation

__all__ = ["GoalPolicies", "PolicyObservation"]
