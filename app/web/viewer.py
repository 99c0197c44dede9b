"""The viser server behind our one port, and the websocket proxy in front of it.

viser is not an ASGI app: it runs its own HTTP + websocket server. We start it on an internal
loopback port (port 0: the OS picks a free one; always read ``server.get_port()``) and proxy
each browser tab's viser websocket through our FastAPI route, forwarding the
``viser-v<version>`` subprotocol. The user only ever sees our port.

Which viser client belongs to which tab: the proxy opens upstream connections one at a time
under a lock and waits for viser's ``on_client_connect`` to report the new client before the
next one may connect, so each upstream connection is claimed by exactly the tab that opened it.
A client that connects to the internal port directly (not through the proxy) gets no session.
"""

from __future__ import annotations

import asyncio
import collections
import concurrent.futures
import contextlib
import logging
import threading
import time
from collections.abc import Callable

import viser
import websockets
from starlette.websockets import WebSocket, WebSocketDisconnect, WebSocketState

from app.session.rate_cap import RateCap
from app.session.priority import name_os_thread

log = logging.getLogger("iagf.app.web.viewer")


from app.web.security import short  # noqa: E402  (re-exported: a tab id as logs may show it)

#: Largest message accepted from a browser for viser [bytes] (camera, GUI updates are small).
MAX_VISER_MESSAGE_BYTES = 1 << 20
#: Messages per second [1/s] and burst accepted from one browser for viser (a camera drag or a
#: slider sends ~60/s); a flood above it is dropped with a log line, the tab stays connected.
VISER_RATE_PER_S = 300.0
VISER_RATE_BURST = 300.0
#: How long the proxy waits for viser to report a proxied connection [s].
CLAIM_TIMEOUT_S = 10.0
#: Default bound [bytes] on viser's messages waiting for one browser: the initial scene (arm
#: and desk meshes, ~2–4 MiB) several times over, so a slow link loads it; a browser that
#: stops reading is dropped past it (:meth:`ViserHost.proxy`).
MAX_VIEWER_BACKLOG_BYTES = 16 << 20
#: Close code of a browser dropped for not reading (1013: "try again later").
NOT_READING_CODE = 1013

#: The operating-system name of viser's event-loop thread (``/proc``, ``top -H``, ``py-spy``).
VISER_THREAD_NAME = "viser"

OnClient = Callable[[str, viser.ClientHandle], None]


_background: set[asyncio.Task] = set()
"""Tasks closing upstream websockets (kept referenced until done)."""

class ViserHost:
    """Owns the internal :class:`viser.ViserServer` and maps its clients to tab ids.

    ``on_claimed(tab, client)`` runs (in a viser thread) when a proxied connection is known;
    ``on_released(tab, client)`` when that client disconnects. Both must return quickly.
    """

    def __init__(self, *, on_claimed: OnClient, on_released: OnClient) -> None:
        self.server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        self.server.gui.configure_theme(
            titlebar_content=None,
            control_width="medium",
            dark_mode=False,
            show_logo=False,
            show_share_button=False,
            brand_color=(33, 78, 140),
        )
        self._on_claimed = on_claimed
        self._on_released = on_released
        self._lock = threading.Lock()
        self._pending: tuple[str, concurrent.futures.Future[int]] | None = None
        self._tab_of_client: dict[int, str] = {}
        self._connect_lock = asyncio.Lock()
        # viser's event-loop thread (its websocket writes, its encoding) by name in the OS
        loop = getattr(getattr(self.server, "_websock_server", None), "_background_event_loop",
                       None)
        if loop is not None:
            loop.call_soon_threadsafe(name_os_thread, VISER_THREAD_NAME)
        self.server.on_client_connect(self._client_connected)
        self.server.on_client_disconnect(self._client_disconnected)

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def subprotocol(self) -> str:
        return f"viser-v{viser.__version__}"

    def _client_connected(self, client: viser.ClientHandle) -> None:
        with self._lock:
            pending, self._pending = self._pending, None
        if pending is None or pending[1].done():
            log.warning("viser client %d connected without the proxy; no session",
                        client.client_id)
            return
        tab, fut = pending
        with self._lock:
            self._tab_of_client[client.client_id] = tab
        fut.set_result(client.client_id)
        self._on_claimed(tab, client)

    def _client_disconnected(self, client: viser.ClientHandle) -> None:
        with self._lock:
            tab = self._tab_of_client.pop(client.client_id, None)
        if tab is not None:
            self._on_released(tab, client)

    async def proxy(self, browser: WebSocket, tab: str, *,  # noqa: C901
                    max_backlog_bytes: int = MAX_VIEWER_BACKLOG_BYTES) -> None:
        """Relay one accepted browser websocket to viser until either side closes.

        Relaying starts at once (viser only reports a client after its first messages); the
        connect lock is held until viser has reported this client, so the next tab's upstream
        connection cannot be mistaken for this one.

        Viser's messages wait for the browser in a buffer of at most ``max_backlog_bytes``
        [bytes] (the message being sent included); viser is read on regardless. A browser that
        stops reading lets the buffer fill: past the bound its websocket is closed with
        :data:`NOT_READING_CODE` ("viewer not reading") and the proxy ends, which ends its
        session like any disconnect.
        """
        await self._connect_lock.acquire()
        locked = True
        fut: concurrent.futures.Future[int] = concurrent.futures.Future()
        with self._lock:
            self._pending = (tab, fut)
        try:
            upstream = await websockets.connect(
                f"ws://127.0.0.1:{self.port}",
                subprotocols=[websockets.Subprotocol(self.subprotocol)],
                max_size=None,
                compression=None,
                open_timeout=CLAIM_TIMEOUT_S,
            )
        except (OSError, TimeoutError, websockets.WebSocketException) as exc:
            log.error("tab %s: could not reach viser: %r", short(tab), exc)
            with self._lock:
                self._pending = None
            self._connect_lock.release()
            with contextlib.suppress(RuntimeError, WebSocketDisconnect):
                await browser.close(code=1011, reason="viewer unavailable")
            return

        async def claimed() -> None:
            nonlocal locked
            try:
                await asyncio.wait_for(asyncio.wrap_future(fut), CLAIM_TIMEOUT_S)
            except TimeoutError:
                log.error("tab %s: viser did not report the connection in %.0f s",
                          short(tab), CLAIM_TIMEOUT_S)
                with self._lock:
                    if self._pending is not None and self._pending[1] is fut:
                        self._pending = None
            finally:
                if locked:
                    locked = False
                    self._connect_lock.release()

        rate = RateCap(rate=VISER_RATE_PER_S, burst=VISER_RATE_BURST)
        last_log = 0.0

        async def browser_to_viser() -> None:
            nonlocal last_log
            while True:
                msg = await browser.receive()
                if msg["type"] == "websocket.disconnect":
                    return
                data = msg.get("bytes")
                if data is None:
                    data = msg.get("text") or ""
                if len(data) > MAX_VISER_MESSAGE_BYTES:
                    log.warning("tab %s: dropped a %d-byte viser message (cap %d)", short(tab),
                                len(data), MAX_VISER_MESSAGE_BYTES)
                    continue
                now = time.perf_counter()
                if not rate.allow(now):
                    if now - last_log > 1.0:
                        last_log = now
                        log.warning("tab %s: viser message flood, dropped %d so far (cap %.0f/s)",
                                    short(tab), rate.dropped, rate.rate)
                    continue
                await upstream.send(data)

        backlog: collections.deque[bytes | str] = collections.deque()
        backlog_bytes = 0
        queued = asyncio.Event()
        overflow = asyncio.Event()

        async def viser_to_backlog() -> None:
            nonlocal backlog_bytes
            async for data in upstream:
                backlog.append(data)
                backlog_bytes += len(data)
                queued.set()
                if backlog_bytes > max_backlog_bytes:
                    log.warning("tab %s: viewer not reading (%d bytes waiting, bound %d): closed",
                                short(tab), backlog_bytes, max_backlog_bytes)
                    overflow.set()
                    return

        async def backlog_to_browser() -> None:
            nonlocal backlog_bytes
            while True:
                await queued.wait()
                queued.clear()
                while backlog:
                    data = backlog[0]
                    if isinstance(data, bytes):
                        await browser.send_bytes(data)
                    else:
                        await browser.send_text(data)
                    backlog.popleft()
                    backlog_bytes -= len(data)

        claim = asyncio.create_task(claimed())
        tasks = [asyncio.create_task(browser_to_viser()), asyncio.create_task(viser_to_backlog()),
                 asyncio.create_task(backlog_to_browser())]
        try:
            await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for t in tasks:
                t.cancel()
            results = await asyncio.gather(*tasks, return_exceptions=True)
            for r in results:
                if isinstance(r, Exception) and not isinstance(
                    r, (WebSocketDisconnect, websockets.ConnectionClosed, asyncio.CancelledError)
                ):
                    log.warning("tab %s: proxy ended with %r", short(tab), r)
            claim.cancel()
            await asyncio.wait([claim])  # never swallows a cancellation of this handler itself
            if locked:
                locked = False
                self._connect_lock.release()
            # close viser's side in the background: the handler returns as soon as the browser
            # side is done, and a slow closing handshake upstream delays nobody
            closer = asyncio.create_task(upstream.close())
            _background.add(closer)
            closer.add_done_callback(_background.discard)
            if browser.application_state != WebSocketState.DISCONNECTED:
                code, reason = ((NOT_READING_CODE, "viewer not reading") if overflow.is_set()
                                else (1000, None))
                with contextlib.suppress(RuntimeError, WebSocketDisconnect):
                    await browser.close(code=code, reason=reason)

    def stop(self) -> None:
        self.server.stop()
