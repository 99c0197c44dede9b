"""The analytic policy library: a straight line to each goal with a minimum-jerk speed profile.

For goal g at plane position p_g, with the end-effector at x and d = ‖p_g − x‖ [m]:

    a_g = x + min(τ·v(φ), d) · (p_g − x)/d            (next end-effector position [m])

The speed follows the minimum-jerk profile (Flash & Hogan 1985) along the line from where the
approach started, at distance d0 (set on the first call after :meth:`reset`, and raised if the
arm is moved further away):

    s(φ) = 10φ³ − 15φ⁴ + 6φ⁵,   ṡ(φ) = 30φ²(1 − φ)²,   progress p = 1 − d/d0 = s(φ)
    v(φ) = max(v_min, v_peak · ṡ(φ)/1.875)             [m/s]

so the peak speed v_peak is reached half way (ṡ(½) = 1.875). ṡ(0) = 0, so a feedback law that
follows the profile exactly would never start: ``v_min`` is the smallest speed it commands.
``min(·, d)`` makes the target stop at the goal rather than overshoot. τ is the action horizon
(``IAGFConfig.horizon``), the same look-ahead that turns a human velocity into a_h = x + τ·v_h.

The law is the same in the 3-D mode (``dims=3``): x and p_g are then 3-D positions [m] (p_g the
item's pre-grasp goal point) and the line runs through space.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from iagf.errors import IAGFError
from iagf.policies.observation import PolicyObservation, check_dims

_PHI = np.linspace(0.0, 1.0, 257)
_S = 10 * _PHI**3 - 15 * _PHI**4 + 6 * _PHI**5
_MJ_PEAK = 1.875  # max of ṡ(φ) = 30 φ² (1 − φ)², at φ = 1/2


def min_jerk_speed_shape(progress: NDArray[np.float64]) -> NDArray[np.float64]:
    """ṡ(φ)/1.875 ∈ [0, 1] at path progress ``s(φ) = progress`` ∈ [0, 1] (dimensionless)."""
    phi = np.interp(np.clip(progress, 0.0, 1.0), _S, _PHI)
    return 30.0 * phi**2 * (1.0 - phi) ** 2 / _MJ_PEAK


class AnalyticPolicies:
    """Straight-line minimum-jerk policies for every goal (see module docstring)."""

    def __init__(
        self,
        goals: tuple[str, ...] = ("A", "B", "C"),
        *,
        horizon: float = 0.1,
        v_peak: float = 0.2,
        v_min: float = 0.04,
        dims: int = 2,
    ) -> None:
        if not goals:
            raise IAGFError("AnalyticPolicies needs at least one goal")
        if not horizon > 0:
            raise IAGFError(f"horizon must be > 0 [s], got {horizon!r}")
        if not v_peak > 0:
            raise IAGFError(f"v_peak must be > 0 [m/s], got {v_peak!r}")
        if not 0 < v_min <= v_peak:
            raise IAGFError(f"v_min must lie in (0, v_peak={v_peak}] [m/s], got {v_min!r}")
        self.goals = tuple(goals)
        self.dims = check_dims(dims)
        self.horizon = float(horizon)
        self.v_peak = float(v_peak)
        self.v_min = float(v_min)
        self._d0: NDArray[np.float64] | None = None

    def reset(self) -> None:
        self._d0 = None

    def act(self, obs: PolicyObservation) -> NDArray[np.float64]:
        """a_g for every goal, shape (G, D) [m]."""
        if obs.items.shape[0] != len(self.goals):
            raise IAGFError(
                f"observation has {obs.items.shape[0]} items, policies have {len(self.goals)} goals"
            )
        if obs.x.shape[0] != self.dims:
            raise IAGFError(f"observation has dimension {obs.x.shape[0]}, the policies dims={self.dims}")
        delta = obs.items - obs.x[None, :]
        d = np.linalg.norm(delta, axis=1)
        self._d0 = d.copy() if self._d0 is None else np.maximum(self._d0, d)
        progress = 1.0 - d / np.maximum(self._d0, 1e-9)
        speed = np.maximum(self.v_min, self.v_peak * min_jerk_speed_shape(progress))
        step = np.minimum(self.horizon * speed, d)
        unit = delta / np.maximum(d, 1e-12)[:, None]
        return obs.x[None, :] + step[:, None] * unit
