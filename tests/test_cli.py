"""The installed ``iagf-sa`` console script."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

SCRIPT = Path(sys.executable).parent / "iagf-sa"


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(SCRIPT), *args], capture_output=True, text=True, timeout=120)


def test_help_lists_subcommands():
    out = run("--help")
    assert out.returncode == 0, out.stderr
    assert "field" in out.stdout


def test_field_subcommand_prints_modes():
    out = run("field", "--confidence", "0.9")
    assert out.returncode == 0, out.stderr
    assert "ACTIVE" in out.stdout
    out = run("field", "--confidence", "0.1")
    assert "PASSIVE" in out.stdout


def test_bad_argument_is_a_clear_error():
    out = run("field", "--confidence", "1.5")
    assert out.returncode != 0
    assert "error: C must lie in [0, 1]" in out.stderr
    assert "Traceback" not in out.stderr


def test_the_command_lines_choices_are_the_vocabularys_values():
    from app.cli.choices import DEVICES, ISOLATIONS, METHODS, POLICIES
    from app.session.settings import Isolation
    from iagf.policies.kind import PolicyKind
    from iagf.devices import Device
    from iagf.methods import Method

    assert METHODS == tuple(m.value for m in Method)
    assert DEVICES == tuple(d.value for d in Device)
    assert POLICIES == tuple(k.value for k in PolicyKind)
    assert ISOLATIONS == tuple(i.value for i in Isolation)
