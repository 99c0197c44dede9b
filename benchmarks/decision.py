"""Cost of one decision step (all goals' policies + goal inference + blending) on the CPU.

Run: ``python -m benchmarks.decision``. Prints median / p99 [ms] for the ACT and the analytic
policy library, each over states along a straight approach, BLAS limited to one thread.
"""

from __future__ import annotations

import time

import numpy as np

from iagf.policies.kind import PolicyKind


def bench(kind: PolicyKind, n: int = 3000) -> tuple[float, float]:
    from threadpoolctl import threadpool_limits

    from iagf.decision import make_decision
    from iagf.policies.observation import PolicyObservation

    threadpool_limits(1)  # one BLAS thread: the runtime needs no torch
    items = np.array([[0.60, 0.25], [0.70, -0.05], [0.34, -0.22]])
    loop = make_decision(kind)
    xs = np.linspace([0.52, 0.0], [0.60, 0.24], n)
    v = np.array([0.03, 0.15])
    times = []
    for i, x in enumerate(xs):
        o = PolicyObservation.make(x, 0.2, 0.0, items)
        t0 = time.perf_counter()
        loop.step(o, v)
        times.append(time.perf_counter() - t0)
        if i % 200 == 199:
            loop.reset()
    t = np.asarray(times[100:]) * 1e3
    return float(np.median(t)), float(np.percentile(t, 99))


def main() -> None:
    print("decision step (3 goals' policies + encoder + posterior + blending), one CPU thread")
    for kind in PolicyKind:
        med, p99 = bench(kind)
        print(f"  {kind.value:8s}  median {med:.3f} ms   p99 {p99:.3f} ms   (target <= 2 ms)")


if __name__ == "__main__":
    main()
