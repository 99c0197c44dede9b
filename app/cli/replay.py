"""``iagf-sa replay FILE.mcap``: replay a recorded trial in the browser (:mod:`app.watch.replay_server`).

The file is read and checked before anything is served: a missing file, a file that is not
MCAP, a truncated MCAP file, an MCAP file of another tool or a recording without scene frames
ends the command with exit code 2 and a message naming the problem.
"""

from __future__ import annotations

import argparse
import socket
import sys


def add_replay(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="replay a recorded trial (MCAP) in the browser")
    p.add_argument("file", help="a trial recording (.mcap) written by study mode")
    p.add_argument("--host", default="127.0.0.1", help="interface to listen on (default: loopback)")
    p.add_argument("--port", type=int, default=8090, help="port to listen on (default 8090)")
    p.set_defaults(func=run_replay)


def run_replay(args: argparse.Namespace) -> int:
    import uvicorn

    from app.watch.replay_server import replay_app
    from app.web.viewer import MAX_VISER_MESSAGE_BYTES

    if not 0 < args.port < 65536:
        print(f"iagf-sa replay: error: --port must be in 1..65535, got {args.port}", file=sys.stderr)
        return 2
    api, hub, rid = replay_app(args.file)  # RecordingError (IAGFError) -> exit 2 with the message
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((args.host, args.port))
        except OSError as exc:
            hub.stop()
            print(f"iagf-sa replay: error: cannot listen on {args.host}:{args.port}: {exc}", file=sys.stderr)
            return 2
    print(f"replaying {args.file}: open http://{args.host}:{args.port}/replay/{rid}", flush=True)
    try:
        uvicorn.run(api, host=args.host, port=args.port, log_level="warning",
                    ws_max_size=MAX_VISER_MESSAGE_BYTES, ws_per_message_deflate=False)
    finally:
        hub.stop()
    return 0
