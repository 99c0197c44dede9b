"""uvicorn protocols with the two deadlines uvicorn lacks: reading a request's headers, and
closing a websocket whose peer has stopped reading.

- :func:`http_protocol` — an HTTP protocol (httptools) that gives every request at most
  ``header_timeout_s`` seconds from the connection's opening (or the request's first byte, on a
  kept-alive connection) to the end of its headers. A connection that sends nothing, or a
  partial request line and then nothing (slowloris), is closed when the deadline passes; a body
  and a websocket after the headers are not limited by it.
- :class:`WebSocketProtocol` — uvicorn's websocket protocol, except that a close sent while the
  peer is not reading (the transport paused for writing) does not wait for the peer: the close
  frame is queued at once and the connection is aborted ``close_timeout`` seconds later if the
  peer has still not read it (asyncio's ``transport.close()`` would wait for the send buffer to
  drain, i.e. forever, holding the socket).

Pass both to ``uvicorn.Config(http=http_protocol(t), ws=WebSocketProtocol)``; see
:func:`uvicorn_protocols`.
"""

from __future__ import annotations

import asyncio
import math

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol
from uvicorn.protocols.websockets.websockets_sansio_impl import WebSocketsSansIOProtocol

#: Default time a client has to send a request's headers [s]: far longer than a browser needs
#: on a slow link (headers are < 8 KiB: one round trip or a few), short enough that a slowloris
#: client cannot hold the server's sockets.
HEADER_TIMEOUT_S = 10.0


class HeaderTimeoutProtocol(HttpToolsProtocol):
    """httptools protocol with a header-read deadline of ``header_timeout_s`` [s].

    Invariant: while a request's headers are incomplete (including before its first byte on a
    new connection) a timer is armed; it is cancelled at ``on_headers_complete`` and when the
    connection is lost; when it fires the transport is aborted (the peer may not be reading,
    so no response is attempted).
    """

    header_timeout_s: float = HEADER_TIMEOUT_S

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        self._header_timer: asyncio.TimerHandle | None = None
        super().connection_made(transport)
        self._arm_header_timer()

    def on_message_begin(self) -> None:
        super().on_message_begin()
        self._arm_header_timer()

    def on_headers_complete(self) -> None:
        self._cancel_header_timer()
        super().on_headers_complete()

    def connection_lost(self, exc: Exception | None) -> None:
        self._cancel_header_timer()
        super().connection_lost(exc)

    def _arm_header_timer(self) -> None:
        self._cancel_header_timer()
        self._header_timer = self.loop.call_later(self.header_timeout_s, self._header_timeout)

    def _cancel_header_timer(self) -> None:
        timer = getattr(self, "_header_timer", None)
        if timer is not None:
            timer.cancel()
            self._header_timer = None

    def _header_timeout(self) -> None:
        self._header_timer = None
        if not self.transport.is_closing():
            self.logger.debug("%s - request headers not complete in %.1f s: connection closed",
                              "%s:%d" % self.client if self.client else "?", self.header_timeout_s)
            self.transport.abort()


def http_protocol(header_timeout_s: float = HEADER_TIMEOUT_S) -> type[HeaderTimeoutProtocol]:
    """A :class:`HeaderTimeoutProtocol` class with the given header deadline [s] (> 0, finite)."""
    if not (isinstance(header_timeout_s, (int, float)) and 0 < header_timeout_s < math.inf):
        raise ValueError(f"header timeout must be a positive number of seconds, got {header_timeout_s!r}")
    return type("HeaderTimeoutProtocol", (HeaderTimeoutProtocol,),
                {"header_timeout_s": float(header_timeout_s)})


class WebSocketProtocol(WebSocketsSansIOProtocol):
    """uvicorn's sans-I/O websocket protocol whose close never waits on a peer that has
    stopped reading.

    Invariant: a ``websocket.close`` from the app while the transport is paused for writing
    queues the close frame immediately (it is a few bytes) and aborts the transport after
    ``close_timeout`` [s] unless the peer has read up to it and closed first; every other
    message keeps uvicorn's behaviour (it waits until the transport is writable).
    """

    async def send(self, message) -> None:  # type: ignore[override]
        if (message["type"] == "websocket.close" and not self.writable.is_set()
                and self.handshake_complete and self.initial_response is None
                and not self.close_sent and not self.transport.is_closing()):
            code = message.get("code", 1000)
            reason = message.get("reason", "") or ""
            self.queue.put_nowait({"type": "websocket.disconnect", "code": code, "reason": reason})
            self.conn.send_close(code, reason)
            self.transport.write(b"".join(self.conn.data_to_send()))
            self.close_sent = True
            self.close_timer = self.loop.call_later(self.close_timeout, self.transport.abort)
            return
        await super().send(message)


def uvicorn_protocols(header_timeout_s: float = HEADER_TIMEOUT_S) -> dict:
    """``uvicorn.Config`` keyword arguments selecting these protocols."""
    return {"http": http_protocol(header_timeout_s), "ws": WebSocketProtocol}
