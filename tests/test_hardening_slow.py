"""Slow and stalled clients against a real uvicorn on a loopback port (issue 16, item 9):
connections that never finish their request headers are closed by the header-read deadline
(app.web.http_timeout) while other requests are served, and a viewer that stops reading its viser
websocket is dropped past the proxy's backlog bound (app.web.viewer.ViserHost.proxy), ending its
session, while a reading viewer keeps its own.

Counts and times are bounded; every wait is for something the server does, with a deadline
from :func:`tests.conftest.scaled` that only a hang reaches.
"""

from __future__ import annotations

import asyncio
import logging
import secrets
import socket
import threading
import time

import httpx
import websockets
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from app.web.http_timeout import uvicorn_protocols
from app.web.server import ServerSettings
from app.web.viser_wire import SUBPROTOCOL, auth_message, camera_message_bytes, free_play_tab
from tests.conftest import LiveServer, scaled

CRED = "slow-researcher-credential-" + secrets.token_hex(6)


def wait_until(pred, timeout: float, what: str):
    deadline = time.monotonic() + scaled(timeout)
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def closed_by_server(sock: socket.socket) -> bool:
    """Whether the server has closed this connection (EOF or reset), polling without blocking."""
    sock.settimeout(0.0)
    try:
        return sock.recv(4096) == b""
    except (BlockingIOError, InterruptedError):
        return False
    except OSError:
        return True


# ------------------------------------------------------------------------- header deadline
def test_connections_that_never_finish_their_headers_are_closed_and_others_are_served() -> None:
    timeout = scaled(1.0)  # the server's header deadline in this test [s]
    server = LiveServer(settings=ServerSettings(researcher_token=CRED), with_view=False,
                        uvicorn_options=uvicorn_protocols(timeout)).start()
    socks: list[socket.socket] = []
    try:
        for i in range(40):  # slowloris: a partial request line, then nothing
            s = socket.create_connection(("127.0.0.1", server.port), timeout=10)
            s.sendall(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: " + b"a" * i)
            socks.append(s)
        for _ in range(10):  # connected, never sends a byte
            socks.append(socket.create_connection(("127.0.0.1", server.port), timeout=10))
        # meanwhile a normal request on its own connection is served
        assert httpx.get(f"{server.url}/healthz", timeout=scaled(10)).status_code == 200
        # a client that sends its headers slowly but within the deadline is served
        with socket.create_connection(("127.0.0.1", server.port), timeout=scaled(10)) as slow:
            for part in (b"GET /healthz HTTP/1.1\r\n", b"Host: 127.0.0.1\r\n",
                         b"Connection: close\r\n", b"\r\n"):
                slow.sendall(part)
                time.sleep(timeout / 10)
            reply = b""
            while chunk := slow.recv(4096):
                reply += chunk
            assert reply.startswith(b"HTTP/1.1 200"), reply[:80]
        # every stalled connection is closed by the server once its deadline has passed
        wait_until(lambda: all(closed_by_server(s) for s in socks), 10 + timeout,
                   "the server to close every connection with incomplete headers")
        # and the server still serves
        assert httpx.get(f"{server.url}/healthz", timeout=scaled(10)).status_code == 200
    finally:
        for s in socks:
            s.close()
        server.stop()


def test_the_header_deadline_does_not_cut_a_kept_alive_or_upgraded_connection() -> None:
    timeout = scaled(0.5)
    server = LiveServer(settings=ServerSettings(researcher_token=CRED), with_view=False,
                        uvicorn_options=uvicorn_protocols(timeout)).start()
    try:
        tab, _ = free_play_tab(server.url)
        with connect(f"{server.url.replace('http', 'ws')}/session/{tab}",
                     subprotocols=[SUBPROTOCOL], max_size=None, compression=None) as ws:
            ws.send(camera_message_bytes())
            wait_until(lambda: server.registry.get(tab), 30, "the session")
            time.sleep(3 * timeout)  # past the deadline: the websocket is past its headers
            ws.ping().wait(scaled(10))  # raises if the connection was closed
            assert server.registry.get(tab) is not None
    finally:
        server.stop()


# ----------------------------------------------------------------------- non-reading viewer
class Reader:
    """A viser client on its own thread that reads every frame until told to stop."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.frames = 0
        self.closed: int | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=lambda: asyncio.run(self._go()), daemon=True)
        self._thread.start()

    async def _go(self) -> None:
        try:
            async with websockets.connect(self.url, subprotocols=[SUBPROTOCOL], max_size=None,
                                          compression=None) as ws:
                await ws.send(camera_message_bytes())
                while not self._stop.is_set():
                    try:
                        await asyncio.wait_for(ws.recv(), 0.05)
                    except TimeoutError:
                        continue
                    self.frames += 1
        except ConnectionClosed as e:
            self.closed = e.rcvd.code if e.rcvd else 1006

    def close(self) -> None:
        self._stop.set()
        self._thread.join(scaled(10))


def test_a_viewer_that_stops_reading_is_dropped_and_a_reading_one_is_not(caplog) -> None:
    bound = 6 << 20  # above the initial scene (one ~3.7 MB frame), far below a minute's stream
    # no keepalive pings on either side: the bound alone must end the stalled viewer
    server = LiveServer(settings=ServerSettings(researcher_token=CRED, viewer_backlog_bytes=bound),
                        uvicorn_options={"ws_ping_interval": None}).start()
    ws_base = server.url.replace("http", "ws")
    caplog.set_level(logging.WARNING, logger="iagf.app.web.viewer")
    inputs = []
    reader = None
    stalled = None
    try:
        good, good_key = free_play_tab(server.url)
        bad, bad_key = free_play_tab(server.url)
        reader = Reader(f"{ws_base}/session/{good}")
        # the stalled viewer: a tiny receive buffer, a one-message queue, never reads
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        sock.connect(("127.0.0.1", server.port))
        stalled = connect(f"{ws_base}/session/{bad}", sock=sock, subprotocols=[SUBPROTOCOL],
                          max_size=None, compression=None, max_queue=1,
                          ping_interval=None)
        stalled.send(camera_message_bytes())
        for tab, key in ((good, good_key), (bad, bad_key)):  # the page's input socket: the
            iws = connect(f"{ws_base}/ws/input?tab={tab}")   # scene is built and streamed
            iws.send(auth_message(key))
            inputs.append(iws)
        wait_until(lambda: server.registry.get(good) and server.registry.get(bad), 60,
                   "both sessions")
        # the stalled viewer's backlog passes the bound: its session ends
        ended = wait_until(lambda: next((s for s in server.registry.ended if s["id"] == bad), None),
                           120, "the stalled viewer's session to end")
        assert ended["end_reason"], ended
        assert any("viewer not reading" in r.getMessage() for r in caplog.records)
        # the reading viewer keeps its session and keeps receiving
        frames = reader.frames
        wait_until(lambda: reader.frames > frames, 30, "the reading viewer's next frame")
        live = server.registry.get(good)
        assert live is not None and live.status()["alive"] and reader.closed is None
        # reading now, the stalled client finds the server's close after its backlog
        code = None
        deadline = time.monotonic() + scaled(30)
        while code is None and time.monotonic() < deadline:
            try:
                stalled.recv(timeout=1)
            except TimeoutError:
                continue
            except ConnectionClosed as e:
                code = e.rcvd.code if e.rcvd else 1006
        assert code in (1013, 1006)  # 1006: aborted, the close frame was not read in time
    finally:
        for ws in inputs:
            ws.close()
        if stalled is not None:
            stalled.close()
        if reader is not None:
            reader.close()
        server.stop()
