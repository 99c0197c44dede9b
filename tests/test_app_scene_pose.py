"""The scene's fast pose path sends what viser's own setters send, to a real viser client."""

from __future__ import annotations

import asyncio
import threading
import time

import numpy as np
import pytest
import viser
import websockets

from app.view.pose import POSE_TOL, set_pose
from app.web.viser_wire import SUBPROTOCOL, camera_message_bytes, decode_frame


@pytest.fixture()
def viser_client():
    """A viser server on loopback and one real websocket client reading its frames."""
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    port = server.get_port()
    clients: list[viser.ClientHandle] = []
    connected = threading.Event()
    server.on_client_connect(lambda c: (clients.append(c), connected.set()))
    messages: list[dict] = []
    stop = threading.Event()

    def read() -> None:
        async def go() -> None:
            async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL],
                                          max_size=None, compression=None) as ws:
                await ws.send(camera_message_bytes())
                while not stop.is_set():
                    try:
                        frame = await asyncio.wait_for(ws.recv(), 0.1)
                    except asyncio.TimeoutError:
                        continue
                    if isinstance(frame, bytes):
                        messages.extend(decode_frame(frame))

        asyncio.run(go())

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    assert connected.wait(10), "viser never reported the client"
    yield clients[0], messages
    stop.set()
    reader.join(5)
    server.stop()


def _received(messages: list[dict], name: str, key: str, timeout: float = 5.0) -> list:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = [m[key] for m in list(messages) if m.get("name") == name and key in m]
        if got:
            return got
        time.sleep(0.02)
    return []


def test_set_pose_updates_the_node_and_the_client_like_the_viser_setters(viser_client):
    client, messages = viser_client
    fast = client.scene.add_frame("/fast", show_axes=False)
    slow = client.scene.add_frame("/slow", show_axes=False)
    pos, quat = [0.31, -0.12, 0.45], [0.9238795, 0.0, 0.3826834, 0.0]
    assert set_pose(fast, pos, quat) == 2
    slow.position, slow.wxyz = pos, quat
    client.flush()
    np.testing.assert_allclose(fast.position, slow.position)
    np.testing.assert_allclose(fast.wxyz, slow.wxyz)
    for key in ("position", "wxyz"):
        got_fast = _received(messages, "/fast", key)
        got_slow = _received(messages, "/slow", key)
        assert got_fast and got_slow, f"the client got no {key} message"
        np.testing.assert_allclose(got_fast[-1], got_slow[-1])


def test_set_pose_sends_nothing_for_an_unchanged_pose_and_refuses_non_finite(viser_client):
    client, _ = viser_client
    f = client.scene.add_frame("/f", show_axes=False, position=(0.1, 0.2, 0.3))
    assert set_pose(f, [0.1, 0.2, 0.3 + POSE_TOL / 2], None) == 0
    assert set_pose(f, [0.1, 0.2, 0.31], None) == 1
    with pytest.raises(ValueError, match="non-finite"):
        set_pose(f, [float("nan"), 0.2, 0.3], None)
    np.testing.assert_allclose(f.position, (0.1, 0.2, 0.31))  # the refused pose changed nothing
