"""Headless real-time factor per method, and the wall time of the simulated 12-participant study.

Run: ``python -m benchmarks.headless [--sweep] [--repeats 3]`` from the repository root.

Real-time factor = simulated seconds / wall seconds of whole trials driven by the simulated
operator on ONE core (torch and BLAS limited to one thread), inference and policies included.
The target (issue 6 / 9) is IAGF-SA with the learned policies at least 20× real time.
``--sweep`` also times ``iagf-sa evaluate --participants 12`` on all local cores.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time


def rtf(method: str, policy: str, repeats: int) -> dict:
    from iagf.simulate import run_trial
    from iagf.trial import TrialSpec

    ratios, us_per_tick = [], []
    tasks = ("A->C", "B", "C->B->C")
    for r in range(repeats):
        for k, task in enumerate(tasks):
            spec = TrialSpec(method=method, task=task, seed=100 + 10 * r + k, timeout_s=40, policy=policy)
            t0 = time.perf_counter()
            trial = run_trial(spec, operator_seed=r).trial
            wall = time.perf_counter() - t0
            ratios.append(trial.t / wall)
            us_per_tick.append(wall / (trial.t / trial.dt) * 1e6)
    return {
        "method": method,
        "policy": policy,
        "rtf_median": statistics.median(ratios),
        "rtf_min": min(ratios),
        "us_per_tick_median": statistics.median(us_per_tick),
        "trials": len(ratios),
    }


def sweep(workers: int) -> dict:
    from participants.evaluate import EvaluationConfig, evaluate

    cfg = EvaluationConfig(participants=12, seed=0)
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        res = evaluate(cfg, out, workers=workers)
        wall = time.perf_counter() - t0
    sim = sum(r["sim_time_s"] for r in res.rows)
    return {"participants": 12, "trials": len(res.rows), "workers": workers, "wall_s": wall, "sim_s": sim}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--sweep", action="store_true", help="also time the 12-participant evaluation")
    ap.add_argument("--json", default=None, help="write the figures to this JSON file")
    args = ap.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)
    results = {"rtf": []}
    print(f"{'method':8s} {'policy':8s} {'RTF median':>10s} {'RTF min':>8s} {'µs/tick':>8s}")
    for policy in ("act", "analytic"):
        for method in ("NA", "SA", "IAGF-SA"):
            r = rtf(method, policy, args.repeats)
            results["rtf"].append(r)
            print(f"{method:8s} {policy:8s} {r['rtf_median']:10.1f} {r['rtf_min']:8.1f} {r['us_per_tick_median']:8.1f}")
    if args.sweep:
        s = sweep(os.cpu_count() or 1)
        results["sweep"] = s
        print(f"12-participant sweep: {s['trials']} trials, {s['sim_s']:.0f} simulated s, "
              f"{s['wall_s']:.1f} s wall on {s['workers']} workers")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)
    return results


if __name__ == "__main__":
    main(sys.argv[1:])
