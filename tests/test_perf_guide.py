"""The compiled rest of the decision step gives what the trial's Python gives, bit for bit.

:func:`iagf.trial.guide_kernel.guide` (what the planar ACT trial runs in the decision step's one
compiled call) against ``Trial._guide`` (the Python functions: commanded_velocity,
plan_reference, the singularity direction, fields_along, Guidance.of_length) on random inputs
that reach every branch: idle, a grasp, NA's unblended command, the speed cap, the workspace's
box and reach (and the corner where the second clamp moves x_d again), C on both sides of C_th,
m(q) in every band, no Δx or no Δm (the gradient's direction, left to Python), each field
switched off and a method that does not apply the field. Then whole trials: the one-call path
and the Python path give the same samples, plans, fields and gains.
"""

from types import SimpleNamespace

import numpy as np
import pytest

from iagf.command import HumanCommand
from iagf.decision_kernel import O_A_SA, O_C, O_SIM_ENC, O_V_R_I
from iagf.field import _singularity_direction
from iagf.trial import Trial, TrialSpec
from iagf.trial.guide_kernel import G_SIZE, R_GRADIENT, R_MOVED, R_SIZE, SINGULAR_EPS, guide

SPECS = {
    "IAGF-SA": dict(method="IAGF-SA"),
    "NA": dict(method="NA"),
    "SA": dict(method="SA"),
    "no IntGF": dict(method="IAGF-SA", use_intent_field=False),
    "no SinGF": dict(method="IAGF-SA", use_singularity_field=False),
}


def _state(trial):
    """What _guide / _take_guide set, as exact text (repr of floats is exact)."""
    return repr((trial._idle, trial._ref, trial._plan, trial._lengths, trial._guidance))


def _draw(rng, cfg, x_k):
    """One decision step's inputs around x_k: command, loop output, m(q), the previous step."""
    speed = rng.choice([0.0, 0.5 * cfg.min_speed, cfg.min_speed, rng.uniform(0.0, cfg.max_speed)])
    phi = rng.uniform(-np.pi, np.pi)
    v = np.array([speed * np.cos(phi), speed * np.sin(phi)])
    a_SA = np.array(x_k) + cfg.horizon * rng.uniform(-0.6, 0.6, 2)  # beyond the speed cap too
    C = rng.choice([0.0, 1.0, cfg.C_th, rng.uniform(0.0, 1.0)])
    psi = rng.uniform(-np.pi, np.pi)
    v_r_I = np.zeros(2) if rng.random() < 0.15 else np.array([np.cos(psi), np.sin(psi)])
    m = rng.choice([cfg.m_th, cfg.m_crit, rng.uniform(0.0, 1.6 * cfg.m_th), rng.uniform(0.0, 0.1)])
    m_prev = m if rng.random() < 0.1 else m + rng.normal(0.0, 0.003)
    x_prev = x_k if rng.random() < 0.1 else tuple(np.array(x_k) + rng.normal(0.0, 0.004, 2))
    grasping = bool(rng.random() < 0.08)
    # the trial's types: Python floats (x_k, m(q), C and the previous step's floats), arrays
    return v, a_SA, float(C), v_r_I, float(m), float(m_prev), tuple(map(float, x_prev)), grasping


def _points(rng, trial, n):
    """Points inside, outside the box, beyond the reach and at the box's far corners."""
    lo0, hi0, lo1, hi1 = trial._workspace.box
    pts = [tuple(rng.uniform([lo0 - 0.1, lo1 - 0.1], [hi0 + 0.1, hi1 + 0.1])) for _ in range(n)]
    pts += [(lo0 + rng.uniform(-0.01, 0.01), s * (hi1 - rng.uniform(0.0, 0.02))) for s in (1, -1)
            for _ in range(n // 10)]
    return [tuple(map(float, p)) for p in pts]


@pytest.mark.parametrize("name", list(SPECS))
def test_the_compiled_guide_equals_the_trials_python_bit_for_bit(name):
    trial = Trial(TrialSpec(task="A->C", seed=1, policy="act", **SPECS[name]))
    assert trial._fused_decision and trial._guide_params.shape == (G_SIZE,)
    cfg = trial.config
    rng = np.random.default_rng(sum(map(ord, name)))
    seen = {"idle": 0, "moved": 0, "gradient": 0, "passive": 0, "active": 0, "fused": 0, "guided": 0}
    for x_k in _points(rng, trial, 600):
        v, a_SA, C, v_r_I, m, m_prev, x_prev, grasping = _draw(rng, cfg, x_k)
        dec = np.zeros(O_SIM_ENC + 6)
        dec[O_A_SA:O_A_SA + 2], dec[O_C], dec[O_V_R_I:O_V_R_I + 2] = a_SA, C, v_r_I
        R = np.full(R_SIZE, np.nan)
        guide(trial._guide_params, x_k[0], x_k[1], m, v[0], v[1], grasping, dec, m_prev, x_prev[0], x_prev[1], R)
        assert np.isfinite(R).all()
        out = SimpleNamespace(a_SA=a_SA, C=C, v_r_I=v_r_I)
        trial._m_prev, trial._x_prev_decision = m_prev, x_prev
        if R[R_GRADIENT]:  # the direction is the gradient's: only where the last two steps give none
            seen["gradient"] += 1
            assert _singularity_direction(m_prev, m, x_prev, x_k, SINGULAR_EPS) is None
            assert m <= cfg.m_th and trial.spec.use_singularity_field and not grasping
            continue
        trial._ref = "unset"
        trial._guide(v, x_k, m, out, grasping)
        python = _state(trial)
        trial._ref = "unset"
        trial._take_guide(R.tolist(), x_k)
        assert _state(trial) == python, (x_k, v, a_SA, C, v_r_I, m, m_prev, x_prev, grasping)
        seen["idle"] += trial._idle
        seen["moved"] += bool(R[R_MOVED])
        if trial._lengths[2] is not None:
            seen[trial._lengths[2].value] += 1
            seen["fused"] += trial._lengths[0] is not None and trial._lengths[1] is not None
        seen["guided"] += trial._guidance.mode is not None
    assert seen["idle"] and seen["moved"] and seen["passive"] and seen["active"], seen
    assert bool(seen["gradient"]) == trial.spec.use_singularity_field, seen
    assert bool(seen["fused"]) == (trial.spec.use_intent_field and trial.spec.use_singularity_field), seen
    assert bool(seen["guided"]) == trial.spec.method.applies_field, seen


def _drive(spec, one_call, target=None, steps=160):
    """A trial under changing commands (random, with pauses; or toward ``target``), stepped by
    Trial.run as the headless driver does; the one-call path or the Python path."""
    trial = Trial(spec)
    assert trial._fused_decision
    trial._fused_decision = one_call
    rng = np.random.default_rng(7)
    states = []
    for k in range(steps):
        if target is not None:
            e = target - trial.arm.x
            n = float(np.linalg.norm(e))
            v = e / n * 0.1 if (k // 10) % 4 != 3 and n > 0.01 else np.zeros(2)
        else:
            v = rng.normal(size=2) * 0.1 if k % 7 else np.zeros(2)
            v = v * min(1.0, 0.24 / max(float(np.linalg.norm(v)), 1e-12))
        trial.set_command(HumanCommand(v=v, grasp=False))
        trial.run(50 if k % 3 else 17)
        states.append(_state(trial))
    samples = [repr({k: (v.tobytes() if isinstance(v, np.ndarray) else v) for k, v in vars(s).items()})
               for s in trial.samples]
    return states, samples, trial


@pytest.mark.parametrize("spec, target", [
    (TrialSpec(method="IAGF-SA", task="A->C", seed=1, policy="act", timeout_s=1e6), None),
    (TrialSpec(method="NA", task="A->C", seed=1, policy="act", timeout_s=1e6), None),
    (TrialSpec(method="IAGF-SA", task="C", layout="singular", seed=0, policy="act", timeout_s=1e6,
               free_play=True), (0.22, -0.09)),
], ids=["IAGF-SA", "NA", "IAGF-SA singular"])
def test_a_trial_on_the_one_call_path_equals_the_python_path_bit_for_bit(spec, target):
    target = None if target is None else np.array(target)
    fused, fused_samples, trial = _drive(spec, True, target)
    python, python_samples, _ = _drive(spec, False, target)
    assert fused == python
    assert fused_samples == python_samples and len(fused_samples) > 100
    modes = {s.field_mode for s in trial.samples}
    assert {"passive", "active"} <= modes
    if target is not None:  # SinGF on: m(q) fell below m_th
        assert min(s.m for s in trial.samples) < trial.config.m_th
