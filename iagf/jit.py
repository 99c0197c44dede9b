"""Compiling the 1 kHz and decision-rate kernels with numba, cached on disk.

:func:`compiled` is ``numba.njit(cache=True, nogil=True)`` with two differences:

* **The cache follows every kernel a function calls.** numba keys a cached function on its own
  bytecode and its own file's time stamp, not on the compiled functions it calls from other
  files, whose machine code it inlines: after an edit (or an update) of, say, the ACT forward in
  ``iagf/policies/act_kernel.py``, the planar decision step compiled from
  ``iagf/decision_kernel.py`` would go on running the old forward from the cache. Here each
  function's cache key also holds :func:`kernel_sources_fingerprint` of its top-level package:
  any change to a file of that package that defines a compiled kernel compiles its kernels
  afresh (once; the cache keeps the result).
* **A read-only install still runs.** Where numba finds no writable cache location (a
  read-only install and a read-only home), the function is compiled in the process (~1–3 s at
  import) with a warning, instead of the import failing; set ``NUMBA_CACHE_DIR`` to a writable
  folder to keep the compiled code.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numba
from numba.core.caching import FunctionCache
from numba.core.dispatcher import Dispatcher

log = logging.getLogger("iagf.jit")

#: What marks a source file as defining a compiled kernel (this module's decorator in use).
KERNEL_MARK = b"@compiled("


@functools.cache
def kernel_sources_fingerprint(where: Path) -> str:
    """sha256 (hex) over the relative path and bytes of every ``.py`` file under the package
    folder ``where`` that defines a compiled kernel (contains :data:`KERNEL_MARK`), in path
    order: it changes with any edit to any kernel of the package, whatever imports what. For a
    single ``.py`` file (a module outside any package), that file's alone."""
    where = Path(where)
    files = [where] if where.is_file() else sorted(where.rglob("*.py"))
    root = where.parent if where.is_file() else where
    h = hashlib.sha256()
    for path in files:
        data = path.read_bytes()
        if KERNEL_MARK in data:
            h.update(path.relative_to(root).as_posix().encode() + b"\0")
            h.update(hashlib.sha256(data).digest())
    return h.hexdigest()


def _kernel_sources(fn: Callable) -> Path:
    """What :func:`kernel_sources_fingerprint` reads for ``fn``: the folder of its top-level
    package, or its own file outside a package."""
    top = sys.modules.get(fn.__module__.partition(".")[0])
    where = getattr(top, "__path__", None)
    return Path(list(where)[0]) if where else Path(fn.__code__.co_filename)


class _KernelCache(FunctionCache):
    """numba's on-disk cache of one function, its index key extended with the fingerprint of
    its package's kernel sources (module docstring)."""

    def __init__(self, py_func: Callable, fingerprint: str) -> None:
        self._fingerprint = fingerprint
        super().__init__(py_func)

    def _index_key(self, sig, codegen):
        return (*super()._index_key(sig, codegen), self._fingerprint)


def compiled(signature: Any = None) -> Callable[[Callable], Any]:
    """Decorator: the function compiled by numba (eagerly for ``signature``, else at first
    call), cached on disk under its package's kernel fingerprint (module docstring)."""

    def wrap(fn: Callable) -> Any:
        disp = numba.njit(nogil=True)(fn)
        if not isinstance(disp, Dispatcher):  # NUMBA_DISABLE_JIT: the Python function
            return disp
        try:
            disp._cache = _KernelCache(fn, kernel_sources_fingerprint(_kernel_sources(fn)))
        except RuntimeError as exc:  # numba: "cannot cache function …: no locator available"
            log.warning("no writable cache for %s (%s): compiling it in this process",
                        fn.__qualname__, exc)
        if signature is not None:  # as numba.njit(signature) does: compile now, and only that
            from numba.core import typeinfer

            with typeinfer.register_dispatcher(disp):
                disp.compile(signature)
            disp.disable_compile()
        return disp

    return wrap
