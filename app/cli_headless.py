"""Headless subcommands: ``iagf-sa smoke`` and ``iagf-sa evaluate``."""

from __future__ import annotations

import argparse
import math
import sys
import time


def add_smoke(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "smoke",
        help="one short headless trial per method with a simulated operator; non-zero exit on failure",
    )
    p.add_argument("--task", default="A->C", help="task to run, e.g. 'B', 'A->C', 'A->B->A' (default A->C)")
    p.add_argument("--device", default="joystick", choices=["joystick", "haptic"])
    p.add_argument("--policy", default="act", choices=["act", "analytic"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--timeout", type=float, default=30.0, help="simulated seconds per trial")
    p.set_defaults(func=run_smoke)


def run_smoke(args: argparse.Namespace) -> int:
    from iagf.methods import Method
    from iagf.simulate import run_trial
    from iagf.trial import TrialSpec

    failures: list[str] = []
    print(f"smoke: task {args.task}, {args.device}, policy {args.policy}, seed {args.seed}")
    print(f"{'method':8s} {'outcome':10s} {'sim [s]':>8s} {'wall [s]':>8s} {'RTF':>6s} "
          f"{'TCT [s]':>8s} {'disagr.':>8s} {'align [s]':>9s} {'min m':>7s} {'warn':>4s}")
    for method in Method:
        spec = TrialSpec(method=method, task=args.task, device=args.device, seed=args.seed,
                         timeout_s=args.timeout, policy=args.policy)
        t0 = time.perf_counter()
        try:
            run = run_trial(spec, operator_seed=args.seed)
        except Exception as exc:  # a smoke test reports every failure, whatever its kind
            failures.append(f"{method.value}: {type(exc).__name__}: {exc}")
            print(f"{method.value:8s} CRASHED    {exc}")
            continue
        wall = time.perf_counter() - t0
        trial = run.trial
        m = trial.metrics()
        warn = trial.arm.warnings
        print(f"{method.value:8s} {str(trial.outcome):10s} {trial.t:8.2f} {wall:8.2f} {trial.t / wall:6.1f} "
              f"{m['completion_time']:8.2f} {m['disagreement']:8.3f} {m['alignment_time']:9.2f} "
              f"{m['min_manipulability']:7.4f} {warn:4d}")
        if trial.outcome != "success":
            failures.append(f"{method.value}: outcome {trial.outcome}")
        if warn:
            failures.append(f"{method.value}: {warn} MuJoCo warnings")
        bad = [k for k, v in m.items() if not math.isfinite(v)]
        if bad:
            failures.append(f"{method.value}: non-finite metrics {bad}")
        if method is Method.IAGF_SA and not any(s.applied for s in trial.samples):
            failures.append("IAGF-SA: the guidance force never acted")
        if method is not Method.IAGF_SA and any(s.applied for s in trial.samples):
            failures.append(f"{method.value}: a guidance force acted outside IAGF-SA")
    if failures:
        print("smoke: FAILED", *failures, sep="\n  ", file=sys.stderr)
        return 1
    print("smoke: ok")
    return 0
