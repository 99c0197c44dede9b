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


def _largest_files_mb(n: int = 3) -> list[tuple[str, float]]:
    """The ``n`` files with the most resident pages mapped into this process, as (file name,
    resident MB less its anonymous, copied-on-write pages), largest first (``/proc/self/smaps``,
    summed over each file's mappings): where the file-backed part of the RSS goes — after
    ``pip install`` mostly ``libllvmlite.so``, as the page cache holds it. [] where the kernel
    has no smaps."""
    per: dict[str, int] = {}
    path = None
    try:
        with open("/proc/self/smaps") as f:
            for line in f:
                head = line.split(maxsplit=5)
                if "-" in head[0] and not head[0].endswith(":"):  # a mapping's header line
                    path = head[5].strip() if len(head) == 6 and head[5].startswith("/") else None
                elif path is not None and head[0] in ("Rss:", "Anonymous:"):
                    kb = int(head[1])
                    per[path] = per.get(path, 0) + (kb if head[0] == "Rss:" else -kb)
    except OSError:
        return []
    top = sorted(per.items(), key=lambda kv: kv[1], reverse=True)[:n]
    return [(p.rsplit("/", 1)[-1], kb / 1024.0) for p, kb in top]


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
         "anonymous_mb": anon, "file_backed_mb": file, "largest_files_mb": _largest_files_mb()}
    print(f"headless trial process: RSS {r['trial_process_rss_mb']:.0f} MB (imports alone {before:.0f} MB, "
          f"peak {r['peak_rss_mb']:.0f} MB) after {r['sim_s']:.1f} simulated s; of it anonymous {anon:.0f} MB, "
          f"file-backed (shared libraries, as the page cache holds them) {file:.0f} MB, the largest "
          + ", ".join(f"{name} {mb:.0f}" for name, mb in r["largest_files_mb"]))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(r, f, indent=2)
    return r


if __name__ == "__main__":
    main(sys.argv[1:])
