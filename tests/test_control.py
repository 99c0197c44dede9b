"""Eq. 1, the Cartesian impedance law."""

from __future__ import annotations

import numpy as np
import pytest

from iagf.control import impedance_acceleration
from iagf.errors import IAGFError


def test_hand_value_scalar_gains():
    a = impedance_acceleration(2.0, 100.0, 20.0, [0.1, 0.0], [0.0, 0.0], [0.0, 0.5], [0.0, 0.0], [1.0, -1.0])
    # (K(x_d - x) + D(xd_dot - x_dot) + f_c) / M = ([10, 0] + [0, 10] + [1, -1]) / 2
    assert a == pytest.approx([5.5, 4.5])


def test_matrix_gains_match_explicit_formula():
    rng = np.random.default_rng(0)
    L = rng.normal(size=(3, 3))
    M = L @ L.T + 3 * np.eye(3)
    K, D = np.diag([100, 200, 300.0]), rng.normal(size=(3, 3))
    x_d, x, xd, xdot, f = (rng.normal(size=3) for _ in range(5))
    expected = np.linalg.solve(M, K @ (x_d - x) + D @ (xd - xdot) + f)
    assert impedance_acceleration(M, K, D, x_d, x, xd, xdot, f) == pytest.approx(expected)


def test_at_rest_on_target_no_acceleration():
    z = [0.0, 0.0]
    assert impedance_acceleration(1.5, 150, 30, z, z, z, z, z) == pytest.approx([0, 0])


@pytest.mark.parametrize(
    "args, words",
    [
        ((1.0, 1.0, 1.0, [0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]), "x_d must have dimension 3"),
        ((1.0, 1.0, 1.0, [0, 0], [np.nan, 0], [0, 0], [0, 0], [0, 0]), "x must be finite"),
        ((-1.0, 1.0, 1.0, [0, 0], [0, 0], [0, 0], [0, 0], [0, 0]), "positive definite"),
        (([[1, 2], [0, 1]], 1.0, 1.0, [0, 0], [0, 0], [0, 0], [0, 0], [0, 0]), "symmetric"),
        ((1.0, [1, 2, 3], 1.0, [0, 0], [0, 0], [0, 0], [0, 0], [0, 0]), "K as a diagonal"),
        ((1.0, 1.0, 1.0, [0, 0], [0, 0], [0, 0], [0, 0], [0, np.inf]), "f_c must be finite"),
    ],
)
def test_invalid_arguments(args, words):
    with pytest.raises(IAGFError) as exc:
        impedance_acceleration(*args)
    assert words in str(exc.value)


@pytest.mark.parametrize("n", [1, 2, 3, 16, 17, 200])
def test_all_finite_small_and_large(n):
    from iagf.control import all_finite

    a = np.linspace(-1e300, 1e300, n)
    assert all_finite(a) and all_finite(a.reshape(1, -1))
    for bad in (np.nan, np.inf, -np.inf):
        b = a.copy()
        b[-1] = bad
        assert not all_finite(b) and not all_finite(b.reshape(1, -1))
