"""The 3-D trial at the edge of the workspace volume (issue #19): a command held toward the edge of
reach and up stops at the volume's edge at the height commanded, and never lets the arm straighten
and fall (the horizontal reach shrinks with height: :class:`iagf.trial.workspace.ReachBall`)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from iagf.command import HumanCommand
from iagf.config import IAGFConfig
from iagf.methods import Method
from iagf.sim.scene import LAYOUTS
from iagf.trial import Trial, TrialSpec
from iagf.trial.workspace import REACH_CALIBRATION_Z, ReachBall, clamp_to_volume, reach_at_height

SHELF = LAYOUTS["shelf"]
M_CRIT = IAGFConfig().m_crit


def held_run(method, direction, seconds=5.0, layout="shelf"):
    """A free-play 3-D trial with ``direction`` (3,) held at the speed cap for ``seconds``; the
    TCP position (N, 3) and m(q) (N,) at every decision step, and the trial."""
    spec = TrialSpec(method=method, task="A", layout=layout, dims=3, policy="analytic",
                     free_play=True, timeout_s=seconds + 5.0)
    trial = Trial(spec)
    v = np.asarray(direction, dtype=float)
    v = v / np.linalg.norm(v) * trial.config.max_speed
    trial.set_command(HumanCommand.from_velocity(v, max_speed=trial.config.max_speed))
    for _ in range(int(round(seconds / trial.dt))):
        trial.tick()
    x = np.array([s.x for s in trial.samples])
    m = np.array([s.m for s in trial.samples])
    return x, m, trial


@pytest.mark.parametrize("method", list(Method))
def test_held_out_and_up_never_lowers_the_tcp_and_keeps_the_volume(method):
    # the reported bug: stick away from the base + up ended low (z ≈ 0.11 m) at x ≈ 0.81 m — the
    # arm straightened at the reach cylinder's edge high above the desk and fell
    x, m, trial = held_run(method, (1.0, 0.0, 1.0))
    z0 = x[0, 2]
    x_min, x_max, y_min, y_max, z_min, z_max = SHELF.workspace_volume
    assert x[:, 2].min() >= z0 - 0.005, f"the TCP went down to {x[:, 2].min():.3f} m from {z0:.3f} m"
    assert x[-1, 2] == pytest.approx(z_max, abs=0.01)  # it went up as far as the volume allows
    rho = np.hypot(x[:, 0], x[:, 1])
    assert (x[:, 0] <= x_max + 0.005).all() and (x[:, 2] <= z_max + 0.005).all()
    assert (rho <= SHELF.reach + 0.005).all()
    ball = trial.workspace.ball
    assert (rho <= np.array([ball.horizontal_reach(z) for z in x[:, 2]]) + 0.005).all()
    assert m.min() > M_CRIT, f"m(q) fell to {m.min():.4f}: the arm straightened"
    assert not [e for e in trial.events if e.kind == "command_refused"]


def test_held_diagonal_slides_along_the_edge_of_reach_at_the_top():
    x, m, trial = held_run("NA", (1.0, 0.3, 1.0), seconds=6.0)
    rho = np.hypot(x[:, 0], x[:, 1])
    top = x[-1]
    assert top[2] == pytest.approx(SHELF.z_range[1], abs=0.01)
    assert rho[-1] == pytest.approx(trial.workspace.ball.horizontal_reach(top[2]), abs=0.01)
    assert x[-1, 1] > x[len(x) // 2, 1] + 0.01  # still sliding sideways along the edge
    assert x[:, 2].min() >= x[0, 2] - 0.005 and m.min() > M_CRIT


def test_reach_ball_passes_through_the_planar_reach_and_shrinks_with_height():
    trial = Trial(TrialSpec(method="NA", task="A", layout="shelf", dims=3, policy="analytic"))
    ball = trial.workspace.ball
    assert ball.horizontal_reach(REACH_CALIBRATION_Z) == pytest.approx(SHELF.reach, abs=1e-9)
    zs = np.linspace(REACH_CALIBRATION_Z, SHELF.z_range[1], 8)
    reach = [ball.horizontal_reach(z) for z in zs]
    assert all(a > b for a, b in zip(reach, reach[1:]))  # the higher, the shorter
    assert reach[-1] < SHELF.reach - 0.05
    assert reach_at_height(0.1, SHELF.reach, ball) == SHELF.reach  # low: the cylinder governs
    assert reach_at_height(0.4, SHELF.reach, None) == SHELF.reach
    # every goal point of the layout lies within reach at its height
    for name, g in trial.goal_positions.items():
        assert math.hypot(g[0], g[1]) < reach_at_height(g[2], SHELF.reach, ball), name
    # the wrist-point model of the Panda: joint 6 lies 88 mm nearer the axis, 210 mm above the TCP
    assert ball.wrist_back == pytest.approx(0.088, abs=1e-3)
    assert ball.wrist_up == pytest.approx(0.2104, abs=1e-3)
    assert ball.horizontal_reach(ball.shoulder_z - ball.wrist_up + ball.radius + 0.01) == 0.0


def test_clamp_with_the_ball_moves_horizontally_at_the_height_commanded():
    ball = ReachBall(shoulder_z=0.333, wrist_back=0.088, wrist_up=0.2104, radius=0.6963)
    vol = SHELF.workspace_volume
    r = clamp_to_volume(0.80, 0.0, 0.42, vol, 0.78, ball)
    assert r[2] == 0.42 and r[1] == 0.0
    assert r[0] == pytest.approx(ball.horizontal_reach(0.42)) and r[0] < 0.73
    r = clamp_to_volume(0.60, 0.60, 0.60, vol, 0.78, ball)  # above z_max and outside the box
    assert r[2] == vol[5] and math.hypot(r[0], r[1]) == pytest.approx(ball.horizontal_reach(vol[5]))
    inside = (0.5, 0.1, 0.3)
    assert clamp_to_volume(*inside, vol, 0.78, ball) == inside
    assert clamp_to_volume(0.80, 0.0, 0.42, vol, 0.78) == (0.78, 0.0, 0.42)  # no ball: the cylinder


def test_default_layout_in_3d_held_out_and_up_stays_out_of_the_stretched_pose():
    x, m, trial = held_run("IAGF-SA", (1.0, 0.0, 1.0), seconds=4.0, layout="default")
    assert x[:, 2].min() >= x[0, 2] - 0.005 and m.min() > M_CRIT
