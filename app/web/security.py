"""The server's edge defences: the researcher credential, an HTTP body cap, CORS, log redaction.

* :func:`researcher_dependency` — a FastAPI dependency that requires
  ``Authorization: Bearer <credential>`` (compared in constant time with
  :func:`hmac.compare_digest`). With no credential configured every researcher route refuses
  (401): there is no default password.
* :class:`BodySizeLimit` — a pure ASGI middleware that answers 413 to any HTTP request whose body
  is larger than ``max_bytes`` (by its ``Content-Length``, or counted while it streams in when
  the client sends it chunked); websockets cap their messages themselves.
* :func:`add_cors` — CORS for an explicit list of origins only; with an empty list (the default)
  no CORS header is ever sent, so browsers refuse every cross-origin read.
* :func:`origin_allowed` — a websocket's ``Origin`` check: the server's own origin or a listed
  one (clients that send no Origin, not browsers, pass).
* :class:`RedactSecrets` — a :class:`logging.Filter` that rewrites log records so that tab ids
  (``/session/<tab>``, ``/api/sessions/<tab>``, ``?tab=<tab>``), participant tokens (``#t=<token>``,
  ``X-Participant-Token``) and Bearer credentials never reach a log line, whichever logger
  (ours, uvicorn's access and error logs) wrote them.
"""

from __future__ import annotations

import hmac
import json
import logging
import re
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any
from urllib.parse import urlsplit

from fastapi import FastAPI, Header, HTTPException

#: Largest accepted HTTP request body [bytes]; the largest legitimate one (a questionnaire form
#: or a trial report) is about 2 KiB.
MAX_BODY_BYTES = 64 * 1024
#: Shortest accepted researcher credential [characters].
MIN_CREDENTIAL_CHARS = 16

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]


def short(tab: str) -> str:
    """A tab id as it may appear in logs (a prefix: the whole id is the tab's input capability)."""
    return tab[:6] + "…"


def check_credential(token: str | None) -> None:
    """Raise ValueError unless ``token`` is None (researcher routes off) or long enough."""
    if token is not None and (not isinstance(token, str) or len(token) < MIN_CREDENTIAL_CHARS):
        raise ValueError(f"the researcher credential must be a string of at least "
                         f"{MIN_CREDENTIAL_CHARS} characters")


def researcher_dependency(token: str | None) -> Callable[..., None]:
    """A FastAPI dependency requiring ``Authorization: Bearer <token>`` (401 otherwise)."""
    check_credential(token)
    expected = token.encode() if token is not None else None

    def require_researcher(authorization: str | None = Header(default=None)) -> None:
        given = b""
        if authorization and authorization.startswith("Bearer "):
            given = authorization[len("Bearer "):].encode("utf-8", "replace")
        # compare even when nothing is configured, so timing does not tell the two apart
        ok = hmac.compare_digest(given, expected or b"\0" * MIN_CREDENTIAL_CHARS)
        if expected is None or not ok:
            detail = ("researcher credential required" if expected is not None
                      else "researcher routes are disabled: no researcher credential configured")
            raise HTTPException(401, detail=detail, headers={"WWW-Authenticate": "Bearer"})

    return require_researcher


class BodySizeLimit:
    """ASGI middleware: HTTP request bodies over ``max_bytes`` get 413 and never reach a route."""

    def __init__(self, app: ASGIApp, *, max_bytes: int = MAX_BODY_BYTES) -> None:
        if not isinstance(max_bytes, int) or max_bytes < 1:
            raise ValueError(f"max_bytes must be a positive integer, got {max_bytes!r}")
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        length = None
        for name, value in scope.get("headers", ()):
            if name == b"content-length":
                try:
                    length = int(value)
                except ValueError:
                    await self._refuse(send, 400, "Content-Length is not an integer")
                    return
        if length is not None and length > self.max_bytes:
            log.warning("refused a %d-byte request body to %s (cap %d)", length,
                        redact(scope.get("path", "")), self.max_bytes)
            await self._refuse(send, 413, f"request body of {length} bytes exceeds the "
                                          f"{self.max_bytes}-byte cap")
            return
        if length is not None:
            await self.app(scope, receive, send)  # the server enforces the declared framing
            return
        # No Content-Length (chunked): read the body up to the cap first, then replay it.
        body: list[Message] = []
        seen = 0
        while True:
            message = await receive()
            if message["type"] != "http.request":
                return  # the client went away
            seen += len(message.get("body", b""))
            if seen > self.max_bytes:
                log.warning("refused a streamed request body to %s over %d bytes",
                            redact(scope.get("path", "")), self.max_bytes)
                await self._refuse(send, 413, f"request body exceeds the {self.max_bytes}-byte cap")
                return
            body.append(message)
            if not message.get("more_body", False):
                break

        async def replay() -> Message:
            if body:
                return body.pop(0)
            return await receive()

        await self.app(scope, replay, send)

    @staticmethod
    async def _refuse(send: Send, status: int, detail: str) -> None:
        body = json.dumps({"detail": detail}).encode()
        await send({"type": "http.response.start", "status": status,
                    "headers": [(b"content-type", b"application/json"),
                                (b"content-length", str(len(body)).encode()),
                                (b"connection", b"close")]})
        await send({"type": "http.response.body", "body": body})


class TabKeys:
    """Per-tab input credentials: ``key_for(tab) = HMAC-SHA256(server secret, tab)``.

    A tab id alone (it appears in the page's address) no longer lets anyone drive or watch a
    session: its input websocket must also present the tab's key, which only the server can
    make. The free-play page gets its server-made tab id and key inside the page body; a study
    trial's key goes only to the participant who bound it (``POST …/trials/{i}/live``, sent
    with their token). Keys are never in a URL, so never in an access log. The secret is new
    for each server process (keys of an earlier run are void).
    """

    def __init__(self, secret: bytes | None = None) -> None:
        import secrets as _secrets

        self._secret = secret if secret is not None else _secrets.token_bytes(32)

    def key_for(self, tab: str) -> str:
        """The tab's key (43 url-safe characters)."""
        import base64

        mac = hmac.new(self._secret, tab.encode("utf-8", "replace"), "sha256").digest()
        return base64.urlsafe_b64encode(mac).rstrip(b"=").decode()

    def check(self, tab: str, key: object) -> bool:
        """True when ``key`` is the tab's key (constant-time comparison)."""
        if not isinstance(key, str) or len(key) > 128:
            return False
        return hmac.compare_digest(key.encode("utf-8", "replace"), self.key_for(tab).encode())


#: Host names a server accepts in ``Host`` by default (besides the address it is bound to).
LOCAL_HOSTS = ("localhost", "127.0.0.1", "::1")


def host_name(value: str) -> str:
    """The host name of a ``Host`` header value (port dropped, brackets off, lower case)."""
    value = value.strip().lower()
    if value.startswith("["):  # [::1]:8080
        return value[1:value.find("]")] if "]" in value else value
    if value.count(":") == 1:
        return value.split(":", 1)[0]
    return value


class AllowedHosts:
    """ASGI middleware: HTTP requests and websockets whose ``Host`` is not an allowed name are
    refused (HTTP 400 naming the host; websocket close 1008 before the handshake completes).

    It is the defence against DNS rebinding: a foreign site that points its own name at this
    server's address makes the victim's browser send ``Host: <foreign name>`` (and a matching
    ``Origin``, which an Origin check alone then accepts). Names compare case-insensitively,
    without the port; ``"*"`` in ``hosts`` turns the check off.
    """

    def __init__(self, app: ASGIApp, *, hosts: tuple[str, ...]) -> None:
        self.app = app
        self.hosts = frozenset(host_name(h) for h in hosts)
        self.any = "*" in hosts

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if self.any or scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        given = [v.decode("latin-1") for n, v in scope.get("headers", ()) if n == b"host"]
        if len(given) == 1 and host_name(given[0]) in self.hosts:
            await self.app(scope, receive, send)
            return
        shown = ", ".join(given)[:80] if given else "(none)"
        log.warning("refused a request for host %r (allowed: %s)", shown, sorted(self.hosts))
        if scope["type"] == "websocket":
            await send({"type": "websocket.close", "code": 1008,
                        "reason": "host not allowed"})
            return
        body = json.dumps({"detail": f"Host {shown!r} is not an allowed host name of this "
                                     f"server (allowed: {sorted(self.hosts)}; see --allow-host)"}
                          ).encode()
        await send({"type": "http.response.start", "status": 400,
                    "headers": [(b"content-type", b"application/json"),
                                (b"content-length", str(len(body)).encode()),
                                (b"connection", b"close")]})
        await send({"type": "http.response.body", "body": body})


def add_cors(api: FastAPI, origins: tuple[str, ...]) -> None:
    """Allow cross-origin requests from exactly ``origins`` (none: add nothing at all)."""
    if not origins:
        return
    from fastapi.middleware.cors import CORSMiddleware

    api.add_middleware(CORSMiddleware, allow_origins=list(origins), allow_credentials=False,
                       allow_methods=["GET", "POST"],
                       allow_headers=["Authorization", "Content-Type", "X-Participant-Token"])


def origin_allowed(headers: Any, allowed: tuple[str, ...]) -> bool:
    """True when the websocket's Origin is this server's own origin or an allowed one."""
    origin = headers.get("origin")
    if origin is None:
        return True  # not a browser; a browser always sends Origin on websockets
    origin = origin.rstrip("/").lower()
    if origin in (o.rstrip("/").lower() for o in allowed):
        return True
    host = (headers.get("host") or "").lower()
    parts = urlsplit(origin)
    return bool(host) and parts.scheme in ("http", "https") and parts.netloc == host


_SECRETS = (
    (re.compile(r"(/sessions?/)[A-Za-z0-9_-]{6,}"), r"\1<tab>"),
    (re.compile(r"(/live/)[A-Za-z0-9_-]{6,}"), r"\1<tab>"),
    # any other path segment shaped like a server-made id (16+ url-safe characters, not all
    # lower-case letters as route words are): a tab id wherever a route puts it
    (re.compile(r"(?<=/)(?=[A-Za-z0-9_-]*[A-Z0-9_-])[A-Za-z0-9_-]{16,}(?=[/?#\s\"']|$)"), "<id>"),
    (re.compile(r"([?&]tab=)[^&\s\"']+"), r"\1<tab>"),
    (re.compile(r"(#t=)[^&\s\"']+"), r"\1<token>"),
    (re.compile(r"([?&](?:t|token|key)=)[^&\s\"']+"), r"\1<token>"),
    (re.compile(r"(\"key\"\s*:\s*\")[^\"]+"), r"\1<key>"),
    (re.compile(r"(Bearer\s+)\S+", re.IGNORECASE), r"\1<credential>"),
    (re.compile(r"(X-Participant-Token['\"]?\s*[:=,]\s*['\"]?)[^'\"\s,)]+", re.IGNORECASE),
     r"\1<token>"),
)


def redact(text: str) -> str:
    """``text`` with tab ids, participant tokens and Bearer credentials replaced."""
    for pattern, repl in _SECRETS:
        text = pattern.sub(repl, text)
    return text


class RedactSecrets(logging.Filter):
    """Rewrite each record so that its formatted line carries no secret.

    The record keeps its shape: each string argument is redacted in place (uvicorn's access
    formatter unpacks ``record.args`` as ``(client, method, path, version, status)``, so they
    must stay a tuple of five), and the message template is redacted too. Only when a secret
    would still appear after that (it sits inside a non-string argument's ``str``) is the
    record's message replaced by the redacted line, with its ``%`` escaped and ``args = ()``.
    """

    def filter(self, record: logging.LogRecord) -> bool:
        try:
            message = record.getMessage()
        except Exception:  # a broken format string: leave it to logging's own error report
            return True
        clean = redact(message)
        if clean == message:
            return True
        if isinstance(record.msg, str):
            record.msg = redact(record.msg)
        if isinstance(record.args, tuple):
            record.args = tuple(redact(a) if isinstance(a, str) else a for a in record.args)
        elif isinstance(record.args, dict):
            record.args = {k: redact(v) if isinstance(v, str) else v
                           for k, v in record.args.items()}
        try:
            again = record.getMessage()
        except Exception:
            again = None
        if again is None or redact(again) != again:
            if record.name == "uvicorn.access" and isinstance(record.args, tuple):
                # keep the five arguments the access formatter unpacks; blank what leaks
                record.args = tuple(a if isinstance(a, (int, float)) or redact(str(a)) == str(a)
                                    else "<redacted>" for a in record.args)
            else:
                record.msg, record.args = clean.replace("%", "%%"), ()
        return True


#: Loggers whose records pass through :class:`RedactSecrets` (uvicorn's access log has the
#: request path; its error log the websocket paths).
REDACTED_LOGGERS = ("uvicorn.access", "uvicorn.error", "uvicorn", "iagf", "fastapi")


def install_log_redaction() -> None:
    """Attach :class:`RedactSecrets` to the loggers that may see request paths (idempotent).

    A filter on a logger applies to records created on that logger only, so it is attached to
    each named logger and to every handler of the root logger (records propagated from child
    loggers pass the root's handlers' filters)."""
    names = set(REDACTED_LOGGERS) | {n for n in logging.root.manager.loggerDict
                                     if n.split(".")[0] in ("iagf", "uvicorn", "participants")}
    targets: list[logging.Filterer] = [logging.getLogger(n) for n in sorted(names)]
    targets += list(logging.getLogger().handlers)
    for target in targets:
        if not any(isinstance(f, RedactSecrets) for f in target.filters):
            target.addFilter(RedactSecrets())


log = logging.getLogger("iagf.app.web.security")
