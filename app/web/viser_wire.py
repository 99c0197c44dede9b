"""A headless viser client speaking viser's wire protocol (for API tests and the benchmark).

It opens a tab's viser websocket through our proxy exactly as the browser's viser client does
(subprotocol ``viser-v<version>``), sends the first camera message — viser only reports a
client to the application after its first ``ViewerCameraMessage`` — and then reads the
server's frames. Server frames are viser's hybrid format: two little-endian uint64 sizes, a
zstd-compressed msgpack list of messages, then raw binary buffers. :meth:`frames` decodes each
frame's message list so a caller can count scene updates of one node.
"""

from __future__ import annotations

import struct
import threading
from collections.abc import AsyncIterator
from typing import Any

import msgspec
import viser
import zstandard
from viser import _messages

SUBPROTOCOL = f"viser-v{viser.__version__}"


def _fast_pose_message(base: type, field: str) -> type:
    """``base`` (viser's ``SetPositionMessage`` or ``SetOrientationMessage``) with a direct
    ``as_serializable_dict``: the same dict (``name``, ``field``, ``owner``, ``type``; floats)
    as viser's generic one, which walks the dataclass's type hints for every message (tens of
    them per scene update; figures in benchmarks/README.md). Same class name, fields,
    entity markers and redundancy key, so the message buffer coalesces it with viser's own."""

    def as_serializable_dict(self: Any, binary_buffers: list | None = None) -> dict[str, Any]:
        return {"name": self.name, field: tuple([float(v) for v in getattr(self, field)]),
                "owner": self.owner, "type": base.__name__}

    cls = type(base.__name__, (base,), {"as_serializable_dict": as_serializable_dict,
                                        "__module__": __name__, "__doc__": base.__doc__})
    return cls


#: Drop-in for viser's pose messages (identical on the wire; see :func:`_fast_pose_message`).
SetPositionMessage = _fast_pose_message(_messages.SetPositionMessage, "position")
SetOrientationMessage = _fast_pose_message(_messages.SetOrientationMessage, "wxyz")


def camera_message_bytes() -> bytes:
    """A valid first ViewerCameraMessage, msgpack-encoded as the browser client sends it."""
    msg = _messages.ViewerCameraMessage(
        wxyz=(1.0, 0.0, 0.0, 0.0), position=(-0.45, 0.0, 1.15), fov=1.0, near=0.01, far=100.0,
        image_height=720, image_width=1280, look_at=(0.5, 0.0, 0.0), up_direction=(0.0, 0.0, 1.0),
    )
    return msgspec.msgpack.encode(msg.as_serializable_dict())


_local = threading.local()


def _decompressor() -> zstandard.ZstdDecompressor:
    """This thread's zstd decompressor: python-zstandard documents its (de)compressor objects as
    not safe to use from several threads at once, and spectator tests read two clients."""
    d = getattr(_local, "dctx", None)
    if d is None:
        d = _local.dctx = zstandard.ZstdDecompressor()
    return d


def decode_frame(frame: bytes) -> list[dict[str, Any]]:
    """The message dicts in one server frame (a list of ``{"messages": [...]}`` windows;
    binary buffers left out). Safe to call from several threads."""
    raw_size, comp_size = struct.unpack_from("<QQ", frame, 0)
    payload = _decompressor().decompress(frame[16:16 + comp_size], max_output_size=raw_size)
    out = msgspec.msgpack.decode(payload)
    windows = out if isinstance(out, list) else [out]
    msgs: list[dict[str, Any]] = []
    for w in windows:
        if isinstance(w, dict) and isinstance(w.get("messages"), list):
            msgs.extend(m for m in w["messages"] if isinstance(m, dict))
        elif isinstance(w, dict):
            msgs.append(w)
    return msgs


def frame_names(frame: bytes) -> set[str]:
    """Scene-node names a frame's messages touch."""
    return {m["name"] for m in decode_frame(frame) if isinstance(m.get("name"), str)}


async def viser_frames(ws: Any) -> AsyncIterator[bytes]:
    """Binary frames from an open ``websockets`` connection."""
    async for data in ws:
        if isinstance(data, bytes):
            yield data


def free_play_tab(base_url: str, *, timeout: float = 30.0) -> tuple[str, str]:
    """A tab id and its input key from the server's free-play page at ``base_url`` (what the
    page's script reads from its ``data-tab`` and ``data-key`` attributes)."""
    import re

    import httpx

    html = httpx.get(base_url.rstrip("/") + "/", timeout=timeout).text
    tab = re.search(r'data-tab="([A-Za-z0-9_-]+)"', html)
    key = re.search(r'data-key="([A-Za-z0-9_-]+)"', html)
    if tab is None or key is None:
        raise RuntimeError(f"{base_url} served no free-play page (is free play closed?)")
    return tab.group(1), key.group(1)


def auth_message(key: str) -> str:
    """The first message of an input websocket: the tab's key."""
    import json

    return json.dumps({"type": "auth", "key": key})
