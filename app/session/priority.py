"""CPU priority of best-effort sessions: the sessions a machine can hold keep real time.

A machine holds a bounded number of served sessions in real time (``benchmarks/serve.py``);
with more, an even share of the CPU would make *every* loop miss ticks. So the first
:attr:`app.session.settings.SessionSettings.realtime_capacity` live sessions run at full
priority and any later one runs *best-effort*: its loop (process or thread) and its scene
publisher run at nice +:data:`BEST_EFFORT_NICE`; on a loaded machine the realtime sessions keep
their 1 kHz loops and the best-effort ones are what degrades. The priority is
decided when a session starts (a best-effort session stays best-effort: an unprivileged
process can lower a priority, never raise it back); the API shows it per session.

Linux ``nice`` is per thread: :func:`lower_thread_priority` raises a thread's nice value (no
privilege needed). Elsewhere than Linux, or where the call is refused, nothing changes (a debug
line says so).
"""

from __future__ import annotations

import logging
import os
import threading

log = logging.getLogger("iagf.app.session.priority")

#: How much lower a best-effort session runs: nice +10 weighs 110 against 1024 at nice 0 (CFS).
BEST_EFFORT_NICE = 10


def lower_thread_priority(increment: int = BEST_EFFORT_NICE,
                          native_id: int | None = None) -> bool:
    """Raise the nice value of thread ``native_id`` (default: the calling thread) by
    ``increment`` (≥ 0); True when it took effect."""
    if increment < 0:
        raise ValueError(f"increment must be >= 0 (only lowering is allowed), got {increment!r}")
    if not hasattr(os, "setpriority") or not os.path.isdir("/proc/self/task"):
        return False
    tid = threading.get_native_id() if native_id is None else native_id
    try:
        now = os.getpriority(os.PRIO_PROCESS, tid)
        os.setpriority(os.PRIO_PROCESS, tid, min(19, now + increment))
    except OSError as exc:
        log.debug("could not lower the priority of thread %d: %s", tid, exc)
        return False
    return True


def thread_nice(native_id: int | None = None) -> int:
    """The nice value of thread ``native_id`` (default: the calling thread)."""
    tid = threading.get_native_id() if native_id is None else native_id
    return os.getpriority(os.PRIO_PROCESS, tid)


def one_blas_thread() -> None:
    """Limit this process's BLAS (OpenBLAS via numpy) to one thread, for the rest of its life.

    The control loop's matrices are tiny (6×7 Jacobians, the policies' 32-wide layers). With
    OpenBLAS's default of one thread per core, some products hand work to a second BLAS thread
    that busy-waits; on a loaded machine that thread is not scheduled and the caller spins, and
    each such decision tick is a burst of missed ticks (figures in benchmarks/README.md).
    """
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)


#: Longest thread name Linux keeps (``/proc/<pid>/task/<tid>/comm``: 15 bytes and a NUL).
OS_THREAD_NAME_MAX = 15


def name_os_thread(name: str | None = None) -> bool:
    """Give the calling thread its name in the operating system too (default: its
    ``threading`` name, cut to :data:`OS_THREAD_NAME_MAX` bytes), so ``top -H``, ``py-spy`` and
    ``/proc/<pid>/task/*/comm`` tell a session's publisher (``pub-…``), receiver (``recv-…``)
    and forwarder (``fwd-…``) apart (``benchmarks/serve.py`` sums the server's CPU by them).
    Python 3.11 names only its own ``threading`` objects. True when it took effect; elsewhere
    than Linux nothing changes."""
    if name is None:
        name = threading.current_thread().name
    if not os.path.isdir("/proc/self/task"):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        pr_set_name = 15  # prctl(PR_SET_NAME, …): the calling thread's name
        raw = name.encode("utf-8", "replace")[:OS_THREAD_NAME_MAX]
        return libc.prctl(pr_set_name, ctypes.c_char_p(raw), 0, 0, 0) == 0
    except (OSError, AttributeError) as exc:
        log.debug("could not name thread %s: %s", name, exc)
        return False
