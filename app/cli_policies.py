"""``iagf-sa collect`` and ``iagf-sa train``: demonstrations in the simulator, then the learned
policies and command encoder (see :mod:`iagf.demos`, :mod:`iagf.policies.train`)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

DEFAULT_DEMOS = Path("demos")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("collect", help="collect demonstrations for every goal in the simulator")
    p.add_argument("--out", type=Path, default=DEFAULT_DEMOS, help="output folder (default: demos/)")
    p.add_argument("--reps", type=int, default=6, help="episodes per goal × style × layout (default 6)")
    p.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    p.set_defaults(func=_collect)

    t = sub.add_parser("train", help="train the ACT policies and the command encoder (CPU, a few minutes)")
    t.add_argument("--demos", type=Path, default=DEFAULT_DEMOS, help="demonstrations folder (default: demos/)")
    t.add_argument("--out", type=Path, default=None, help="weights folder (default: the packaged iagf/policies/weights)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--no-validate", action="store_true", help="skip the held-out validation and model card")
    t.set_defaults(func=_train)


def _collect(args: argparse.Namespace) -> int:
    from iagf.demos import collect

    m = collect(args.out, reps=args.reps, seed=args.seed)
    print(f"wrote {m['counts']['total']} demonstrations to {args.out} "
          f"({m['counts']['success']} grasped the goal); manifest: {args.out / 'manifest.json'}")
    return 0


def _train(args: argparse.Namespace) -> int:
    from iagf.policies.card import write_model_card
    from iagf.policies.train import TrainOptions, train_all

    summary = train_all(args.demos, args.out, options=TrainOptions(seed=args.seed))
    print(f"trained in {summary['seconds']:.0f} s: ACT val L1 per goal {summary['act']['training']['val_l1_per_goal']}, "
          f"encoder val accuracy {summary['encoder']['training']['val_goal_accuracy_sim_enc_only']:.3f}")
    if not args.no_validate:
        path = write_model_card(summary, args.out)
        print(f"model card: {path}")
    else:
        print(json.dumps({k: summary[k] for k in ("seconds", "n_params")}))
    return 0
