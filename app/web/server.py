"""The FastAPI app: one port for the user.

Routes:
    GET  /                 the free-play page (viser's client + our injected input script),
                           with a server-made tab id and that tab's input key in its body
    GET  /session/{tab}    the same page (a new tab id and key; the script moves the page to
                           its tab's path)
    GET  /static/{name}    our input script and stylesheet (web_assets/)
    GET  /healthz          liveness: {"status": "ok", "sessions": n}
    GET  /api/sessions     live sessions (state, loop timing, lease) and recently ended ones
    GET  /api/sessions/{id}   (both researcher-only: ``Authorization: Bearer <credential>``)
    WS   /session/{tab}    the tab's viser websocket, proxied to the internal viser server
    WS   /ws/input?tab=…   the tab's operator input (JSON, see :mod:`app.session.input`); its first
                           message must be ``{"type": "auth", "key": <the tab's key>}``

Both websockets check ``Origin``: a browser page may connect only from this server's own origin
(or one listed in ``allowed_origins``); clients that send no Origin (not a browser) pass. Every
HTTP request and websocket must name an allowed host (``Host``; ``allowed_hosts``, default the
localhost names): the DNS-rebinding defence.

In study mode free play is closed unless the study settings open it (``free_play``): ``/``,
``/session/{tab}`` and its websocket answer 403, so a participant meets only the study pages.

Edge defences (:mod:`app.web.security`): HTTP bodies over ``max_body_bytes`` get 413; CORS headers
only for the explicit ``cors_origins`` (none by default); tab ids and tokens are redacted from
every log line.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import re
import threading
import time
from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import urlsplit

from fastapi import Depends, FastAPI, HTTPException, Query, WebSocket
from fastapi.responses import HTMLResponse, Response

from app.session.engine import EngineFactory
from app.session.plan import ViewFactory
from app.session.registry import SessionRegistry
from app.session.settings import Isolation, SessionSettings
from app.web.input_socket import serve_input_socket
from app.web.page import STATIC_FILES, WEB_ASSETS, render_page
from app.web.security import (LOCAL_HOSTS, MAX_BODY_BYTES, AllowedHosts, BodySizeLimit, TabKeys,
                              add_cors, check_credential, install_log_redaction, origin_allowed,
                              researcher_dependency)
from app.web.viewer import MAX_VIEWER_BACKLOG_BYTES, ViserHost
from iagf.methods import Method

log = logging.getLogger("iagf.app.web.server")

#: What a tab id looks like (the page makes 22 url-safe base64 characters).
TAB_RE = re.compile(r"^[A-Za-z0-9_-]{16,64}$")
#: How long an input websocket waits for its tab's session to appear [s].
SESSION_WAIT_S = 30.0
#: The method names a free-play session may start with.
METHODS = tuple(m.value for m in Method)


@dataclass(frozen=True)
class ServerSettings:
    """Options of :func:`create_app` (keyword-only, frozen)."""

    allowed_origins: tuple[str, ...] = ()
    session: SessionSettings = field(default_factory=SessionSettings)
    default_method: str = Method.IAGF_SA.value
    max_sessions: int = 16
    session_wait_s: float = SESSION_WAIT_S  # an input websocket waits this long for its tab [s]
    study: Any = None  # app.study.settings.StudySettings: study mode (routes under /study/)
    #: The researcher credential (Bearer) of /api/sessions; None: the study's credential in
    #: study mode, else researcher routes refuse every request.
    researcher_token: str | None = field(default=None, repr=False)
    #: Origins allowed cross-origin HTTP reads (CORS); none by default.
    cors_origins: tuple[str, ...] = ()
    max_body_bytes: int = MAX_BODY_BYTES  # largest HTTP request body [bytes]
    #: Host names (``Host`` header, port ignored) this server answers; "*" turns the check off.
    allowed_hosts: tuple[str, ...] = LOCAL_HOSTS
    #: Most of viser's data waiting for one browser [bytes]; a browser that stops reading is
    #: dropped past it (close code 1013), ending its session (app.web.viewer.ViserHost.proxy).
    viewer_backlog_bytes: int = MAX_VIEWER_BACKLOG_BYTES
    #: Free play's mode: 2 = the paper's planar protocol, 3 = the 3-D field mode;
    #: the engines (``create_app``'s make_engine) must be of this mode. Studies stay planar.
    dims: int = 2

    @property
    def free_play_open(self) -> bool:
        """Free play is served: always outside study mode; in it only if the study opens it."""
        return self.study is None or bool(getattr(self.study, "free_play", False))

    @property
    def credential(self) -> str | None:
        """The researcher credential in effect."""
        if self.researcher_token is not None:
            return self.researcher_token
        return getattr(self.study, "researcher_token", None)

    def __post_init__(self) -> None:
        check_credential(self.researcher_token)
        if not isinstance(self.viewer_backlog_bytes, int) or self.viewer_backlog_bytes < 1:
            raise ValueError(f"viewer_backlog_bytes must be a positive integer, got {self.viewer_backlog_bytes!r}")
        if not isinstance(self.max_body_bytes, int) or self.max_body_bytes < 1:
            raise ValueError(f"max_body_bytes must be a positive integer, got {self.max_body_bytes!r}")
        if isinstance(self.dims, bool) or self.dims not in (2, 3):
            raise ValueError(f"dims must be 2 (planar) or 3, got {self.dims!r}")
        if self.default_method not in METHODS:
            raise ValueError(f"default_method must be one of {METHODS}, got {self.default_method!r}")
        if not self.allowed_hosts or not all(isinstance(h, str) and h.strip()
                                             for h in self.allowed_hosts):
            raise ValueError(f"allowed_hosts must be non-empty host names, got {self.allowed_hosts!r}")
        for o in (*self.allowed_origins, *self.cors_origins):
            parts = urlsplit(o)
            if parts.scheme not in ("http", "https") or not parts.netloc or parts.path not in ("", "/"):
                raise ValueError(f"allowed origin must look like http(s)://host[:port], got {o!r}")


class App:
    """The server's state: the viser host and the session registry."""

    def __init__(self, settings: ServerSettings, make_engine: EngineFactory,
                 make_view: ViewFactory | None, *, plan_for: Any = None) -> None:
        self.settings = settings
        self.registry = SessionRegistry(
            make_engine=make_engine, make_view=make_view, settings=settings.session,
            default_method=settings.default_method, max_sessions=settings.max_sessions,
            plan_for=plan_for)
        self.host = ViserHost(on_claimed=self._claimed, on_released=self._released)
        if settings.session.isolation == Isolation.PROCESS:
            from app.session.process_context import prewarm_loop_processes

            threading.Thread(target=prewarm_loop_processes, name="loop-prewarm",
                             daemon=True).start()
        self.started_at = time.time()

    # viser threads call these; they must not block viser's event loop. The registry runs
    # each tab's claims and releases in order on that tab's lifecycle thread.
    def _claimed(self, tab: str, client: Any) -> None:
        self.registry.claim(tab, client)

    def _released(self, tab: str, client: Any) -> None:
        self.registry.release(tab, client)

    def close(self) -> None:
        self.registry.close_all()
        self.host.stop()


def _default_engine(dims: int = 2) -> EngineFactory:
    from app.session.trial_engine import free_play_engines, make_trial_engine

    return make_trial_engine if dims == 2 else free_play_engines(None, dims)


def _default_view() -> ViewFactory:
    from app.view.session_view import SessionView

    return SessionView


def create_app(
    settings: ServerSettings | None = None,
    *,
    make_engine: EngineFactory | None = None,
    make_view: ViewFactory | None = None,
    with_view: bool = True,
) -> FastAPI:
    """Build the app. ``make_engine(method)`` makes a session's simulation (default: the
    trial pipeline); ``make_view(client, session)`` its scene (default: the Panda scene with
    the field overlay and the researcher panel; ``with_view=False``: none, for API tests)."""
    settings = settings or ServerSettings()
    engine = make_engine or _default_engine(settings.dims)
    engine_dims = getattr(engine, "dims", 2)
    if engine_dims != settings.dims:
        raise ValueError(f"ServerSettings.dims is {settings.dims} but make_engine builds "
                         f"{engine_dims}-D engines")
    view = make_view or (_default_view() if with_view else None)

    running: App | None = None  # the server's state while it runs (set by the lifespan)
    study: Any = None  # the composed study (app.study.compose.Study), study mode only

    def state() -> App:
        assert running is not None, "the app is not running (its lifespan has not started)"
        return running

    @contextlib.asynccontextmanager
    async def lifespan(api: FastAPI) -> AsyncIterator[None]:
        nonlocal running
        install_log_redaction()  # after uvicorn configured its loggers
        running = App(settings, engine, view,
                      plan_for=None if study is None else study.live.plan_for)
        api.state.iagf = running  # for tests and tools that inspect a running app
        try:
            yield
        finally:
            await asyncio.to_thread(running.close)
            if study is not None:
                study.close()

    api = FastAPI(title="IAGF-SA", version="0.1.0", lifespan=lifespan)
    api.add_middleware(BodySizeLimit, max_bytes=settings.max_body_bytes)
    add_cors(api, settings.cors_origins)
    api.add_middleware(AllowedHosts, hosts=settings.allowed_hosts)  # outermost: checked first
    install_log_redaction()
    researcher = researcher_dependency(settings.credential)
    tab_keys = TabKeys()
    api.state.tab_keys = tab_keys  # for tests and tools that drive a tab's input

    async def refused(ws: WebSocket, tab: str, what: str) -> bool:
        """Close (and say True for) a websocket from a foreign Origin or with a malformed tab id."""
        if not origin_allowed(ws.headers, settings.allowed_origins):
            log.warning("%s websocket refused: Origin %r not allowed", what, ws.headers.get("origin"))
            await ws.close(code=1008, reason="origin not allowed")
            return True
        if not TAB_RE.match(tab):
            await ws.close(code=1008, reason="tab must be 16-64 characters [A-Za-z0-9_-]")
            return True
        return False

    async def serve_viser(ws: WebSocket, tab: str) -> None:
        """Check and accept a tab's viser websocket, then proxy it (study pages use it too)."""
        st = state()
        if await refused(ws, tab, "viser"):
            return
        wanted = st.host.subprotocol
        offered = ws.scope.get("subprotocols") or []
        if wanted not in offered:
            log.warning("viser websocket refused: client offered %s, server is %s", offered, wanted)
            await ws.close(code=1002, reason=f"viewer version mismatch: need {wanted}")
            return
        await ws.accept(subprotocol=wanted)
        await st.host.proxy(ws, tab, max_backlog_bytes=st.settings.viewer_backlog_bytes)

    if settings.study is not None:
        from app.study.compose import open_study

        study = open_study(settings.study, tab_keys=tab_keys, sessions=lambda: state().registry,
                           serve_viser=serve_viser)
        api.include_router(study.router)
    api.state.study = study  # for tests and tools that inspect the study

    def free_play_page() -> HTMLResponse:
        """The free-play page with a new server-made tab id and its input key (or 403)."""
        if not settings.free_play_open:
            return HTMLResponse(_CLOSED_PAGE, status_code=403)
        from app.session.registry import new_tab_id

        tab = new_tab_id()
        html = render_page(title="IAGF-SA · free play", page="free-play",
                           script_attrs={"tab": tab, "key": tab_keys.key_for(tab)})
        return HTMLResponse(html, headers={"Cache-Control": "no-store"})

    @api.get("/", response_class=HTMLResponse, include_in_schema=False)
    async def index() -> HTMLResponse:
        return free_play_page()

    @api.get("/session/{tab}", response_class=HTMLResponse, include_in_schema=False)
    async def session_page(tab: str) -> HTMLResponse:
        return free_play_page()

    static_cache: dict[str, bytes] = {}

    @api.get("/static/{name}", include_in_schema=False)
    async def static(name: str) -> Response:
        if name not in STATIC_FILES:
            raise HTTPException(status_code=404, detail=f"no static file {name!r}")
        if name not in static_cache:
            static_cache[name] = (WEB_ASSETS / name).read_bytes()
        return Response(static_cache[name], media_type=STATIC_FILES[name],
                        headers={"Cache-Control": "no-cache"})

    @api.get("/healthz")
    async def healthz() -> dict[str, Any]:
        st = state()
        return {"status": "ok", "sessions": len(st.registry.live()),
                "uptime_s": round(time.time() - st.started_at, 3)}

    @api.get("/api/sessions", dependencies=[Depends(researcher)])
    async def sessions() -> dict[str, Any]:
        st = state()
        live = [s.status() for s in st.registry.live()]
        return {"live": live, "ended": list(st.registry.ended)}

    @api.get("/api/sessions/{tab}", dependencies=[Depends(researcher)])
    async def session_status(tab: str) -> dict[str, Any]:
        st = state()
        s = st.registry.get(tab)
        if s is not None:
            return s.status()
        ended = st.registry.find_ended(tab)
        if ended is not None:
            return ended
        raise HTTPException(status_code=404, detail="no such session")

    @api.websocket("/session/{tab}")
    async def viser_ws(ws: WebSocket, tab: str) -> None:
        if not settings.free_play_open:
            await ws.close(code=1008, reason="free play is closed in study mode")
            return
        await serve_viser(ws, tab)

    @api.websocket("/ws/input")
    async def input_ws(ws: WebSocket, tab: str = Query("")) -> None:
        st = state()
        if await refused(ws, tab, "input"):
            return
        await ws.accept()
        await serve_input_socket(ws, tab, keys=tab_keys, registry=st.registry,
                                 session_wait_s=settings.session_wait_s)

    return api


_CLOSED_PAGE = """<!doctype html><meta charset="utf-8"><title>Not available</title>
<main style="font:16px system-ui;margin:3em auto;max-width:34em"><h1>Free play is closed</h1>
<p>This server runs a user study. Open the personal study link you were given.</p></main>"""
