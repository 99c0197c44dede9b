"""The human command as the pipeline receives it, whatever the device.

Planar mode (the paper's protocol, ``dims = 2``): the operator moves the end-effector in the
desk plane; the device's deflection in [−1, 1]² scaled by the speed cap gives the commanded
velocity v_h [m/s]. 3-D mode (``dims = 3``, beyond the paper): v_h has a vertical component
too, world axes (x, y, z) with z up. In both, the cap applies to the norm over all components,
and a_h = x + τ·v_h is the paper's action in robot-state format (next end-effector position,
τ = ``IAGFConfig.horizon``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from iagf.control import all_finite
from iagf.errors import CommandRefused

#: The command dimensions the pipeline knows: 2 (desk plane, the paper) and 3 (x, y, z).
DIMS = (2, 3)


def check_dims(dims: object) -> int:
    """``dims`` as 2 or 3, else :class:`CommandRefused` naming it."""
    if isinstance(dims, bool) or not isinstance(dims, (int, np.integer)) or int(dims) not in DIMS:
        raise CommandRefused(f"dims must be 2 (planar) or 3, got {dims!r}")
    return int(dims)


def _components(name: str, value: ArrayLike, what: str, dims: int | None) -> NDArray[np.float64]:
    """``value`` as 2 or 3 finite floats (exactly ``dims`` when given), else
    :class:`CommandRefused` naming ``name``."""
    try:
        a = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise CommandRefused(f"{name} must be 2 or 3 numbers {what}, got {value!r}") from exc
    if dims is None:
        if a.shape[0] not in DIMS:
            raise CommandRefused(f"{name} must have 2 or 3 components {what}, got shape {a.shape}")
    elif a.shape != (dims,):
        raise CommandRefused(f"{name} must have {dims} components {what}, got shape {a.shape}")
    if not all_finite(a):
        raise CommandRefused(f"{name} must be finite, got {a.tolist()}")
    return a


@dataclass(frozen=True, eq=False)
class HumanCommand:
    """A human command: velocity ``v`` [m/s] (2 components in the desk plane, or 3 with z up)
    and whether the grasp button is held."""

    v: NDArray[np.float64]
    grasp: bool = False

    @property
    def dims(self) -> int:
        """2 (planar command) or 3 (x, y, z)."""
        return int(self.v.shape[0])

    @classmethod
    def from_velocity(cls, v: ArrayLike, *, grasp: bool = False, max_speed: float,
                      dims: int | None = None) -> "HumanCommand":
        """Validated command; refuses non-finite values and speeds ‖v‖ (over all components)
        above ``max_speed`` [m/s]. ``v`` has 2 or 3 components (exactly ``dims`` if given)."""
        if dims is not None:
            dims = check_dims(dims)
        a = _components("v", v, "[m/s]", dims)
        speed = math.hypot(*a.tolist())
        if speed > max_speed * (1 + 1e-9):
            raise CommandRefused(f"|v| = {speed:.4g} m/s exceeds the speed cap {max_speed} m/s")
        if not isinstance(grasp, (bool, np.bool_)):
            raise CommandRefused(f"grasp must be a boolean, got {grasp!r}")
        a.setflags(write=False)
        return cls(v=a, grasp=bool(grasp))

    @classmethod
    def from_deflection(
        cls, deflection: ArrayLike, *, grasp: bool = False, max_speed: float, dims: int = 2
    ) -> "HumanCommand":
        """A device deflection in the unit ball (components in [−1, 1]) times ``max_speed``.

        ``dims`` components: 2 (a planar device, the default) or 3 (x, y, z up). A deflection
        whose norm exceeds 1 (a square stick's corner, or a planar stick and a vertical axis
        pushed together) is scaled back onto the unit sphere; components outside [−1, 1] or
        non-finite values are refused.
        """
        dims = check_dims(dims)
        d = _components("deflection", deflection, "(device axes)", dims)
        comps = d.tolist()
        if any(abs(c) > 1.0 + 1e-9 for c in comps):
            raise CommandRefused(f"deflection components must lie in [-1, 1], got {comps}")
        n = math.hypot(*comps)
        if n > 1.0:
            d = d / n
        return cls.from_velocity(d * max_speed, grasp=grasp, max_speed=max_speed)

    @classmethod
    def zero(cls, dims: int = 2) -> "HumanCommand":
        """No motion, grasp released, with ``dims`` components (2 or 3)."""
        v = np.zeros(check_dims(dims))
        v.setflags(write=False)
        return cls(v=v, grasp=False)
