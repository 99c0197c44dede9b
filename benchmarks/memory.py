"""Resident memory of one headless trial process (the per-session cost without the server).

    python -m benchmarks.memory [--json FILE]

Runs, in this process, one IAGF-SA trial with the learned policies driven by the simulated
operator for 10 simulated seconds, and reports the resident set size [MB] before the trial
(imports only) and after it, the peak (``ru_maxrss``), and the RSS after it split into its
anonymous pages (heap, arrays, compiled code: this process's own) and its file-backed pages
(the shared libraries' code mapped from the page cache, ``/proc/self/smaps_rollup``). The
file-backed part depends on the page cache's state, not on this process: a library file just
written (by ``pip install``) sits in the cache in large folios, and a process that touches one
page of a folio maps all of it — libllvmlite.so alone adds ~100 MB to an import's RSS then and
~40 MB once the cache has been re-read (figures: ``benchmarks/README.md``). The served
per-session growth is measured by :mod:`benchmarks.serve` (RSS of the server's process tree with
1 and 4 sessions).
"""

from __future__ import annotations

import argparse
import json
import resource
import sys


def _rss_mb() -> float:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS:")) / 1024.0


def _rss_split_mb() -> tuple[float, float]:
    """(anonymous, file-backed) resident memory [MB] of this process (``smaps_rollup``: Rss
    less Anonymous is the pages mapped from files); (nan, nan) where the kernel has no rollup."""
    try:
        with open("/proc/self/smaps_rollup") as f:
            kb = {p[0].rstrip(":"): int(p[1]) for p in (line.split() for line in f) if len(p) == 3}
    except OSError:
        return float("nan"), float("nan")
    return kb["Anonymous"] / 1024.0, (kb["Rss"] - kb["Anonymous"]) / 1024.0


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)  # one BLAS thread: the runtime needs no torch
    from iagf.policies.kind import PolicyKind
    from iagf.simulate import run_trial
    from iagf.trial import TrialSpec

    before = _rss_mb()
    run = run_trial(TrialSpec(method="IAGF-SA", task="A->C", seed=3, timeout_s=10.0, policy=PolicyKind.ACT))
    anon, file = _rss_split_mb()
    r = {"imports_rss_mb": before, "trial_process_rss_mb": _rss_mb(),
         "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, "sim_s": run.trial.t,
         "anonymous_mb": anon, "file_backed_mb": file}
    print(f"headless trial process: RSS {r['trial_process_rss_mb']:.0f} MB (imports alone {before:.0f} MB, "
          f"peak {r['peak_rss_mb']:.0f} MB) after {r['sim_s']:.1f} simulated s; of it anonymous {anon:.0f} MB, "
          f"file-backed (shared libraries, as the page cache holds them) {file:.0f} MB")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(r, f, indent=2)
    return r


if __name__ == "__main__":
    main(sys.argv[1:])
