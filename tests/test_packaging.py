"""The Dockerfile installs and starts the product with the Makefile's own targets.

No Docker engine runs on the project's machines, so the image cannot be built here; instead the
Dockerfile is held to running exactly ``make install`` and ``make run`` (the README's Quick
start), which ``make test`` itself exercises on every CI run.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def instructions(text: str) -> list[tuple[str, str]]:
    joined = re.sub(r"\\\n", " ", text)
    out = []
    for line in joined.splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            op, _, rest = line.partition(" ")
            out.append((op.upper(), rest.strip()))
    return out


def test_dockerfile_uses_the_makefile_install_and_run_targets():
    ins = instructions((ROOT / "Dockerfile").read_text())
    runs = [rest for op, rest in ins if op == "RUN"]
    assert "make install" in runs, "the image must install with `make install`, like the Quick start"
    assert not any("pip install" in r for r in runs), "install steps belong in the Makefile, not the Dockerfile"
    cmd = [rest for op, rest in ins if op == "CMD"]
    assert cmd and '"make", "run"' in cmd[-1]
    assert ("EXPOSE", "8080") in ins
    assert any(op == "USER" and rest != "root" for op, rest in ins), "the server must not run as root"
    health = [rest for op, rest in ins if op == "HEALTHCHECK"]
    assert health and "/healthz" in health[0]


def test_base_image_python_matches_the_project():
    ins = instructions((ROOT / "Dockerfile").read_text())
    base = next(rest for op, rest in ins if op == "FROM")
    version = re.search(r"python:(\d+\.\d+)", base).group(1)
    requires = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["requires-python"]
    assert requires == ">=3.11" and version == "3.11"


def test_makefile_install_pins_the_cpu_torch_build():
    make = (ROOT / "Makefile").read_text()
    assert "torch==2.13.0" in make
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    assert "torch==2.13.0" in deps
    assert re.search(r"^run: install", make, re.M) and re.search(r"^test: install-test", make, re.M)


def test_dockerignore_keeps_local_state_out_of_the_image():
    ignored = (ROOT / ".dockerignore").read_text().split()
    for path in (".venv", ".git", "runs"):
        assert path in ignored
