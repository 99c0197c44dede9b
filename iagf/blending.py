"""Action blending (paper, Sec. "Action Blending").

    a_SA,t = (1 − β)·a_h,t + β·a_r,t,    a_r,t = Σ_g P_t(g)·π_g(s_t)

with the arbitration β modulated by the goal-prediction confidence C (the paper cites Jain &
Argall 2018). Our schedule is the linear arbitration of Dragan & Srinivasa (2013) driven by C:
β = 0 up to a confidence C0 and rising linearly to β_max at C = 1.

The actions are next end-effector positions of any one dimension: plane points (2,) in the
paper's protocol, 3-D points (3,) in the 3-D mode; the formulas are the same.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from iagf.control import all_finite, as_vector
from iagf.errors import IAGFError


def _unit_interval(name: str, value: float, *, open_right: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise IAGFError(f"{name} must be a number, got {value!r}") from exc
    hi_ok = v < 1.0 if open_right else v <= 1.0
    if not (math.isfinite(v) and 0.0 <= v and hi_ok):
        interval = "[0, 1)" if open_right else "[0, 1]"
        raise IAGFError(f"{name} must lie in {interval}, got {value!r}")
    return v


def blend(a_h: ArrayLike, a_r: ArrayLike, *, beta: float) -> NDArray[np.float64]:
    """a_SA = (1 − β)·a_h + β·a_r for same-shaped actions and β ∈ [0, 1]."""
    b = _unit_interval("beta", beta)
    h = as_vector("a_h", a_h)
    r = as_vector("a_r", a_r, h.shape[0])
    return (1.0 - b) * h + b * r


def beta_from_confidence(C: float, *, beta_max: float = 0.7, C0: float = 0.0) -> float:
    """β(C) = β_max · clip((C − C0)/(1 − C0), 0, 1).

    Args:
        C: prediction confidence P(g*) − P(second) ∈ [0, 1].
        beta_max: arbitration at full confidence ∈ [0, 1] (default 0.7, IAGFConfig.beta_max).
        C0: confidence below which the robot does not blend, ∈ [0, 1).
    """
    C = _unit_interval("C", C)
    beta_max = _unit_interval("beta_max", beta_max)
    C0 = _unit_interval("C0", C0, open_right=True)
    return beta_max * min(1.0, max(0.0, (C - C0) / (1.0 - C0)))


def robot_action(posterior: ArrayLike, actions: ArrayLike) -> NDArray[np.float64]:
    """a_r = Σ_g P(g)·a_g for a posterior (|G|,) and per-goal actions (|G|, dim)."""
    from iagf.inference import as_distribution

    p = as_distribution("posterior", posterior)
    a = np.asarray(actions, dtype=np.float64)
    if a.ndim != 2 or a.shape[0] != p.shape[0]:
        raise IAGFError(f"actions must have shape ({p.shape[0]}, dim), got {a.shape}")
    if not all_finite(a):
        raise IAGFError("actions must be finite")
    return p @ a
