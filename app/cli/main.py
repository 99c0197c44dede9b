"""The ``iagf-sa`` command line.

Each subcommand lives in its own function and is registered in :data:`SUBCOMMANDS`;
``iagf-sa --help`` lists them.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from app.cli.headless import add_evaluate, add_smoke
from app.cli.policies import register as add_policy_commands
from app.cli.replay import add_replay
from app.cli.serve import add_serve
from iagf.errors import IAGFError

Handler = Callable[[argparse.Namespace], int]


def _add_demo(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("field", help="print the guidance field's radial length for a few directions")
    p.add_argument("--confidence", type=float, default=0.8, help="intent confidence C in [0, 1]")
    p.set_defaults(func=_run_field)


def _run_field(args: argparse.Namespace) -> int:
    import numpy as np

    from iagf.config import IAGFConfig
    from iagf.field import intent_field

    cfg = IAGFConfig()
    v_r = np.array([1.0, 0.0])
    print(f"IntGF at C={args.confidence:.2f} (C_th={cfg.C_th}, d1={cfg.d1}); v_r=[1, 0]")
    for deg in (0, 45, 90, 135, 180):
        phi = np.deg2rad(deg)
        v_h = np.array([np.cos(phi), np.sin(phi)])
        s = intent_field(v_h, v_r, C=args.confidence, C_th=cfg.C_th, d1=cfg.d1)
        print(f"  phi={deg:4d} deg  mode={s.mode.name:7s}  d2={s.d2:.3f}  d_h={s.d_h:.3f}")
    return 0


def _add_analyze(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("analyze", help="study statistics, figures and HTML report from a study database")
    p.add_argument("--db", required=True, help="SQLite file or SQLAlchemy URL of the study store")
    p.add_argument("--out", required=True, help="output folder for figures, tables and report.html")
    p.add_argument("--study", default=None, help="study id (default: the latest study)")
    p.add_argument("--export", choices=("none", "full", "anonymised"), default="none",
                   help="also write CSV + Parquet exports under OUT/export")
    p.set_defaults(func=_run_analyze)


def _run_analyze(args: argparse.Namespace) -> int:
    from participants import analysis
    from participants.storage import StudyStore

    store = StudyStore(args.db)
    try:
        ids = store.study_ids()
        if not ids:
            print(f"no study in {args.db}", file=sys.stderr)
            return 1
        sid = args.study or ids[-1]
        if sid not in ids:
            print(f"unknown study {sid!r}; studies: {ids}", file=sys.stderr)
            return 1
        frames = store.frames(sid)
        written = analysis.analyze(frames, args.out)
        if args.export != "none":
            analysis.export(frames, f"{args.out}/export", anonymised=args.export == "anonymised")
        print(f"report: {written['report']}")
        return 0
    finally:
        store.close()


REGISTRARS: list[Callable[[argparse._SubParsersAction], None]] = [
    add_serve,
    _add_demo,
    _add_analyze,
    add_smoke,
    add_evaluate,
    add_policy_commands,
    add_replay,
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="iagf-sa",
        description="IAGF-SA: shared autonomy with the impedance-driven anisotropic guidance field.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for register in REGISTRARS:
        register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except IAGFError as exc:
        print(f"iagf-sa {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
