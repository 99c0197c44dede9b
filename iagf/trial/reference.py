"""The reference of Eq. 1: the decision step's commanded velocity ẋ_d and position x_d, and
what each 1 ms tick makes of them (:class:`iagf.config.Reference`), kept inside the workspace.

At decision step k (time t_k, end-effector at x_k, decision period T):

* ẋ_d = 0 while idle (‖v_h‖ < min_speed, or a grasp running), v_h in NA (no blending), and the
  blended velocity (a_SA − x_k)/τ otherwise; capped at ``max_speed`` [m/s] along its direction
  (:func:`commanded_velocity`).
* x_d = x_k + τ·ẋ_d moved into the workspace; with ``Reference.HELD`` ẋ_d is then
  (x_d − x_k)/τ, consistent with the clamped x_d (:func:`plan_reference`).

Per tick (time t, measured position x), :func:`tick_reference`: HELD x_d as planned, PATH
x_k + (t − t_k)·ẋ_d, REANCHORED x + τ·ẋ_d; a tick's x_d outside the workspace is moved to its
edge and ẋ_d = (x_d − x)/τ (so the arm slides along it). Units: [m], [m/s], [s]; points are
float tuples of the trial's dims (2 or 3).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from iagf.config import Reference
from iagf.records import record

#: A workspace clamp: a point (float tuple) [m] → the nearest point inside (the same floats if inside).
Clamp = Callable[[tuple[float, ...]], tuple[float, ...]]


def commanded_velocity(v_h: tuple[float, ...], a_SA: tuple[float, ...], x: tuple[float, ...], *,
                       blends: bool, idle: bool, horizon: float, max_speed: float,
                       norm: Callable[[tuple[float, ...]], float]) -> tuple[float, ...]:
    """ẋ_d [m/s] of one decision step (float tuple): 0 if ``idle``, v_h without blending (NA),
    else (a_SA − x)/τ with τ = ``horizon`` [s]; scaled down to ``max_speed`` where ``norm`` of
    it exceeds it. v_h [m/s], a_SA and x [m]: sequences of floats of the trial's dims."""
    if idle:
        xd_dot = (0.0,) * len(x)
    elif not blends:
        xd_dot = tuple([float(c) for c in v_h])
    else:
        xd_dot = tuple([(a - b) / horizon for a, b in zip(a_SA, x)])
    s = norm(xd_dot)
    if s > max_speed:
        f = max_speed / s
        xd_dot = tuple([c * f for c in xd_dot])
    return xd_dot


@dataclass(frozen=True)
class ReferencePlan:
    """What one decision step fixes of the reference: ``anchor`` x_k [m], ``xd_dot`` ẋ_d [m/s]
    (for HELD consistent with ``held``), ``held`` the clamped x_k + τ·ẋ_d [m], and ``held_tick``
    the workspace clamp of ``held`` where it moves it again (None: it does not), the same on every
    tick of the step. ``constant``: (x_d, ẋ_d) where every tick of the step applies the same
    (HELD with ``held_tick`` None: what :func:`tick_reference` returns then), else None. Float
    tuples of the trial's dims."""

    anchor: tuple[float, ...]
    xd_dot: tuple[float, ...]
    held: tuple[float, ...]
    held_tick: tuple[float, ...] | None
    constant: tuple[tuple[float, ...], tuple[float, ...]] | None = None


def plan_reference(x: tuple[float, ...], xd_dot: tuple[float, ...], *, mode: Reference,
                   horizon: float, clamp: Clamp) -> ReferencePlan:
    """The :class:`ReferencePlan` of a decision step at x_k = ``x`` [m] with ẋ_d = ``xd_dot``
    [m/s]: x_d = clamp(x_k + τ·ẋ_d); for ``Reference.HELD`` ẋ_d becomes (x_d − x_k)/τ."""
    h = horizon
    target = tuple([a + h * s for a, s in zip(x, xd_dot)])
    held = clamp(target)
    if mode is Reference.HELD:
        xd_dot = tuple([(r - a) / h for r, a in zip(held, x)])
    # the clamp of the held x_d, once per step: where the first clamp left the point as it was,
    # the second is the same call on the same floats, so it is not made again
    again = held if held == target else clamp(held)
    held_tick = None if again == held else again
    constant = (held, xd_dot) if mode is Reference.HELD and held_tick is None else None
    return record(ReferencePlan, anchor=x, xd_dot=xd_dot, held=held, held_tick=held_tick, constant=constant)


def tick_reference(plan: ReferencePlan, x: tuple[float, ...], *, mode: Reference, elapsed: float,
                   horizon: float, clamp: Clamp) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(x_d [m], ẋ_d [m/s]) applied on a tick at measured position ``x`` [m], ``elapsed`` [s]
    after the decision step (module docstring); x_d inside the workspace."""
    h = horizon
    s = plan.xd_dot
    if mode is Reference.HELD:
        moved = plan.held_tick  # the held x_d's clamp, computed once per decision step
        if moved is None:
            return plan.held, s
        return moved, tuple([(r - xi) / h for r, xi in zip(moved, x)])
    if mode is Reference.PATH:
        r = tuple([a + elapsed * si for a, si in zip(plan.anchor, s)])
    else:
        r = tuple([xi + h * si for xi, si in zip(x, s)])
    c = clamp(r)
    if c != r:
        return c, tuple([(ci - xi) / h for ci, xi in zip(c, x)])
    return r, s
