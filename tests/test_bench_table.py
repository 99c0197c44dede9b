"""make bench's summary table: the robosuite ratio judged against the issue's ≥ 5× and the
headless trial's RSS shown with its anonymous / file-backed split (benchmarks.memory)."""

from __future__ import annotations

import math

from benchmarks.__main__ import table
from benchmarks.memory import _largest_files_mb, _rss_mb, _rss_split_mb


def _row(rows, start):
    return next(r for r in rows if r[0].startswith(start))


def test_peer_ratio_is_judged_against_five():
    for ratio, verdict in ((4.06, "MISSED"), (5.63, "met")):
        row = _row(table({"peer": {"ratio_wall": ratio}}), "peer: robosuite Lift")
        assert row[1] == ratio and row[4] == "≥ 5×" and row[5] == verdict


def test_memory_row_shows_anonymous_and_file_backed_parts():
    rows = table({"memory": {"trial_process_rss_mb": 261.0, "anonymous_mb": 110.4, "file_backed_mb": 150.6}})
    rss = _row(rows, "RSS of one headless trial process")
    assert rss[1] == 261.0 and rss[5] == "met"
    split = _row(rows, "  of it anonymous / file-backed")
    assert split[1] == "110 / 151" and split[5] == "—"
    # an older JSON without the split still gives the RSS row alone
    assert not any(r[0].startswith("  of it anonymous") for r in table({"memory": {"trial_process_rss_mb": 320.0}}))
    assert _row(table({"memory": {"trial_process_rss_mb": 320.0}}), "RSS of one")[5] == "MISSED"
    # the largest file-backed library, named, where the JSON has it
    rows = table({"memory": {"trial_process_rss_mb": 319.0, "anonymous_mb": 112.0, "file_backed_mb": 207.0,
                             "largest_files_mb": [["libllvmlite.so", 101.3], ["libeigenpy.so", 9.5]]}})
    top = _row(rows, "  largest file-backed: ")
    assert top[0].endswith("libllvmlite.so") and top[1] == 101.3 and top[5] == "—"
    assert not any(r[0].endswith("libeigenpy.so") for r in rows)  # one, the largest


def test_largest_files_are_this_process_mapped_libraries():
    """The files whose pages this process maps, largest first, within its file-backed RSS: the
    interpreter's numpy extension is among them once numpy is imported and touched."""
    import numpy as np

    np.add(np.ones(3), 1.0)
    top = _largest_files_mb(50)
    _, file = _rss_split_mb()
    sizes = [mb for _, mb in top]
    assert sizes == sorted(sizes, reverse=True) and all(mb >= 0 for mb in sizes)
    assert sum(sizes) <= file * 1.05 + 1.0  # a part of the file-backed pages (read a moment apart)
    assert any(name.startswith("_multiarray_umath") for name, _ in top), top
    assert len(_largest_files_mb(2)) == 2


def test_rss_split_adds_up_to_this_process_rss():
    anon, file = _rss_split_mb()
    rss = _rss_mb()
    assert math.isfinite(anon) and math.isfinite(file) and anon > 0 and file > 0
    assert abs(anon + file - rss) < 0.05 * rss  # read a moment apart: allocations may land between


def test_a_robosuite_run_that_cannot_start_says_why_and_does_not_hang():
    """The peer's robosuite process, started with an interpreter that has no robosuite (this
    venv's): its set-up and every later segment answer an error that names the import that
    failed (a later segment the same error at once), and closing it is quiet."""
    import sys
    from pathlib import Path

    from benchmarks.peer_robosuite import RobosuiteRun

    run = RobosuiteRun(Path(sys.executable), 0.0, timeout=120)
    assert "error" in run.info and "robosuite" in run.info["error"], run.info
    assert "No module named 'robosuite'" in run.info["error"]
    assert run.segment(2.0) == run.info  # at once, not after the timeout
    run.close()


def test_the_peer_refuses_rounds_and_durations_it_cannot_run(capsys):
    """No rounds, a non-positive or non-finite duration: the peer benchmark stops before it
    starts anything, naming the three arguments and their values."""
    import pytest

    from benchmarks.peer_robosuite import main

    for argv in (["--rounds", "0"], ["--seconds", "inf"], ["--peer-seconds", "-1"], ["--seconds", "nan"]):
        with pytest.raises(SystemExit):
            main(argv)
        err = capsys.readouterr().err
        assert "need finite --seconds > 0 and --peer-seconds > 0, and --rounds >= 1" in err, err
