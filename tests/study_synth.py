"""Synthetic-but-realistic study data with a known method effect (tests only).

Per-trial time series of a 2-D reach toward the final goal (with a detour through earlier goals
of the task), human commands with directional noise, robot commands that agree more under
IAGF-SA, and a manipulability profile that dips lower without SinGF. Effect sizes
(completion-time means NA 20 s, SA 17 s, IAGF-SA 13 s) are of the order the paper reports.
"""

from __future__ import annotations

import numpy as np

from participants.questionnaires import CAS_KEYS, SUS_KEYS, validate_cas, validate_sus

GOAL_XY = {"A": (0.45, 0.25), "B": (0.55, 0.0), "C": (0.45, -0.25)}
START = np.array([0.3, 0.0])
SPEED = {"NA": 1.0, "SA": 1.18, "IAGF-SA": 1.55}  # progress speed factor
AGREE = {"NA": 0.55, "SA": 0.55, "IAGF-SA": 0.9}  # probability that u_r points with u_h
M_DIP = {"NA": 0.028, "SA": 0.03, "IAGF-SA": 0.05}
CAS_MEAN = {"NA": 35.0, "SA": 55.0, "IAGF-SA": 78.0}
SUS_LATENT = {"NA": -0.6, "SA": 0.0, "IAGF-SA": 0.8}


def trial_series(method: str, goals, rng: np.random.Generator, *, skill: float = 1.0, dt: float = 0.05):
    """(t, x, a_h, a_r, m, t_grasp, goal_xy) of one synthetic trial."""
    way = [START] + [np.array(GOAL_XY[g]) for g in goals]
    speed = 0.06 * SPEED[method] * skill * rng.uniform(0.85, 1.15)  # [m/s]
    xs = []
    for a, b in zip(way, way[1:]):
        n = max(2, int(np.linalg.norm(b - a) / (speed * dt)))
        xs.append(a + (b - a) * np.linspace(0, 1, n, endpoint=False)[:, None])
    fine = int(rng.uniform(1.5, 3.5) / SPEED[method] / dt)  # fine-tuning near the goal
    goal = way[-1]
    xs.append(goal + rng.normal(0, 0.006, (fine, 2)))
    x = np.concatenate(xs)
    n = len(x)
    t = np.arange(n) * dt
    u_h = np.gradient(x, axis=0) + rng.normal(0, 0.0015, x.shape)
    agree = rng.random(n) < AGREE[method]
    ang = np.where(agree, rng.normal(0, 0.2, n), rng.uniform(-np.pi, np.pi, n))
    c, s = np.cos(ang), np.sin(ang)
    u_r = np.stack([c * u_h[:, 0] - s * u_h[:, 1], s * u_h[:, 0] + c * u_h[:, 1]], axis=1)
    m = 0.08 - (0.08 - M_DIP[method]) * np.sin(np.linspace(0, np.pi, n)) ** 2 + rng.normal(0, 0.002, n)
    return t, x, x + u_h, x + u_r, m, float(t[-1]), goal


def questionnaire_forms(method: str, rng: np.random.Generator):
    """Validated (CAS, SUS) responses of one participant for one method."""
    cas = {k: float(np.clip(rng.normal(CAS_MEAN[method], 12), 0, 100).round()) for k in CAS_KEYS}
    lat = SUS_LATENT[method] + rng.normal(0, 0.4)
    sus = {}
    for i, k in enumerate(SUS_KEYS):
        positive = i % 2 == 0
        r = 3 + (lat if positive else -lat) * 1.5 + rng.normal(0, 0.6)
        sus[k] = int(np.clip(round(r), 1, 5))
    return validate_cas(cas, {k: True for k in CAS_KEYS}), validate_sus(sus)
