"""``iagf-sa collect`` and ``iagf-sa train``: demonstrations in the simulator, then the learned
policies and command encoder (see :mod:`iagf.demos`, :mod:`iagf.policies.train`).

``--dims 3``: 3-D demonstrations (default folder ``demos3/``) and the 3-D weights
``act3``/``encoder3`` with ``MODEL_CARD_3D.md``; without it everything is planar, as before.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from iagf.errors import IAGFError

DEFAULT_DEMOS = Path("demos")
DEFAULT_DEMOS_3D = Path("demos3")


def _demos_dir(path: Path | None, dims: int) -> Path:
    if path is not None:
        return path
    return DEFAULT_DEMOS if dims == 2 else DEFAULT_DEMOS_3D


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("collect", help="collect demonstrations for every goal in the simulator")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: demos/, demos3/ with --dims 3)")
    p.add_argument("--reps", type=int, default=6, help="episodes per goal × style × layout (default 6)")
    p.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    p.add_argument("--dims", type=int, choices=(2, 3), default=2,
                   help="2: planar (default); 3: 3-D demonstrations (layouts shelf, default, mirrored)")
    p.add_argument("--layouts", default=None,
                   help="comma-separated layouts (default: default,mirrored; 3-D: shelf,default,mirrored)")
    p.set_defaults(func=_collect)

    t = sub.add_parser("train", help="train the ACT policies and the command encoder (CPU, a few minutes)")
    t.add_argument("--demos", type=Path, default=None, help="demonstrations folder (default: demos/, demos3/ with --dims 3)")
    t.add_argument("--out", type=Path, default=None, help="weights folder (default: the packaged iagf/policies/weights)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--dims", type=int, choices=(2, 3), default=None,
                   help="2 or 3: must match the demonstrations (default: theirs; 3 writes act3/encoder3)")
    t.add_argument("--threads", type=int, default=2,
                   help="torch CPU threads (default 2; 1 on a machine whose cores are busy)")
    t.add_argument("--no-validate", action="store_true", help="skip the held-out validation and model card")
    t.set_defaults(func=_train)


def _collect(args: argparse.Namespace) -> int:
    from iagf.demos import collect

    out = _demos_dir(args.out, args.dims)
    layouts = None if args.layouts is None else tuple(s.strip() for s in args.layouts.split(",") if s.strip())
    m = collect(out, reps=args.reps, seed=args.seed, dims=args.dims, layouts=layouts)
    kind = "" if args.dims == 2 else "3-D "
    print(f"wrote {m['counts']['total']} {kind}demonstrations to {out} "
          f"({m['counts']['success']} grasped the goal); manifest: {out / 'manifest.json'}")
    return 0


def _train(args: argparse.Namespace) -> int:
    try:
        import torch  # noqa: F401  (training only; `make run` does not install it)
    except ImportError:
        raise IAGFError("training needs PyTorch, which the runtime install (make run) leaves out: "
                        "pip install -e '.[train]' (or make install-test)") from None
    from iagf.policies.card import write_model_card
    from iagf.policies.train import TrainOptions, train_all

    demos = _demos_dir(args.demos, args.dims or 2)
    summary = train_all(demos, args.out, options=TrainOptions(seed=args.seed, threads=args.threads),
                        dims=args.dims)
    kind = "" if summary["dims"] == 2 else " 3-D policies"
    print(f"trained{kind} in {summary['seconds']:.0f} s: ACT val L1 per goal "
          f"{summary['act']['training']['val_l1_per_goal']}, "
          f"encoder val accuracy {summary['encoder']['training']['val_goal_accuracy_sim_enc_only']:.3f}")
    if not args.no_validate:
        path = write_model_card(summary, args.out)
        print(f"model card: {path}")
    else:
        print(json.dumps({k: summary[k] for k in ("seconds", "n_params")}))
    return 0
