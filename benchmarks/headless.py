"""Headless real-time factor per method, and the wall time of the simulated 12-participant study.

Run: ``python -m benchmarks.headless [--sweep] [--repeats 3]`` from the repository root.

Real-time factor = simulated seconds / seconds of whole trials driven by the simulated
operator on ONE core (BLAS limited to one thread; the runtime never imports torch), inference and policies included,
by two clocks: wall (``perf_counter``) and this process's CPU time (``process_time``: what the
trial costs on one core, robust to other jobs sharing the machine).
The target is IAGF-SA with the learned policies at least 20× real time.
The three methods run in turn on each trial (NA, SA, IAGF-SA on task 1, then on task 2, …):
this machine's speed drifts by up to 2× within minutes, and method after method would hand
a slow spell to one of them.
``--sweep`` also times ``iagf-sa evaluate --participants 12`` on all local cores.

The CPU time per tick is also given as a ratio to the physics floor: the CPU time of a bare
``mj_step1 + mj_step2`` of a trial's scene, measured in this process before and after the trials
(machines of this kind differ by 2× and more; the ratio much less). The CPU model is printed.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time


METHODS = ("NA", "SA", "IAGF-SA")
TASKS = ("A->C", "B", "C->B->C")


def _summary(method: str, policy: str, runs: list[tuple[float, float, float, float]]) -> dict:
    """runs: (simulated s, wall s, CPU s, ticks) per trial."""
    return {
        "method": method,
        "policy": policy,
        "rtf_median": statistics.median(t / w for t, w, _, _ in runs),
        "rtf_min": min(t / w for t, w, _, _ in runs),
        "rtf_cpu_median": statistics.median(t / c for t, _, c, _ in runs),
        "us_per_tick_median": statistics.median(w / n * 1e6 for _, w, _, n in runs),
        "cpu_us_per_tick_median": statistics.median(c / n * 1e6 for _, _, c, n in runs),
        "trials": len(runs),
    }


def rtf_interleaved(policy: str, repeats: int, methods=METHODS) -> list[dict]:
    """Every method on the same trials, run in turn trial by trial (method innermost), so a
    slow spell of a shared machine weighs on every method alike, not on whichever ran then."""
    from iagf.simulate import run_trial
    from iagf.trial import TrialSpec

    runs: dict[str, list[tuple[float, float, float, float]]] = {m: [] for m in methods}
    for r in range(repeats):
        for k, task in enumerate(TASKS):
            for method in methods:
                spec = TrialSpec(method=method, task=task, seed=100 + 10 * r + k, timeout_s=40, policy=policy)
                t0, c0 = time.perf_counter(), time.process_time()
                trial = run_trial(spec, operator_seed=r).trial
                runs[method].append((trial.t, time.perf_counter() - t0, time.process_time() - c0,
                                     trial.t / trial.dt))
    return [_summary(m, policy, runs[m]) for m in methods]


def physics_floor_us(ticks: int = 5000, block: int = 50) -> float:
    """CPU time [µs] of one bare ``mj_step1 + mj_step2`` of a trial's desk scene (the arm at its
    start pose, held): the median over blocks of ``block`` steps."""
    import mujoco
    import numpy as np

    from iagf.sim.arm import SimArm

    arm = SimArm(seed=100)
    arm.hold(200)  # settled contacts, as in a trial
    m, d = arm.model, arm.data
    per = []
    for _ in range(ticks // block):
        c0 = time.process_time()
        for _ in range(block):
            mujoco.mj_step1(m, d)
            mujoco.mj_step2(m, d)
        per.append((time.process_time() - c0) / block * 1e6)
    return float(np.median(per))


def sweep(workers: int, participants: int = 12) -> dict:
    from participants.evaluate import EvaluationConfig, evaluate

    cfg = EvaluationConfig(participants=participants, seed=0)
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        res = evaluate(cfg, out, workers=workers)
        wall = time.perf_counter() - t0
    sim = sum(r["sim_time_s"] for r in res.rows)
    return {"participants": participants, "trials": len(res.rows), "workers": workers, "wall_s": wall, "sim_s": sim}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--sweep", action="store_true", help="also time the 12-participant evaluation")
    ap.add_argument("--sweep-participants", type=int, default=12)
    ap.add_argument("--policies", nargs="*", default=["act", "analytic"], help="none: sweep only")
    ap.add_argument("--json", default=None, help="write the figures to this JSON file")
    args = ap.parse_args(argv)
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)  # one core: the target real-time factor is per core
    results = {"rtf": []}
    from iagf.simulate import run_trial
    from iagf.trial import TrialSpec

    from benchmarks.tick import cpu_model

    for policy in args.policies:  # warm-up: imports and the policies' first call are not a trial's
        run_trial(TrialSpec(method="IAGF-SA", task="B", seed=0, timeout_s=0.5, policy=policy))
    floors = [physics_floor_us()]
    rows = []
    for policy in args.policies:
        rows += rtf_interleaved(policy, args.repeats)
    if args.policies:
        floors.append(physics_floor_us())
    floor = statistics.median(floors)
    results["cpu"], results["physics_floor_cpu_us"] = cpu_model(), floor
    print(f"CPU: {results['cpu']}; physics floor (bare mj_step1+2, CPU time) {floor:.1f} µs "
          f"(before / after: {' / '.join(f'{f:.1f}' for f in floors)})")
    print(f"{'method':8s} {'policy':8s} {'RTF median':>10s} {'RTF min':>8s} {'µs/tick':>8s} {'RTF cpu':>8s} "
          f"{'cpu µs/tick':>11s} {'× floor':>8s}")
    for r in rows:
        r["cpu_ratio_to_physics"] = r["cpu_us_per_tick_median"] / floor
        results["rtf"].append(r)
        print(f"{r['method']:8s} {r['policy']:8s} {r['rtf_median']:10.1f} {r['rtf_min']:8.1f} {r['us_per_tick_median']:8.1f} "
              f"{r['rtf_cpu_median']:8.1f} {r['cpu_us_per_tick_median']:11.1f} {r['cpu_ratio_to_physics']:7.2f}×")
    if args.sweep:
        s = sweep(os.cpu_count() or 1, args.sweep_participants)
        results["sweep"] = s
        print(f"{s['participants']}-participant sweep: {s['trials']} trials, {s['sim_s']:.0f} simulated s, "
              f"{s['wall_s']:.1f} s wall on {s['workers']} workers")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)
    return results


if __name__ == "__main__":
    main(sys.argv[1:])
