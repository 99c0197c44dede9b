"""The ``iagf-sa`` command line.

Each subcommand lives in its own function and is registered in :data:`SUBCOMMANDS`;
``iagf-sa --help`` lists them.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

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


from app import cli_policies  # noqa: E402  (collect, train)

REGISTRARS: list[Callable[[argparse._SubParsersAction], None]] = [_add_demo, cli_policies.register]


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
