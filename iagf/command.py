"""The human command as the pipeline receives it, whatever the device.

The operator moves the end-effector in the desk plane: the device's deflection in [−1, 1]²
scaled by the speed cap gives the commanded velocity v_h [m/s]; a_h = x + τ·v_h is the paper's
action in robot-state format (next end-effector position, τ = ``IAGFConfig.horizon``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from iagf.control import all_finite
from iagf.errors import CommandRefused


def _plane_pair(name: str, value: ArrayLike, what: str) -> NDArray[np.float64]:
    """``value`` as two finite floats, else :class:`CommandRefused` naming ``name``."""
    try:
        a = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise CommandRefused(f"{name} must be two numbers {what}, got {value!r}") from exc
    if a.shape != (2,):
        raise CommandRefused(f"{name} must have 2 components {what}, got shape {a.shape}")
    if not all_finite(a):
        raise CommandRefused(f"{name} must be finite, got {a.tolist()}")
    return a


@dataclass(frozen=True, eq=False)
class HumanCommand:
    """A human command: plane velocity ``v`` [m/s] and whether the grasp button is held."""

    v: NDArray[np.float64]
    grasp: bool = False

    @classmethod
    def from_velocity(cls, v: ArrayLike, *, grasp: bool = False, max_speed: float) -> "HumanCommand":
        """Validated command; refuses non-finite values and speeds above ``max_speed`` [m/s]."""
        a = _plane_pair("v", v, "[m/s] in the desk plane")
        speed = math.hypot(*a.tolist())
        if speed > max_speed * (1 + 1e-9):
            raise CommandRefused(f"|v| = {speed:.4g} m/s exceeds the speed cap {max_speed} m/s")
        if not isinstance(grasp, (bool, np.bool_)):
            raise CommandRefused(f"grasp must be a boolean, got {grasp!r}")
        a.setflags(write=False)
        return cls(v=a, grasp=bool(grasp))

    @classmethod
    def from_deflection(
        cls, deflection: ArrayLike, *, grasp: bool = False, max_speed: float
    ) -> "HumanCommand":
        """A device deflection in the unit disc (components in [−1, 1]) times ``max_speed``.

        A deflection whose norm exceeds 1 (a square stick's corner) is scaled back to the unit
        circle; components outside [−1, 1] or non-finite values are refused.
        """
        d = _plane_pair("deflection", deflection, "(device axes)")
        d0, d1 = d.tolist()
        if abs(d0) > 1.0 + 1e-9 or abs(d1) > 1.0 + 1e-9:
            raise CommandRefused(f"deflection components must lie in [-1, 1], got {d.tolist()}")
        n = math.hypot(d0, d1)
        if n > 1.0:
            d = d / n
        return cls.from_velocity(d * max_speed, grasp=grasp, max_speed=max_speed)

    @classmethod
    def zero(cls) -> "HumanCommand":
        v = np.zeros(2)
        v.setflags(write=False)
        return cls(v=v, grasp=False)
