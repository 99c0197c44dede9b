"""The paper's four objective metrics of one trial (Sec. "Dependent Measures").

All functions are pure and work on a trial's decision-step time series: times ``t`` [s]
(strictly increasing), end-effector positions ``x`` (N, 2) [m] in the desk plane, the human
and robot actions ``a_h``, ``a_r`` (N, 2) [m] (next positions, ``a = x + τ·v``) and the
manipulability ``m`` (N,) of each step.

* Task completion time [s]: ``t_grasp − t[0]``, time from task initiation to the successful
  grasp. ``nan`` when the trial ended without a grasp (timeout).
* Disagreement [−]: ``1 − mean_i cos(u_h,i, u_r,i)`` with the command vectors
  ``u_h = a_h − x`` and ``u_r = a_r − x`` (the commanded displacements, direction of v_h and
  v_r). The mean runs over the samples where both ``|u_h|`` and ``|u_r|`` exceed ``eps``
  (default 1e-6 m): a resting stick or a robot without a proposal has no direction, and counting
  them as either agreement or disagreement would bias the metric. Range [0, 2]: 0 = always the
  same direction, 1 = orthogonal on average, 2 = always opposite. ``nan`` if no sample has both.
* Alignment time [s]: time spent fine-tuning near the target before the grasp — the duration of
  the final uninterrupted stay of ``x`` within ``radius`` (default 0.05 m = 5 cm) of the final
  goal's position that ends at the grasp. Only the final stay counts, so an earlier pass by the
  same item (S3: A → B → A) is not alignment. 0 if ``x`` is outside the radius at the grasp;
  ``nan`` without a grasp. Sample i holds from ``t[i]`` to ``t[i+1]`` (zero-order hold).
* Minimum manipulability [−]: ``min m`` over the samples up to the grasp (the whole trial
  without one); lower values mean closer to a singular configuration.

3-D mode (beyond the paper): the same functions on (N, 3) series — positions and
actions in world axes (x, y, z), the goal its 3-D goal point (the item's pre-grasp point, see
:class:`iagf.trial.Trial3D`), m(q) the same 6-D Yoshikawa measure of the full TCP Jacobian. The
disagreement's cosines are then between 3-D command vectors and "near the target" is the ball
of :data:`ALIGNMENT_RADIUS` around the goal point (the planar metric's disc, one dimension up).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from iagf.control import all_finite
from iagf.errors import IAGFError

#: Default radius [m] of "near the target" for the alignment time: the Euclidean distance of x
#: from the goal in the trial's dimension — a disc in the plane, a ball around the 3-D goal point.
#: Criterion in 3-D: the planar radius unchanged, so that the planar and 3-D alignment times
#: measure the same final approach (the last 5 cm) and compare.
ALIGNMENT_RADIUS = 0.05
#: Command vectors shorter than this [m] carry no direction for the disagreement.
DIRECTION_EPS = 1e-6


def _array(name: str, value, shape: tuple) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise IAGFError(f"{name} must be numeric, got {type(value).__name__}") from None
    if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape)):
        raise IAGFError(f"{name} must have shape {shape} (None = any), got {a.shape}")
    if not all_finite(a):
        raise IAGFError(f"{name} must be finite")
    return a


def _times(t) -> np.ndarray:
    t = _array("t", t, (None,))
    if t.size == 0:
        raise IAGFError("t must hold at least one sample")
    if np.any(np.diff(t) <= 0):
        raise IAGFError("t must be strictly increasing")
    return t


def _check_grasp(t: np.ndarray, t_grasp) -> float | None:
    if t_grasp is None:
        return None
    if isinstance(t_grasp, bool) or not isinstance(t_grasp, (int, float)) or not math.isfinite(t_grasp):
        raise IAGFError(f"t_grasp must be a finite number or None, got {t_grasp!r}")
    if not t[0] <= t_grasp <= t[-1]:
        raise IAGFError(f"t_grasp must lie in [t[0], t[-1]] = [{t[0]}, {t[-1]}], got {t_grasp!r}")
    return float(t_grasp)


def task_completion_time(t, *, t_grasp: float | None) -> float:
    """``t_grasp − t[0]`` [s]; ``nan`` without a grasp."""
    t = _times(t)
    tg = _check_grasp(t, t_grasp)
    return math.nan if tg is None else tg - float(t[0])


def disagreement(u_h, u_r, *, eps: float = DIRECTION_EPS) -> float:
    """``1 − mean cos(u_h, u_r)`` over samples where both norms exceed ``eps`` [m]."""
    u_h = _array("u_h", u_h, (None, None))
    u_r = _array("u_r", u_r, u_h.shape)
    if not eps >= 0:
        raise IAGFError(f"eps must be >= 0, got {eps!r}")
    nh = np.linalg.norm(u_h, axis=1)
    nr = np.linalg.norm(u_r, axis=1)
    ok = (nh > eps) & (nr > eps)
    if not np.any(ok):
        return math.nan
    cos = np.sum(u_h[ok] * u_r[ok], axis=1) / (nh[ok] * nr[ok])
    return float(1.0 - np.mean(np.clip(cos, -1.0, 1.0)))


def alignment_time(t, x, goal_xy, *, t_grasp: float | None, radius: float = ALIGNMENT_RADIUS) -> float:
    """Duration [s] of the final stay within ``radius`` [m] of ``goal_xy`` that ends at the grasp."""
    t = _times(t)
    x = _array("x", x, (t.size, None))
    g = _array("goal_xy", goal_xy, (x.shape[1],))
    if not radius > 0 or not math.isfinite(radius):
        raise IAGFError(f"radius must be a finite number > 0 [m], got {radius!r}")
    tg = _check_grasp(t, t_grasp)
    if tg is None:
        return math.nan
    k = int(np.searchsorted(t, tg, side="right")) - 1  # sample holding at t_grasp
    near = np.linalg.norm(x[: k + 1] - g, axis=1) <= radius
    if not near[k]:
        return 0.0
    j = k
    while j > 0 and near[j - 1]:
        j -= 1
    return tg - float(t[j])


def min_manipulability(t, m, *, t_grasp: float | None) -> float:
    """``min m`` over the samples at or before the grasp (all samples without a grasp)."""
    t = _times(t)
    m = _array("m", m, (t.size,))
    tg = _check_grasp(t, t_grasp)
    k = t.size if tg is None else int(np.searchsorted(t, tg, side="right"))
    return float(np.min(m[:k]))


@dataclass(frozen=True)
class TrialMetrics:
    """The paper's four objective metrics of one trial (see module docstring)."""

    completion_time: float  # [s], nan without grasp
    disagreement: float  # [-], in [0, 2]
    alignment_time: float  # [s], nan without grasp
    min_manipulability: float  # [-]

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


METRIC_NAMES: tuple[str, ...] = ("completion_time", "disagreement", "alignment_time", "min_manipulability")


def trial_metrics(t, x, a_h, a_r, m, goal_xy, *, t_grasp: float | None,
                  radius: float = ALIGNMENT_RADIUS, eps: float = DIRECTION_EPS) -> TrialMetrics:
    """All four metrics from one trial's series; command vectors are ``a − x``.

    Disagreement uses the samples up to the grasp (the whole trial without one).
    """
    t = _times(t)
    x = _array("x", x, (t.size, None))
    a_h = _array("a_h", a_h, x.shape)
    a_r = _array("a_r", a_r, x.shape)
    tg = _check_grasp(t, t_grasp)
    k = t.size if tg is None else int(np.searchsorted(t, tg, side="right"))
    return TrialMetrics(
        completion_time=task_completion_time(t, t_grasp=tg),
        disagreement=disagreement(a_h[:k] - x[:k], a_r[:k] - x[:k], eps=eps),
        alignment_time=alignment_time(t, x, goal_xy, t_grasp=tg, radius=radius),
        min_manipulability=min_manipulability(t, m, t_grasp=tg),
    )


def sample_metrics(samples: Sequence, goal_xy, *, t_grasp: float | None,
                   radius: float = ALIGNMENT_RADIUS, eps: float = DIRECTION_EPS) -> TrialMetrics:
    """:func:`trial_metrics` of a trial's records: ``samples`` are its decision steps'
    :class:`iagf.trial.TrialSample` (any records with ``t``, ``x``, ``a_h``, ``a_r``, ``m``), in
    time order; ``goal_xy`` the final goal's position [m] (its 3-D goal point in a 3-D trial)."""
    return trial_metrics(
        np.array([s.t for s in samples]),
        np.array([s.x for s in samples]),
        np.array([s.a_h for s in samples]),
        np.array([s.a_r for s in samples]),
        np.array([s.m for s in samples]),
        goal_xy, t_grasp=t_grasp, radius=radius, eps=eps,
    )
