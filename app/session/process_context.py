"""The loop processes' ``multiprocessing`` context: a fork server with the loop's modules loaded.

A fork of the threaded server is unsafe, so loop processes come from a ``forkserver`` that
imported :data:`LOOP_PRELOAD` once (MuJoCo, pinocchio, the compiled kernels, the ACT network);
each session's process then starts without loading them. One context per server process.
"""

from __future__ import annotations

import threading
from typing import Any

#: Modules the loop processes' fork server imports once (:mod:`app.session.loop_warm`: the
#: compiled kernels and the ACT network), so each session's process starts with them.
LOOP_PRELOAD = ("app.session.loop_process", "app.session.trial_engine", "app.session.loop_warm")
_MP_LOCK = threading.Lock()
_MP_CTX: Any = None


def mp_context() -> Any:
    """The ``forkserver`` multiprocessing context (made once, thread-safe)."""
    global _MP_CTX
    with _MP_LOCK:
        if _MP_CTX is None:
            import multiprocessing

            ctx = multiprocessing.get_context("forkserver")
            ctx.set_forkserver_preload(list(LOOP_PRELOAD))
            _MP_CTX = ctx
        return _MP_CTX


def prewarm_loop_processes() -> None:
    """Start the loop processes' fork server now (it imports MuJoCo, pinocchio and the
    pipeline once, a few seconds), so the first session does not wait for it."""
    mp_context()
    from multiprocessing import forkserver

    forkserver.ensure_running()
