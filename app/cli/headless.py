"""Headless subcommands: ``iagf-sa smoke`` and ``iagf-sa evaluate``."""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

from app.cli.choices import DEVICES, POLICIES
from iagf.devices import Device


def add_smoke(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "smoke",
        help="one short headless trial per method with a simulated operator; non-zero exit on failure",
    )
    p.add_argument("--task", default="A->C", help="task to run, e.g. 'B', 'A->C', 'A->B->A' (default A->C)")
    p.add_argument("--device", default=Device.JOYSTICK.value, choices=list(DEVICES))
    p.add_argument("--policy", default="act", choices=list(POLICIES))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--timeout", type=float, default=30.0, help="simulated seconds per trial")
    p.add_argument("--dims", type=int, default=2, choices=[2, 3],
                   help="2: the paper's planar protocol (default); 3: the 3-D mode (layout 'shelf' unless --layout)")
    p.add_argument("--layout", default=None, help="desk layout (default: 'default' in 2-D, 'shelf' in 3-D)")
    p.set_defaults(func=run_smoke)


def run_smoke(args: argparse.Namespace) -> int:
    from app.session.priority import one_blas_thread
    from iagf.errors import IAGFError
    from iagf.events import TrialOutcome
    from iagf.methods import Method
    from iagf.simulate import run_trial
    from iagf.trial import TrialSpec
    from participants.evaluate import DEFAULT_LAYOUT_2D, DEFAULT_LAYOUT_3D

    one_blas_thread()  # trials are many tiny products: a second BLAS thread only waits
    failures: list[str] = []
    layout = args.layout or (DEFAULT_LAYOUT_3D if args.dims == 3 else DEFAULT_LAYOUT_2D)
    try:
        TrialSpec(method=Method.NA, task=args.task, device=args.device, layout=layout, policy=args.policy,
                  dims=args.dims)
    except IAGFError as exc:
        print(f"smoke: {exc}", file=sys.stderr)
        return 2
    mode = "" if args.dims == 2 else f", {args.dims}-D on layout {layout}"
    print(f"smoke: task {args.task}, {args.device}, policy {args.policy}, seed {args.seed}{mode}")
    print(f"{'method':8s} {'outcome':10s} {'sim [s]':>8s} {'wall [s]':>8s} {'RTF':>6s} "
          f"{'TCT [s]':>8s} {'disagr.':>8s} {'align [s]':>9s} {'min m':>7s} {'warn':>4s}")
    for method in Method:
        spec = TrialSpec(method=method, task=args.task, device=args.device, seed=args.seed,
                         timeout_s=args.timeout, policy=args.policy, layout=layout, dims=args.dims)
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
        if trial.outcome != TrialOutcome.SUCCESS:
            failures.append(f"{method.value}: outcome {trial.outcome}")
        if warn:
            failures.append(f"{method.value}: {warn} MuJoCo warnings")
        bad = [k for k, v in m.items() if not math.isfinite(v)]
        if bad:
            failures.append(f"{method.value}: non-finite metrics {bad}")
        if method.applies_field and not any(s.applied for s in trial.samples):
            failures.append(f"{method.value}: the guidance force never acted")
        if not method.applies_field and any(s.applied for s in trial.samples):
            failures.append(f"{method.value}: a guidance force acted outside IAGF-SA")
    if failures:
        print("smoke: FAILED", *failures, sep="\n  ", file=sys.stderr)
        return 1
    print("smoke: ok")
    return 0


def add_evaluate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "evaluate",
        help="the paper's protocol with simulated participants: metrics, statistics, figures, H1/H2 table",
    )
    p.add_argument("--participants", type=int, default=12, help="simulated participants (paper: 12)")
    p.add_argument("--seed", type=int, default=0, help="study seed (schedules, layouts, operators)")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="local worker processes")
    p.add_argument("--out", default="runs/evaluation", help="output folder for tables, figures and report")
    p.add_argument("--timeout", type=float, default=60.0, help="simulated seconds before a trial times out")
    p.add_argument("--tasks-per-scenario", type=int, default=2, help="paper: 2; 1 for a quick run")
    p.add_argument("--policy", default="act", choices=list(POLICIES))
    p.add_argument("--scenarios", default="S1,S2,S3", help="comma-separated scenarios to run (default all)")
    p.add_argument("--dims", type=int, default=2, choices=[2, 3],
                   help="2: the paper's planar protocol (default); 3: the 3-D mode beyond the paper")
    p.add_argument("--layout", default=None,
                   help="desk layout (default: 'default' in 2-D, 'shelf' in 3-D; it must support --dims)")
    p.add_argument("--ray", metavar="ADDRESS", default=None,
                   help="run the trials on a Ray cluster (optional extra: pip install 'iagf-sa[ray]')")
    p.set_defaults(func=run_evaluate)


def run_evaluate(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from iagf.errors import IAGFError
    from participants.evaluate import EvaluationConfig, evaluate, jobs, summary_table
    from participants.storage import TrialStatus

    try:
        cfg = EvaluationConfig(participants=args.participants, seed=args.seed, trial_timeout_s=args.timeout,
                               policy=args.policy, tasks_per_scenario=args.tasks_per_scenario,
                               scenarios=tuple(s.strip() for s in args.scenarios.split(",") if s.strip()),
                               dims=args.dims, layout=args.layout)
    except IAGFError as exc:
        print(f"evaluate: {exc}", file=sys.stderr)
        return 2
    n = len(jobs(cfg))
    mode = "" if cfg.dims == 2 else f" in 3-D on layout {cfg.layout_name}"
    print(f"evaluate: {cfg.participants} simulated participants, {n} trials{mode}, {args.workers} worker(s) "
          f"-> {args.out}")
    t0 = time.perf_counter()
    result = evaluate(cfg, args.out, workers=args.workers, ray_address=args.ray,
                      progress=lambda it: tqdm(it, total=n, unit="trial", file=sys.stderr))
    wall = time.perf_counter() - t0
    print(summary_table(result.hypotheses))
    timeouts = sum(1 for r in result.rows if r["status"] == TrialStatus.TIMEOUT)
    print(f"evaluate: {n} trials ({timeouts} timeouts) in {wall:.1f} s; report: {result.files['report']}")
    return 0
