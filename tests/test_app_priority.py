"""Realtime and best-effort sessions (app.session.priority): beyond the realtime capacity a session's
loop process, and its scene publisher, run at a lower priority and publish at half the rate;
the interpreter's switch interval is short only while a loop runs in a server thread.

Real app, real loop processes (their nice value read from the kernel), real viser proxy.
"""

from __future__ import annotations

import os
import sys
import threading

import pytest
from fastapi.testclient import TestClient

from app.session.priority import BEST_EFFORT_NICE, lower_thread_priority, thread_nice
from app.web.server import ServerSettings, create_app
from app.session.registry import DEFAULT_SWITCH_S, THREAD_LOOP_SWITCH_S
from app.session.settings import BEST_EFFORT_PUBLISH_HZ, SessionSettings
from tests.test_hardening_faults import Tab, _wait


def _app(isolation: str, realtime: int):
    return create_app(ServerSettings(session_wait_s=5.0, session=SessionSettings(
        isolation=isolation, realtime_sessions=realtime)))


def test_sessions_beyond_the_realtime_capacity_run_best_effort() -> None:
    base = os.getpriority(os.PRIO_PROCESS, 0)
    with TestClient(_app("process", realtime=1), base_url="http://localhost") as client:
        registry = client.app.state.iagf.registry
        a, b = Tab(client, registry), Tab(client, registry)
        try:
            assert a.session.realtime and not b.session.realtime
            assert os.getpriority(os.PRIO_PROCESS, a.session.pid) == base
            assert os.getpriority(os.PRIO_PROCESS, b.session.pid) == min(19, base + BEST_EFFORT_NICE)
            st_a, st_b = a.session.status(), b.session.status()
            assert (st_a["priority"], st_b["priority"]) == ("realtime", "best-effort")
            # the best-effort scene: half the rate, from a lower-priority publisher thread
            pub = b.session.publisher.thread
            assert thread_nice(pub.native_id) == min(19, base + BEST_EFFORT_NICE)
            assert thread_nice(a.session.publisher.thread.native_id) == base
            _wait(lambda: a.session._publish_hz() > 0 and b.session._publish_hz() > 0,
                  what="both scenes publishing")
            _wait(lambda: b.session._publish_hz() < 0.75 * a.session._publish_hz()
                  and b.session._publish_hz() <= BEST_EFFORT_PUBLISH_HZ * 1.2,
                  what="the best-effort scene at its lower rate")
            # both loops run: a best-effort session is served, only at a lower priority
            assert a.session.tick_stats().ticks > 0 and b.session.tick_stats().ticks > 0
        finally:
            a.close()
            b.close()
        # the capacity frees up as sessions end: the next one is realtime again
        c = Tab(client, registry)
        try:
            assert c.session.realtime
        finally:
            c.close()


def test_the_switch_interval_is_short_only_while_a_loop_runs_in_a_thread() -> None:
    before = sys.getswitchinterval()
    try:
        with TestClient(_app("thread", realtime=4), base_url="http://localhost") as client:
            registry = client.app.state.iagf.registry
            a = Tab(client, registry)
            try:
                assert a.session.isolation == "thread"
                assert sys.getswitchinterval() == pytest.approx(THREAD_LOOP_SWITCH_S)
            finally:
                a.close()
            _wait(lambda: not registry.live(), what="the session to leave")
            assert sys.getswitchinterval() == pytest.approx(DEFAULT_SWITCH_S)
    finally:
        sys.setswitchinterval(before)


def test_lowering_a_priority_is_refused_for_a_negative_increment_and_works_per_thread() -> None:
    with pytest.raises(ValueError, match="only lowering"):
        lower_thread_priority(-1)
    seen: dict[str, int] = {}

    def worker() -> None:
        seen["before"] = thread_nice()
        seen["ok"] = lower_thread_priority(3)
        seen["after"] = thread_nice()

    t = threading.Thread(target=worker)
    t.start()
    t.join()
    assert seen["ok"] and seen["after"] == min(19, seen["before"] + 3)
    assert thread_nice() == seen["before"]  # the calling thread kept its priority


def test_one_blas_thread_limits_openblas_for_the_process():
    import subprocess
    import sys

    code = ("from threadpoolctl import threadpool_info\n"
            "import numpy\n"
            "before = max(i['num_threads'] for i in threadpool_info())\n"
            "from app.session.priority import one_blas_thread\n"
            "one_blas_thread()\n"
            "after = [i['num_threads'] for i in threadpool_info()]\n"
            "print(before, max(after))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**__import__("os").environ, "OPENBLAS_NUM_THREADS": "2"}).stdout.split()
    assert out == ["2", "1"], out
