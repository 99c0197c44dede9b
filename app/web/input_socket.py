"""The input websocket: a tab's operator input in, its session's state back.

``WS /ws/input?tab=…`` (routed by :func:`app.web.server.create_app`, which checks the Origin
and the tab id first). Its first message must be ``{"type": "auth", "key": <the tab's key>}``
(:class:`app.web.security.TabKeys`), within :data:`AUTH_WAIT_S`; then the socket waits for the
tab's session (:func:`await_session`) and :func:`serve_input` validates each message
(:func:`app.session.input.parse_input_message`, under a :class:`app.session.rate_cap.RateCap`),
hands it to the session and sends the session's state messages back, latest first: a full
outbox drops its oldest message (state messages supersede each other). Close codes: 4401 bad
auth, 4404 no session, 4409 a newer connection took over the tab, 1013 too many waiting.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import time
from typing import Any

from fastapi import WebSocket
from starlette.websockets import WebSocketDisconnect, WebSocketState

from app.session.input import MAX_MESSAGE_BYTES, InputRejected, parse_input_message
from app.session.rate_cap import RateCap
from app.session.registry import SessionRegistry, TooManyWaiting
from app.web.security import TabKeys, short

log = logging.getLogger("iagf.app.web.server")

#: How long an input websocket may take to send its ``auth`` message [s].
AUTH_WAIT_S = 10.0


async def serve_input_socket(ws: WebSocket, tab: str, *, keys: TabKeys, registry: SessionRegistry,
                             session_wait_s: float) -> None:
    """An accepted input websocket of ``tab``: authenticate, await the session (at most
    ``session_wait_s`` [s]), then serve its input until either side closes."""
    try:
        authed = await asyncio.wait_for(authenticate(ws, tab, keys), AUTH_WAIT_S)
    except TimeoutError:
        await close_with_reason(ws, 4401, f"no auth message within {AUTH_WAIT_S:.0f} s")
        return
    if not authed:
        return
    session = await await_session(ws, registry, tab, session_wait_s)
    if session is None:
        return
    if authed.get("software_gl", False):
        session.software_gl = True  # the publisher lights this tab's scene for it
    await serve_input(ws, session)


async def close_with_reason(ws: WebSocket, code: int, reason: str, *, fatal: bool = True) -> None:
    """Tell the page why (an error message), then close with ``code`` and ``reason``."""
    with contextlib.suppress(RuntimeError, WebSocketDisconnect):
        await ws.send_text(json.dumps({"type": "error", "fatal": fatal, "error": reason}))
        await ws.close(code=code, reason=reason)


async def authenticate(ws: WebSocket, tab: str, keys: TabKeys) -> dict | None:
    """Read the first message: it must be ``{"type": "auth", "key": <tab's key>}``, optionally
    with ``"software_gl": true | false`` (the page's browser draws WebGL in software); anything
    else closes the socket (4401, the reason says what was wrong) and returns None. Returns the
    accepted message."""
    m = await ws.receive()
    if m["type"] == "websocket.disconnect":
        return False
    raw = m.get("text")
    if raw is None:
        raw = (m.get("bytes") or b"").decode("utf-8", "replace")
    if len(raw) > MAX_MESSAGE_BYTES:
        await close_with_reason(ws, 4401, "the auth message is too large")
        return False
    try:
        obj = json.loads(raw)
    except (ValueError, RecursionError):
        obj = None
    if not isinstance(obj, dict) or obj.get("type") != "auth" or "key" not in obj:
        await close_with_reason(ws, 4401, 'the first message must be {"type": "auth", "key": …}')
        return None
    if not isinstance(obj.get("software_gl", False), bool):
        await close_with_reason(ws, 4401, f"software_gl must be true or false, got {obj['software_gl']!r:.40}")
        return None
    if not keys.check(tab, obj["key"]):
        log.warning("input websocket for tab %s refused: wrong key", short(tab))
        await close_with_reason(ws, 4401, "wrong input key for this tab")
        return None
    return obj


async def await_session(ws: WebSocket, registry: SessionRegistry, tab: str,
                         timeout: float) -> Any:
    """The tab's session, awaited without a thread; None when it did not come within
    ``timeout`` [s] (the page is told), the client left (the wait is cancelled at once) or too
    many others wait. Messages the client sends meanwhile are dropped (no session to take
    them)."""

    async def client_left() -> None:
        while (await ws.receive())["type"] != "websocket.disconnect":
            pass

    waiter = asyncio.create_task(registry.wait_for_async(tab, timeout))
    watcher = asyncio.create_task(client_left())
    try:
        await asyncio.wait([waiter, watcher], return_when=asyncio.FIRST_COMPLETED)
        left = watcher.done()
    finally:
        for t in (waiter, watcher):
            if not t.done():
                t.cancel()
        await asyncio.gather(waiter, watcher, return_exceptions=True)
    if not waiter.cancelled() and waiter.exception() is None:
        session = waiter.result()
        if session is None:
            await close_with_reason(ws, 4404, "no session for this tab")
        elif left:
            return None  # the client left just as the session came
        return session
    if not waiter.cancelled() and isinstance(waiter.exception(), TooManyWaiting):
        await close_with_reason(ws, 1013, "too many connections waiting for a session; try again")
    return None


async def serve_input(ws: WebSocket, session: Any) -> None:
    """Receive, validate and enqueue input; send the session's state back (latest wins)."""
    loop = asyncio.get_running_loop()
    outbox: asyncio.Queue[dict[str, Any]] = asyncio.Queue(maxsize=32)

    def put(msg: dict[str, Any]) -> None:
        if outbox.full():
            with contextlib.suppress(asyncio.QueueEmpty):
                outbox.get_nowait()  # drop the oldest: state messages supersede each other
        outbox.put_nowait(msg)

    def sink(msg: dict[str, Any]) -> None:
        with contextlib.suppress(RuntimeError):  # loop closed during shutdown
            loop.call_soon_threadsafe(put, msg)

    async def sender() -> None:
        while True:
            msg = await outbox.get()
            await ws.send_text(json.dumps(msg))
            if msg.get("type") == "ended":
                await ws.close(code=1000, reason="session ended")
                return

    rate = RateCap()
    tab = session.tab
    rejected = 0
    last_log = 0.0
    connection = session.input_connected(sink)
    send_task = asyncio.create_task(sender())
    try:
        await ws.send_text(json.dumps({"type": "hello", "session": short(tab), "method": session.method,
                                       "lease_ms": session.settings.lease_s * 1e3,
                                       "max_bytes": MAX_MESSAGE_BYTES}))
        while True:
            m = await ws.receive()
            if m["type"] == "websocket.disconnect":
                break
            raw = m.get("text")
            if raw is None:
                raw = m.get("bytes") or b""
            now = time.perf_counter()
            try:
                if not rate.allow(now):
                    raise InputRejected(f"rate cap exceeded ({rate.rate:.0f} messages/s)")
                msg = parse_input_message(raw)
            except InputRejected as exc:
                rejected += 1
                if now - last_log > 1.0:
                    log.warning("session %s: input rejected (%d so far): %s", short(tab),
                                rejected, exc)
                    last_log = now
                put({"type": "error", "error": str(exc), "rejected": rejected})
                continue
            if not session.submit(msg, now, connection=connection):
                await close_with_reason(ws, 4409, "a newer connection took over this tab's input")
                break
    except WebSocketDisconnect:
        pass
    finally:
        session.input_disconnected(sink)
        send_task.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await send_task
        if ws.application_state != WebSocketState.DISCONNECTED:
            with contextlib.suppress(RuntimeError, WebSocketDisconnect):  # the client left first
                await ws.close()


__all__ = ["AUTH_WAIT_S", "await_session", "authenticate", "close_with_reason", "serve_input",
           "serve_input_socket"]
