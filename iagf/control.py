"""Cartesian impedance law, the paper's Eq. 1.

    ẍ_d,t = M⁻¹ ( K (x_d,t − x_t) + D (ẋ_d,t − ẋ_t) + f_c,t )

x, ẋ are the end-effector's position [m] and velocity [m/s] in the task space of dimension m
(the desk plane, m = 2, in this product); x_d = a_SA and ẋ_d come from action blending; M [kg],
K [N/m] and D [N·s/m] are the inertia, stiffness and damping matrices; f_c [N] is the IAGF
guidance force (zero in NA and SA). The result is the commanded acceleration [m/s²].
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from iagf.errors import IAGFError


def as_vector(name: str, value: ArrayLike, dim: int | None = None) -> NDArray[np.float64]:
    """``value`` as a finite 1-D float vector, else :class:`IAGFError` naming ``name``."""
    try:
        v = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise IAGFError(f"{name} must be a numeric vector, got {value!r}") from exc
    if v.ndim != 1 or v.size == 0:
        raise IAGFError(f"{name} must be a non-empty 1-D vector, got shape {v.shape}")
    if dim is not None and v.shape[0] != dim:
        raise IAGFError(f"{name} must have dimension {dim}, got {v.shape[0]}")
    if not all_finite(v):
        raise IAGFError(f"{name} must be finite, got {v.tolist()}")
    return v


def all_finite(a: NDArray[np.float64]) -> bool:
    """Whether every entry is finite (up to 16 entries — the paper's vectors are 2–3 long — by a
    Python loop, which is cheaper there than numpy's ufunc + reduction; larger arrays by numpy)."""
    if a.size <= 16:
        return all(map(math.isfinite, a.ravel().tolist()))
    return bool(np.isfinite(a).all())


def as_matrix(name: str, value: ArrayLike, dim: int) -> NDArray[np.float64]:
    """A scalar, a diagonal vector or a (dim, dim) matrix as a finite (dim, dim) matrix."""
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise IAGFError(f"{name} must be a number, vector or matrix, got {value!r}") from exc
    if a.ndim == 0:
        a = np.eye(dim) * float(a)
    elif a.ndim == 1:
        if a.shape[0] != dim:
            raise IAGFError(f"{name} as a diagonal must have {dim} entries, got {a.shape[0]}")
        a = np.diag(a)
    elif a.shape != (dim, dim):
        raise IAGFError(f"{name} must be ({dim}, {dim}), got shape {a.shape}")
    if not all_finite(a):
        raise IAGFError(f"{name} must be finite")
    return a


def impedance_acceleration(
    M: ArrayLike,
    K: ArrayLike,
    D: ArrayLike,
    x_d: ArrayLike,
    x: ArrayLike,
    xd_dot: ArrayLike,
    x_dot: ArrayLike,
    f_c: ArrayLike,
) -> NDArray[np.float64]:
    """Eq. 1: the commanded end-effector acceleration [m/s²].

    ``M``, ``K``, ``D`` may each be a scalar (isotropic), a vector (diagonal) or an (m, m)
    matrix; ``M`` must be symmetric positive definite. All vectors share the dimension m of
    ``x``. Raises :class:`IAGFError` on mismatched shapes, non-finite values or a singular /
    indefinite ``M``.
    """
    x = as_vector("x", x)
    m = x.shape[0]
    x_d = as_vector("x_d", x_d, m)
    xd_dot = as_vector("xd_dot", xd_dot, m)
    x_dot = as_vector("x_dot", x_dot, m)
    f_c = as_vector("f_c", f_c, m)
    M_ = as_matrix("M", M, m)
    K_ = as_matrix("K", K, m)
    D_ = as_matrix("D", D, m)
    if not np.allclose(M_, M_.T):
        raise IAGFError("M must be symmetric")
    try:
        np.linalg.cholesky(M_)
    except np.linalg.LinAlgError as exc:
        raise IAGFError("M must be positive definite") from exc
    rhs = K_ @ (x_d - x) + D_ @ (xd_dot - x_dot) + f_c
    return np.linalg.solve(M_, rhs)
