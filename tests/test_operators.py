"""The simulated human model and its two device models, without the arm."""

from __future__ import annotations

import numpy as np
import pytest

from iagf.errors import IAGFError
from iagf.operators import (
    GoalDirectedOperator,
    HapticDevice,
    JoystickDevice,
    OperatorObservation,
    OperatorParams,
    device_named,
)

GOALS = {"A": np.array([0.5, 0.25]), "B": np.array([0.6, 0.0]), "C": np.array([0.5, -0.25])}


def obs(t, x, *, seq=("A",), prompts=(), f_c=(0.0, 0.0), x_dot=(0.0, 0.0), busy=False):
    return OperatorObservation(
        t=t, x=np.asarray(x, float), x_dot=np.asarray(x_dot, float), goals=GOALS,
        goal_sequence=seq, prompts=prompts, f_c=np.asarray(f_c, float), grasp_busy=busy,
    )


def make(device=None, seed=0, **kw):
    params = OperatorParams(noise_sd=0.0, noise_floor=0.0, **kw)
    return GoalDirectedOperator(params, device or JoystickDevice(), max_speed=0.25, rng=np.random.default_rng(seed))


def test_heads_for_its_goal_at_its_pace():
    op = make(pace=0.6)
    cmd = op.act(obs(0.0, [0.3, 0.0]))
    direction = (GOALS["A"] - [0.3, 0.0]) / np.linalg.norm(GOALS["A"] - [0.3, 0.0])
    assert cmd.v / np.linalg.norm(cmd.v) == pytest.approx(direction)
    assert np.linalg.norm(cmd.v) == pytest.approx(0.6 * 0.25)


def test_switches_goal_after_prompt_and_reaction_time():
    op = make(switch_reaction=0.5)
    seq = ("A", "C")
    assert op.current_goal(obs(1.0, [0.4, 0], seq=seq, prompts=(0.8,))) == "A"
    assert op.current_goal(obs(1.31, [0.4, 0], seq=seq, prompts=(0.8,))) == "C"


def test_visual_delay_acts_on_old_position():
    op = make(visual_delay=0.2, approach_gain=100.0)
    for k in range(30):  # moving target seen with delay: the command points from the old x
        t = k * 0.01
        cmd = op.act(obs(t, [0.3 + t, 0.0]))
    seen = 0.3 + 0.29 - 0.2
    expected = GOALS["A"] - [seen, 0]
    assert cmd.v / np.linalg.norm(cmd.v) == pytest.approx(expected / np.linalg.norm(expected), abs=2e-2)


def test_grasps_after_dwell_near_final_goal_only():
    op = make(grasp_dwell=0.2, visual_delay=0.0)
    near = GOALS["A"] + [0.002, 0]
    presses = [op.act(obs(k * 0.01, near)).grasp for k in range(30)]
    assert not any(presses[:20]) and presses[20]
    assert sum(presses) == 1
    # in S2 the first goal is not grasped before the prompt
    op2 = make(grasp_dwell=0.2, visual_delay=0.0)
    assert not any(op2.act(obs(k * 0.01, near, seq=("A", "C"))).grasp for k in range(40))


def test_joystick_deadzone():
    op = make(device=JoystickDevice(deadzone=0.5), approach_gain=1.0, visual_delay=0.0)
    cmd = op.act(obs(0.0, GOALS["A"] - [0.02, 0]))  # wants 0.02 m/s = 0.08 deflection
    assert np.all(cmd.v == 0)


def test_haptic_handle_feels_the_guidance_force():
    free = make(device=HapticDevice(), visual_delay=0.0)
    pushed = make(device=HapticDevice(), visual_delay=0.0)
    for k in range(100):
        t = k * 0.01
        a = free.act(obs(t, [0.3, 0.25]))
        b = pushed.act(obs(t, [0.3, 0.25], f_c=(-20.0, 0.0)))  # damping opposing +x motion
    assert a.v[0] > 0 and b.v[0] < a.v[0] * 0.9
    # the handle settles where the arm impedance balances the scaled force: Δp = κ f / K_arm
    d = HapticDevice()
    dv = (a.v[0] - b.v[0]) / 0.25 * d.reach
    assert dv == pytest.approx(d.force_scale * 20.0 / d.K_arm, rel=0.1)


def test_same_seed_same_commands_and_noise_varies_with_seed():
    def run(seed):
        op = GoalDirectedOperator(OperatorParams(), JoystickDevice(), max_speed=0.25, rng=np.random.default_rng(seed))
        return np.array([op.act(obs(k * 0.01, [0.3, 0.0])).v for k in range(50)])

    assert np.array_equal(run(3), run(3))
    assert not np.array_equal(run(3), run(4))


def test_sampled_participants_differ_and_are_valid():
    rng = np.random.default_rng(0)
    ps = [OperatorParams.sample(rng, hesitant=True) for _ in range(20)]
    assert len({p.pace for p in ps}) == 20
    assert all(0.3 <= p.pace <= 1 and p.hesitation > 0 for p in ps)


def test_invalid_parameters():
    with pytest.raises(IAGFError, match="pace"):
        OperatorParams(pace=0)
    with pytest.raises(IAGFError, match="visual_delay"):
        OperatorParams(visual_delay=-1)
    with pytest.raises(IAGFError, match="device must be"):
        device_named("wiimote")
