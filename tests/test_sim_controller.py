"""The closed loop of SimArm: Eq. 1 step response, force offset, speed cap, refused commands."""

import numpy as np
import pytest

from iagf.config import IAGFConfig
from iagf.control import impedance_acceleration
from iagf.errors import CommandRefused, IAGFError
from iagf.sim.arm import SimArm
from iagf.sim.controller import (
    CommandLimits,
    ImpedanceLaw,
    _check_command_xy,
    _check_command_xyz,
    check_offset,
    validate_command,
)

ZERO = np.zeros(2)


def test_impedance_law_equals_eq1_reference():
    rng = np.random.default_rng(0)
    M = np.array([[1.5, 0.2], [0.2, 2.0]])
    K, D = np.diag([150.0, 90.0]), np.array([[30.0, 1.0], [2.0, 20.0]])
    law = ImpedanceLaw(M, K, D)
    for _ in range(20):
        x_d, x, v_d, v, f = rng.normal(size=(5, 2))
        np.testing.assert_allclose(law(x_d, x, v_d, v, f), impedance_acceleration(M, K, D, x_d, x, v_d, v, f), rtol=1e-12)


def _msd_step(M, K, D, A, t):
    wn, z = np.sqrt(K / M), D / (2 * np.sqrt(K * M))
    wd = wn * np.sqrt(1 - z**2)
    return A * (1 - np.exp(-z * wn * t) * (np.cos(wd * t) + z / np.sqrt(1 - z**2) * np.sin(wd * t)))


def _rise_and_overshoot(t, y, A):
    rise = t[np.argmax(y >= 0.9 * A)] - t[np.argmax(y >= 0.1 * A)]
    return rise, (y.max() - A) / A


def test_step_response_matches_the_mass_spring_damper_of_M_K_D():
    cfg = IAGFConfig(D=9.0)  # ζ = 0.3: underdamped so the overshoot is visible (~37 %)
    arm = SimArm(config=cfg, seed=None)
    x0 = arm.x
    A = 0.02
    ys = []
    for _ in range(1500):
        arm.tick(x0 + [A, 0.0], ZERO, ZERO)
        ys.append(arm.x[0] - x0[0])
    t = np.arange(1, 1501) * 1e-3
    y = np.array(ys)
    rise, over = _rise_and_overshoot(t, y, A)
    rise_ref, over_ref = _rise_and_overshoot(t, _msd_step(cfg.M, cfg.K, cfg.D, A, t), A)
    assert over_ref > 0.3
    assert rise == pytest.approx(rise_ref, rel=0.05)
    assert over == pytest.approx(over_ref, rel=0.05)
    assert abs(arm.x[1] - x0[1]) < 1e-3 and abs(arm.z - arm.layout.plane_z) < 1e-3


def test_constant_guidance_force_gives_offset_K_inverse_f_c():
    cfg = IAGFConfig()
    arm = SimArm(config=cfg, seed=None)
    x0 = arm.x
    f_c = np.array([3.0, -1.5])
    for _ in range(1500):
        arm.tick(x0, ZERO, f_c)
    np.testing.assert_allclose(arm.x - x0, f_c / cfg.K, atol=3e-4)  # K⁻¹ f_c = (20, −10) mm


def test_cartesian_speed_is_capped_at_max_speed():
    cfg = IAGFConfig()
    arm = SimArm(config=cfg, seed=None)
    x0 = arm.x
    peak = 0.0
    for _ in range(800):
        arm.tick(x0 + [0.0, 0.25], ZERO, ZERO)
        peak = max(peak, float(np.linalg.norm(arm.x_dot)))
    assert cfg.max_speed * 0.9 < peak <= cfg.max_speed * 1.02


@pytest.mark.parametrize(
    "cmd, message",
    [
        ((np.array([np.nan, 0.0]), ZERO, ZERO), "x_d must be finite"),
        ((None, np.array([0.0, np.inf]), ZERO), "xd_dot must be finite"),
        ((None, ZERO, np.array([np.nan, 1.0])), "f_c must be finite"),
        ((None, np.zeros(3), ZERO), "shape"),
        ((np.array([2.0, 0.0]), ZERO, ZERO), "reach"),
        ((None, ZERO, np.array([500.0, 0.0])), "f_c"),
    ],
)
def test_bad_commands_are_refused_and_the_arm_holds(cmd, message):
    arm = SimArm(seed=None)
    x0 = arm.x
    for _ in range(200):  # move, so holding is not trivially standing still
        arm.tick(x0 + [0.03, 0.0], [0.1, 0.0], ZERO)
    t = arm.time
    x_d = cmd[0] if cmd[0] is not None else arm.x
    with pytest.raises(CommandRefused, match=message):
        arm.tick(x_d, cmd[1], cmd[2])
    assert arm.time == t  # the refused command changed nothing
    x_hold = arm.x
    arm.hold(1000)
    assert np.linalg.norm(arm.x - x_hold) < 5e-3
    assert np.linalg.norm(arm.x_dot) < 1e-2


LIM = CommandLimits()
BAD = [
    ((np.nan, 0.5), (0.0, 0.0), (0.0, 0.0)),
    ((0.5, 0.0), (0.0, np.inf), (0.0, 0.0)),
    ((0.5, 0.0), (0.0, 0.0), (-np.inf, 0.0)),
    ((0.05, 0.0), (0.0, 0.0), (0.0, 0.0)),  # inside r_min
    ((0.9, 0.0), (0.0, 0.0), (0.0, 0.0)),  # beyond r_max
    ((0.5, 0.0), (1.5, 1.5), (0.0, 0.0)),  # too fast
    ((0.5, 0.0), (0.0, 0.0), (90.0, 60.0)),  # too much force
]


@pytest.mark.parametrize("x_d, v, f", BAD)
def test_float_checks_refuse_what_validate_command_refuses(x_d, v, f):
    """The arm's private float checks (the 1 kHz path) and the array API refuse alike, with one
    message; in 3-D too (the command lifted to z = 0.3 m, a height within ``z_range``)."""
    with pytest.raises(CommandRefused) as ref:
        validate_command(np.array(x_d), np.array(v), np.array(f), LIM)
    with pytest.raises(CommandRefused) as fast:
        _check_command_xy(*x_d, *v, *f, LIM)
    assert str(fast.value) == str(ref.value)
    x3, v3, f3 = (*x_d, 0.3), (*v, 0.0), (*f, 0.0)
    with pytest.raises(CommandRefused) as ref3:
        validate_command(np.array(x3), np.array(v3), np.array(f3), LIM, dims=3)
    with pytest.raises(CommandRefused) as fast3:
        _check_command_xyz(*x3, *v3, *f3, LIM)
    assert str(fast3.value) == str(ref3.value)


def test_float_checks_accept_a_valid_command():
    _check_command_xy(0.5, 0.1, 0.2, -0.1, 3.0, 1.0, LIM)
    xd, vd, fc = validate_command([0.5, 0.1], [0.2, -0.1], [3.0, 1.0], LIM)
    assert xd.dtype == np.float64 and xd.shape == vd.shape == fc.shape == (2,)
    xd, vd, fc = validate_command([0.5, 0.1, 0.3], [0.2, -0.1, 0.0], [3.0, 1.0, 0.0], LIM, dims=3)
    assert xd.shape == vd.shape == fc.shape == (3,)
    with pytest.raises(CommandRefused, match=r"shape \(2,\)"):
        validate_command([0.5, 0.1, 0.3], [0.0, 0.0], [0.0, 0.0], LIM)


def test_check_offset_measures_in_the_command_s_dimensions():
    check_offset([0.5, 0.0], [0.3, 0.0], LIM)  # 0.2 m
    with pytest.raises(CommandRefused, match="0.310 m from the TCP"):
        check_offset([0.5, 0.0, 0.41], [0.5, 0.0, 0.1], LIM)
    with pytest.raises(IAGFError, match="check_offset"):
        check_offset([0.5, 0.0], [0.5, 0.0, 0.1], LIM)
