"""``iagf-sa serve``: the browser app on one port (uvicorn + FastAPI, viser behind it)."""

from __future__ import annotations

import argparse
import logging
import os
import sys

#: Environment variable holding the researcher credential (never a command-line argument:
#: those show in process lists).
RESEARCHER_TOKEN_ENV = "IAGF_RESEARCHER_TOKEN"


def add_serve(sub: argparse._SubParsersAction) -> None:
    """Register the ``serve`` subcommand."""
    p = sub.add_parser("serve", help="serve the browser app (free play: steer the simulated Panda)")
    p.add_argument("--host", default="127.0.0.1",
                   help="interface to listen on (0.0.0.0 in a container) [default: 127.0.0.1]")
    p.add_argument("--port", type=int, default=8080, help="port to listen on [default: 8080]")
    p.add_argument("--method", default="IAGF-SA", choices=("NA", "SA", "IAGF-SA"),
                   help="method a new session starts with [default: IAGF-SA]")
    p.add_argument("--allow-origin", action="append", default=[], metavar="URL",
                   help="extra page origin allowed to open the websockets (repeatable)")
    p.add_argument("--cors-origin", action="append", default=[], metavar="URL",
                   help="origin allowed cross-origin HTTP reads (repeatable; none by default)")
    p.add_argument("--max-sessions", type=int, default=16, help="concurrent tabs [default: 16]")
    p.add_argument("--log-level", default="info", choices=("debug", "info", "warning", "error"))
    p.set_defaults(func=run_serve)


def run_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from app.server import ServerSettings, create_app
    from app.viewer import MAX_VISER_MESSAGE_BYTES

    if not 0 < args.port < 65536:
        print(f"iagf-sa serve: --port must be in 1..65535, got {args.port}", file=sys.stderr)
        return 2
    logging.basicConfig(level=args.log_level.upper(),
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    # The control loops need the GIL back within a tick: hand it over every 0.5 ms (default 5 ms).
    sys.setswitchinterval(5e-4)
    try:
        settings = ServerSettings(allowed_origins=tuple(args.allow_origin),
                                  cors_origins=tuple(args.cors_origin),
                                  researcher_token=os.environ.get(RESEARCHER_TOKEN_ENV) or None,
                                  default_method=args.method, max_sessions=args.max_sessions)
    except ValueError as exc:
        print(f"iagf-sa serve: {exc}", file=sys.stderr)
        return 2
    app = create_app(settings)
    print(f"IAGF-SA: open http://{'localhost' if args.host in ('0.0.0.0', '::') else args.host}"
          f":{args.port}/", flush=True)
    uvicorn.run(app, host=args.host, port=args.port, log_level=args.log_level,
                ws_max_size=MAX_VISER_MESSAGE_BYTES, ws_ping_interval=5.0, ws_ping_timeout=5.0)
    return 0
