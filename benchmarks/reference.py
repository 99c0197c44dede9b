"""Eq. 1's reference x_d and the active field's damping: what each choice does to the arm.

Run: ``python -m benchmarks.reference [--seeds 4] [--json FILE]``. For every
:class:`iagf.config.Reference` and with / without the active field's matched damping
(``IAGFConfig.field_damping_ratio`` 1 / 0) it prints:

* the steady speed of NA and SA under a constant stick (0.08 m/s command toward B) as a ratio to
  the commanded speed ẋ_d (NA executes the raw human input: 1.0 is the command itself);
* task A with the nominal simulated joystick operator (seeds 0…n−1), per method: completion and
  alignment time [s], the reversals of the distance to the goal and the mean speed [m/s] within
  the 5 cm alignment radius, and the mean |f_c| [N] applied per 1 ms tick within that radius.

These are behaviour figures of the simulation, identical on every machine for one seed.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace

import numpy as np

from iagf.command import HumanCommand
from iagf.config import IAGFConfig, Reference
from iagf.policies.kind import PolicyKind
from iagf.devices import Device
from iagf.metrics import ALIGNMENT_RADIUS
from iagf.simulate import run_trial
from iagf.trial import Trial, TrialSpec

METHODS = ("NA", "SA", "IAGF-SA")


def steady_speed_ratio(cfg: IAGFConfig, method: str, speed: float = 0.08) -> float:
    """|ẋ| / |ẋ_d| over the last 0.4 s of a 1.2 s constant command toward +y."""
    trial = Trial(TrialSpec(method=method, task="B", policy=PolicyKind.ANALYTIC, config=cfg))
    cmd = HumanCommand.from_deflection([0.0, speed / cfg.max_speed], max_speed=cfg.max_speed)
    trial.step(cmd, 0.8)
    ratios = []
    for _ in range(400):
        trial.tick()
        vd = trial.xd_dot
        if np.hypot(*vd) > 1e-6:
            ratios.append(float(np.hypot(*trial.arm.x_dot) / np.hypot(*vd)))
    return float(np.median(ratios))


def near_goal(cfg: IAGFConfig, method: str, seed: int) -> dict:
    """Task A, nominal joystick operator: the near-goal figures of the module docstring."""
    spec = TrialSpec(method=method, task="A", device=Device.JOYSTICK, seed=seed, config=cfg)
    forces: list[float] = []
    speeds: list[float] = []

    def on_tick(trial: Trial) -> None:
        goal = trial.goal_positions["A"]
        if np.hypot(*(trial.arm.x - goal)) < ALIGNMENT_RADIUS and not trial.arm.grasp_primitive.active:
            forces.append(float(np.hypot(*trial.f_c)))
            speeds.append(float(np.hypot(*trial.arm.x_dot)))

    run = run_trial(spec, operator_seed=seed, on_tick=on_tick)
    tr = run.trial
    m = tr.metrics()
    goal = tr.start_goal_positions["A"]
    t_grasp = tr.t_grasp if tr.t_grasp is not None else math.inf
    dist = np.array([np.hypot(*(s.x - goal)) for s in tr.samples if s.t <= t_grasp])
    inside = dist < ALIGNMENT_RADIUS
    dd = np.diff(dist)[inside[1:]]
    dd = dd[np.abs(dd) > 1e-5]
    reversals = int(np.sum(np.sign(dd[1:]) != np.sign(dd[:-1]))) if dd.size > 1 else 0
    return {
        "outcome": tr.outcome,
        "completion_s": m["completion_time"],
        "alignment_s": m["alignment_time"],
        "reversals": reversals,
        "speed_near": float(np.mean(speeds)) if speeds else math.nan,
        "fc_near": float(np.mean(forces)) if forces else 0.0,
    }


def run(seeds: int) -> dict:
    results: dict = {}
    for ref in Reference:
        for zeta in (0.0, 1.0):
            cfg = replace(IAGFConfig(), reference=ref, field_damping_ratio=zeta)
            key = f"{ref.value}/zeta={zeta:g}"
            row: dict = {"steady_ratio": {m: steady_speed_ratio(cfg, m) for m in ("NA", "SA")}}
            for method in METHODS:
                per = [near_goal(cfg, method, s) for s in range(seeds)]
                row[method] = {k: (float(np.nanmedian([p[k] for p in per])) if k != "outcome" else
                                   [p[k] for p in per]) for k in per[0]}
            results[key] = row
    return results


def print_table(results: dict) -> None:
    print("reference/zeta       NA,SA steady/cmd | method   align s  compl s  rev  v_near  |f_c| near")
    for key, row in results.items():
        sr = row["steady_ratio"]
        for i, method in enumerate(METHODS):
            r = row[method]
            head = f"{key:20s} {sr['NA']:.2f}, {sr['SA']:.2f}      " if i == 0 else " " * 38
            print(f"{head}| {method:8s} {r['alignment_s']:6.2f}  {r['completion_s']:7.2f}  "
                  f"{r['reversals']:3.0f}  {r['speed_near']:.3f}   {r['fc_near']:.2f} N")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--json", type=str, default=None)
    a = ap.parse_args()
    if a.seeds < 1:
        ap.error("--seeds must be >= 1")
    res = run(a.seeds)
    print_table(res)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=1)


if __name__ == "__main__":
    main()
