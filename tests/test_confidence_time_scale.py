"""The inference's time scale (IAGFConfig.eta, switch_prob) as a person drives: C stays under
C_th while the heading is equally compatible with two items, and after a turn to a new goal the
robot becomes unsure at once and sure of the new goal only after a hand-over that can be felt.

Simulated time only (the trial is deterministic); nothing here depends on the machine's speed.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from iagf.command import HumanCommand
from iagf.config import IAGFConfig
from iagf.errors import IAGFError
from iagf.inference import update_posterior
from iagf.trial import Trial, TrialSpec


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.hypot(*v)


def _heading(trial: Trial, goal: str) -> np.ndarray:
    return _unit(trial.goal_positions[goal] - trial.arm.x)


@pytest.mark.parametrize("pair", [("A", "B"), ("B", "C"), ("A", "C")])
def test_a_heading_between_two_items_keeps_the_robot_unsure(pair):
    trial = Trial(TrialSpec(method="NA", task="A"))
    a, b = pair
    d = _unit(_heading(trial, a) + _heading(trial, b))
    trial.step(HumanCommand(v=0.1 * d, grasp=False), 1.0)
    C = [s.C for s in trial.samples]
    assert max(C) < trial.config.C_th, C


def test_after_a_turn_the_robot_is_unsure_at_once_and_confident_of_the_new_goal_later():
    trial = Trial(TrialSpec(method="IAGF-SA", task="A->C"))
    cfg = trial.config
    for _ in range(30):  # 1.5 s toward A: confident
        trial.step(HumanCommand(v=0.12 * _heading(trial, "A"), grasp=False), 0.05)
    assert trial.samples[-1].C >= cfg.C_th and trial.samples[-1].g_star == 0
    t_turn = trial.t
    for _ in range(30):  # the human turns to C
        trial.step(HumanCommand(v=0.12 * _heading(trial, "C"), grasp=False), 0.05)
    after = [s for s in trial.samples if s.t > t_turn]
    unsure = next(s.t for s in after if s.C < cfg.C_th) - t_turn
    sure = next(s.t for s in after if s.g_star == 2 and s.C >= cfg.C_th) - t_turn
    assert unsure <= 0.2 + 1e-9
    assert 0.3 - 1e-9 <= sure <= 1.0
    handover = [s for s in after if s.t < t_turn + sure]
    passive = [s for s in handover if s.field_mode == "passive"]
    assert len(passive) >= len(handover) / 2  # the damping field holds for most of the hand-over


def test_eta_scales_the_evidence_of_one_update():
    prior = np.full(3, 1 / 3)
    enc, dirs = [0.9, 0.1, -0.4], [0.8, 0.0, -0.6]
    p1 = update_posterior(prior, enc, dirs, gamma=0.5, eta=1.0)
    ph = update_posterior(prior, enc, dirs, gamma=0.5, eta=0.5)
    # log-odds of goal 0 against goal 1 halve with η
    assert np.log(ph[0] / ph[1]) == pytest.approx(0.5 * np.log(p1[0] / p1[1]), rel=1e-12)


@pytest.mark.parametrize("eta", [0.0, -1.0, float("nan"), float("inf"), "x"])
def test_eta_must_be_a_positive_number(eta):
    with pytest.raises(IAGFError, match="eta"):
        update_posterior(np.full(3, 1 / 3), [0, 0, 0], [0, 0, 0], gamma=0.5, eta=eta)
    if not isinstance(eta, str):
        with pytest.raises(IAGFError, match="eta"):
            replace(IAGFConfig(), eta=eta)
