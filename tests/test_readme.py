"""The README's math example runs as printed."""

from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), re.S)


def test_readme_math_example_runs():
    code = next(b for b in blocks() if "IAGFConfig()" in b)
    ns: dict = {}
    exec(compile(code, "README.md", "exec"), ns)
    assert ns["H"].d_h > 0 and ns["a_SA"].shape == (2,)


def test_readme_trial_example_runs():
    code = next(b for b in blocks() if "run_trial" in b)
    ns: dict = {}
    exec(compile(code, "README.md", "exec"), ns)
    assert ns["run"].trial.outcome == "success"
    assert ns["state"].x.shape == (2,)


def test_quick_start_is_exactly_two_commands():
    text = README.read_text()
    block = re.search(r"## Quick start\n\n```\n(.*?)```", text, re.S).group(1)
    commands = [line.split("#")[0].strip() for line in block.strip().splitlines()]
    assert commands == ["make run", "make test"]
