"""``iagf-sa serve``: the browser app on one port (uvicorn + FastAPI, viser behind it)."""

from __future__ import annotations

import argparse
import contextlib
import logging
import sys

from app.cli.choices import ISOLATIONS, METHODS, POLICIES
from iagf.methods import Method


def add_serve(sub: argparse._SubParsersAction) -> None:
    """Register the ``serve`` subcommand."""
    p = sub.add_parser("serve", help="serve the browser app (free play: steer the simulated Panda)")
    p.add_argument("--host", default="127.0.0.1",
                   help="interface to listen on (0.0.0.0 in a container) [default: 127.0.0.1]")
    p.add_argument("--port", type=int, default=8080, help="port to listen on [default: 8080]")
    p.add_argument("--method", default=Method.IAGF_SA.value, choices=METHODS,
                   help="method a new session starts with [default: IAGF-SA]")
    p.add_argument("--layout", default=None, metavar="NAME",
                   help="desk layout of free play, e.g. 'singular' (an item by the base column "
                        "and one near the edge of reach, to feel SinGF) or 'shelf' (3-D only: "
                        "an item on a raised shelf above one on the desk) "
                        "[default: default; with --dims 3: shelf]")
    p.add_argument("--dims", type=int, default=2, choices=(2, 3),
                   help="free play in the paper's planar protocol (2) or in the 3-D field mode "
                        "(3: the command, the field and Eq. 1 in x, y and z); the researcher "
                        "panel's '3-D field' toggle switches a session [default: 2]")
    p.add_argument("--allow-origin", action="append", default=[], metavar="URL",
                   help="extra page origin allowed to open the websockets (repeatable)")
    p.add_argument("--allow-host", action="append", default=[], metavar="NAME",
                   help="host name this server answers besides localhost, 127.0.0.1, ::1 and the "
                        "--host address (repeatable; the name in the address bar, e.g. "
                        "study.example.org; '*' turns the check off). Requests naming any other "
                        "host are refused: the DNS-rebinding defence")
    p.add_argument("--cors-origin", action="append", default=[], metavar="URL",
                   help="origin allowed cross-origin HTTP reads (repeatable; none by default)")
    p.add_argument("--isolation", default="process", choices=ISOLATIONS,
                   help="where each free-play session's 1 kHz loop runs: its own process (own "
                        "interpreter lock) or a thread of the server [default: process]")
    p.add_argument("--max-sessions", type=int, default=16, help="concurrent tabs [default: 16]")
    p.add_argument("--realtime-sessions", type=int, default=None, metavar="N",
                   help="sessions whose loops run at full priority; later ones run best-effort "
                        "at a lower priority [default: 2 per CPU core]")
    p.add_argument("--header-timeout", type=float, default=None, metavar="S",
                   help="seconds a client has to send a request's headers before its connection "
                        "is closed (slow or silent clients cannot hold sockets) [default: 10]")
    p.add_argument("--log-level", default="info", choices=("debug", "info", "warning", "error"))
    g = p.add_argument_group("study mode", "run the paper's user study (pages under /study/)")
    g.add_argument("--db", default=None, metavar="PATH|URL",
                   help="study database: a SQLite file or an SQLAlchemy URL; enables study mode")
    g.add_argument("--study-out", default="study-output", metavar="DIR",
                   help="folder for trial recordings (MCAP), exports and analysis [default: study-output]")
    g.add_argument("--study-config", default=None, metavar="FILE",
                   help="protocol of a new study as JSON (StudyConfig.to_json); an existing study "
                        "in --db keeps its own [default: the paper's protocol]")
    g.add_argument("--researcher-token-file", default=None, metavar="FILE",
                   help=f"file holding the researcher credential (else ${TOKEN_ENV}; else a new "
                        "one is written to DIR/researcher-token)")
    g.add_argument("--policy", default="act", choices=POLICIES,
                   help="robot policies in study trials [default: act, the learned ones]")
    g.add_argument("--free-play", action="store_true",
                   help="also serve free play (its method selector and researcher panel) in "
                        "study mode [default: closed; participants reach only /study/]")
    g.add_argument("--public-url", default=None, metavar="URL",
                   help="scheme and host participants' links start with, e.g. "
                        "https://study.example.org (its host is also allowed like --allow-host) "
                        "[default: the address the dashboard is opened at]")
    g.add_argument("--study-rumble", action="store_true",
                   help="gamepad rumble in study trials, the same motion-based rule under every "
                        "method [default: no rumble]")
    p.set_defaults(func=run_serve)


#: Environment variable holding the researcher credential.
TOKEN_ENV = "IAGF_SA_RESEARCHER_TOKEN"


def researcher_token(args: argparse.Namespace) -> tuple[str, str]:
    """The researcher credential and where it came from (never the credential in messages)."""
    import os
    import secrets
    from pathlib import Path

    if args.researcher_token_file:
        path = Path(args.researcher_token_file)
        try:
            return path.read_text(encoding="utf-8").strip(), f"file {path}"
        except OSError as exc:
            raise ValueError(f"--researcher-token-file: cannot read {path}: {exc.strerror}") from None
    if os.environ.get(TOKEN_ENV):
        return os.environ[TOKEN_ENV].strip(), f"${TOKEN_ENV}"
    path = Path(args.study_out) / "researcher-token"
    if path.is_file():
        return path.read_text(encoding="utf-8").strip(), f"file {path}"
    path.parent.mkdir(parents=True, exist_ok=True)
    token = secrets.token_urlsafe(24)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(token + "\n")
    return token, f"new file {path} (mode 600)"


def _env_token() -> str | None:
    """The researcher credential from ${TOKEN_ENV} (None: unset; study mode then uses its own)."""
    import os

    return (os.environ.get(TOKEN_ENV) or "").strip() or None


def study_settings(args: argparse.Namespace):
    """StudySettings from the command line (None without --db); ValueError names the option."""
    if not args.db:
        return None
    from pathlib import Path

    from app.study.settings import StudySettings
    from iagf.errors import IAGFError
    from participants.study import StudyConfig

    config = None
    if args.study_config:
        try:
            config = StudyConfig.from_json(Path(args.study_config).read_text(encoding="utf-8"))
        except OSError as exc:
            raise ValueError(f"--study-config: cannot read {args.study_config}: {exc.strerror}") from None
        except (IAGFError, ValueError, KeyError, TypeError) as exc:
            raise ValueError(f"--study-config: {args.study_config} is not a study protocol: {exc}") from None
    token, source = researcher_token(args)
    try:
        settings = StudySettings(db=args.db, researcher_token=token, output_dir=args.study_out,
                                 config=config, policy=args.policy,
                                 free_play=getattr(args, "free_play", False),
                                 rumble=getattr(args, "study_rumble", False),
                                 public_url=getattr(args, "public_url", None))
    except ValueError as exc:
        if "public_url" in str(exc):
            raise ValueError(f"--public-url: {exc}") from None
        raise ValueError(f"researcher credential from {source}: {exc}") from None
    print(f"IAGF-SA study mode: database {_safe_db(args.db)}, output {args.study_out}, "
          f"researcher credential from {source}", flush=True)
    return settings


def _safe_db(db: str) -> str:
    """The database URL without a password."""
    from urllib.parse import urlsplit, urlunsplit

    if "://" not in db:
        return db
    u = urlsplit(db)
    if u.password:
        netloc = u.netloc.replace(":" + u.password + "@", ":***@")
        return urlunsplit(u._replace(netloc=netloc))
    return db


def allowed_hosts(args: argparse.Namespace) -> tuple[str, ...]:
    """The host names the server answers: the localhost names, the bound address (unless it
    is a wildcard), every --allow-host and the host of --public-url."""
    from urllib.parse import urlsplit

    from app.web.security import LOCAL_HOSTS

    bound = () if args.host in ("0.0.0.0", "::", "") else (args.host,)
    public = getattr(args, "public_url", None)
    public_host = (urlsplit(public).hostname or "",) if public else ()
    names = [*LOCAL_HOSTS, *bound, *getattr(args, "allow_host", []), *public_host]
    return tuple(dict.fromkeys(n.strip() for n in names if n.strip()))


def run_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from app.web.http_timeout import HEADER_TIMEOUT_S, uvicorn_protocols
    from app.web.server import ServerSettings, create_app
    from app.session.settings import SessionSettings
    from app.web.viewer import MAX_VISER_MESSAGE_BYTES

    if not 0 < args.port < 65536:
        print(f"iagf-sa serve: --port must be in 1..65535, got {args.port}", file=sys.stderr)
        return 2
    header_timeout = getattr(args, "header_timeout", None)
    try:
        protocols = uvicorn_protocols(HEADER_TIMEOUT_S if header_timeout is None else header_timeout)
    except ValueError as exc:
        print(f"iagf-sa serve: --header-timeout: {exc}", file=sys.stderr)
        return 2
    logging.basicConfig(level=args.log_level.upper(),
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        settings = ServerSettings(allowed_origins=tuple(args.allow_origin),
                                  allowed_hosts=allowed_hosts(args),
                                  cors_origins=tuple(args.cors_origin),
                                  researcher_token=_env_token(),
                                  session=SessionSettings(
                                      isolation=args.isolation,
                                      realtime_sessions=args.realtime_sessions),
                                  default_method=args.method, max_sessions=args.max_sessions,
                                  dims=getattr(args, "dims", 2), study=study_settings(args))
    except ValueError as exc:
        print(f"iagf-sa serve: {exc}", file=sys.stderr)
        return 2
    from app.session.priority import one_blas_thread
    from app.session.trial_engine import free_play_engines
    from iagf.errors import IAGFError

    try:
        engines = free_play_engines(args.layout, settings.dims)
    except IAGFError as exc:
        print(f"iagf-sa serve: --layout: {exc}", file=sys.stderr)
        return 2
    one_blas_thread()  # the server's own loops (thread isolation) and publishers: no BLAS spinning
    app = create_app(settings, make_engine=engines)
    print(f"IAGF-SA: open http://{'localhost' if args.host in ('0.0.0.0', '::') else args.host}"
          f":{args.port}/" + (" (study: /study/, researcher: /study/researcher)" if args.db else ""),
          flush=True)
    config = uvicorn.Config(
        app, host=args.host, port=args.port, log_level=args.log_level,
        ws_max_size=MAX_VISER_MESSAGE_BYTES, ws_ping_interval=5.0, ws_ping_timeout=5.0,
        # viser's frames are zstd-compressed already and input messages are ~100 bytes:
        # per-message deflate would only cost the server CPU
        ws_per_message_deflate=False,
        **protocols)  # header-read deadline; a close never waits on a peer that stopped reading
    config.load()  # uvicorn's protocol modules, imported before the heap is settled
    from app.web.heap import settle_heap

    settle_heap()  # no long collector pauses once sessions run (see app.web.heap)
    server = uvicorn.Server(config)
    with contextlib.suppress(KeyboardInterrupt):
        server.run()
    return 0 if server.started else 3
