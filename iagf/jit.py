"""Compiling the 1 kHz and decision-rate kernels with numba, cached on disk.

:func:`compiled` is ``numba.njit(cache=True, nogil=True)``, with one fallback: where numba finds
no writable cache location (a read-only install and a read-only home), the function is
compiled in the process (~1–3 s at import) with a warning, instead of the import failing; set
``NUMBA_CACHE_DIR`` to a writable folder to keep the compiled code.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import numba

log = logging.getLogger("iagf.jit")


def compiled(signature: Any = None) -> Callable[[Callable], Any]:
    """Decorator: the function compiled by numba (eagerly for ``signature``, else at first call)."""

    def wrap(fn: Callable) -> Any:
        args = () if signature is None else (signature,)
        try:
            return numba.njit(*args, cache=True, nogil=True)(fn)
        except RuntimeError as exc:  # numba: "cannot cache function …: no locator available"
            log.warning("no writable cache for %s (%s): compiling it in this process",
                        fn.__qualname__, exc)
            return numba.njit(*args, cache=False, nogil=True)(fn)

    return wrap
