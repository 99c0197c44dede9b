"""A probe of the machine itself: how often and how long every process is held.

A virtual machine's host can stop the whole guest for milliseconds (what was seen on this
product's VMs: ``benchmarks/README.md``). A served session's control loop
cannot run through such a stall, so its missed ticks are the machine's, not the loop's. The
probe makes that visible next to the loop's counts: a child process at the loop's priority
sleeps ``SLEEP_S`` at a time and records each wake-up that comes more than ``MIN_STALL_S``
late. It costs ~200 wake-ups per second (well under 1 % of a core).

    probe = HostProbe.start()
    ...                                  # the run
    stalls = probe.stop()                # [(time.time() [s], stall [s]), ...]
"""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import dataclass

SLEEP_S = 0.005
MIN_STALL_S = 0.005
#: Stalls longer than this are counted in the summary [s] (the loop's slack is 15 ms).
REPORT_OVER_S = 0.010

_CHILD = """
import json, sys, time, select
sleep, min_stall = float(sys.argv[1]), float(sys.argv[2])
stalls = []
last = time.perf_counter()
while not select.select([sys.stdin], [], [], 0)[0]:   # until the parent closes our stdin
    time.sleep(sleep)
    now = time.perf_counter()
    if now - last - sleep > min_stall:
        stalls.append((time.time(), now - last - sleep))
    last = now
print(json.dumps(stalls), flush=True)
"""


@dataclass
class HostProbe:
    proc: subprocess.Popen

    @classmethod
    def start(cls, sleep_s: float = SLEEP_S, min_stall_s: float = MIN_STALL_S) -> "HostProbe":
        proc = subprocess.Popen([sys.executable, "-c", _CHILD, str(sleep_s), str(min_stall_s)],
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        return cls(proc)

    def stop(self) -> list[tuple[float, float]]:
        """End the probe; the stalls it saw as (wall time [s], how long past its sleep [s])."""
        out, _ = self.proc.communicate(input="", timeout=10)
        return [tuple(s) for s in json.loads(out or "[]")]


def summary(stalls: list[tuple[float, float]]) -> dict:
    """Count of stalls over :data:`REPORT_OVER_S` (10 ms) and the longest one [ms]."""
    long = [s for _, s in stalls if s > REPORT_OVER_S]
    return {"host_stalls_over_10ms": len(long),
            "host_stall_max_ms": round(max((s for _, s in stalls), default=0.0) * 1e3, 1)}
