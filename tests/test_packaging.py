"""Packaging: the Dockerfile installs and starts the product with the Makefile's own targets,
and torch is only where it is used.

No Docker engine runs on the project's machines, so the image cannot be built here; instead the
Dockerfile is held to running exactly ``make install`` and ``make run`` (the README's Quick
start), which ``make test`` itself exercises on every CI run. ``make install`` (what ``make
run`` needs) installs no torch: it is the ``train`` extra (exactly pinned), pulled by ``test``;
nothing the served app imports or runs — the ACT policies included — needs it, and ``iagf-sa
train`` without it says how to install it.
"""

from __future__ import annotations

import re
import subprocess
import sys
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


def _make_recipe(make: str, target: str) -> str:
    """The recipe lines of the Makefile rule whose line starts with ``target``."""
    m = re.search(rf"^{re.escape(target)}[^\n]*\n((?:\t[^\n]*\n)*)", make, re.M)
    assert m, f"no rule {target!r} in the Makefile"
    return m.group(1)


def test_torch_is_an_exactly_pinned_extra_not_a_runtime_dependency():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert not any(d.replace(" ", "").startswith("torch") for d in project["dependencies"])
    extras = project["optional-dependencies"]
    assert extras["train"] == ["torch==2.13.0"], "a range would pull a multi-GB CUDA build"
    assert "iagf-sa[train]" in extras["test"], "the test extra pulls the training extra"


def test_makefile_install_has_no_torch_and_install_test_pulls_it():
    make = (ROOT / "Makefile").read_text()
    install = _make_recipe(make, "$(VENV)/.installed:")
    assert "pip install" in install and "torch" not in install
    assert "-e '.[test]'" in _make_recipe(make, "$(VENV)/.installed-test:")
    assert re.search(r"^run: install$", make, re.M) and re.search(r"^test: install-test", make, re.M)
    assert "torch" not in (ROOT / "Dockerfile").read_text().replace("no torch", "")


#: What ``make run`` imports and does: the CLI, the served app and its warm-up, and a free-play
#: engine over the learned (ACT) policies, with torch made unimportable (None in sys.modules).
_RUN_PATH = """
import sys
sys.modules["torch"] = None
import app.cli.main, app.cli.serve, app.web.server, app.session.loop_warm, app.study.live
from app.session.trial_engine import free_play_engines
from iagf.trial import Trial, TrialSpec
trial = Trial(TrialSpec(method="IAGF-SA", task="A->C", policy="act"))
for _ in range(60):
    trial.tick()
engine = free_play_engines()("IAGF-SA")
for _ in range(60):
    engine.tick()
assert sys.modules["torch"] is None and "torch.nn" not in sys.modules
print("no torch")
"""


def test_nothing_on_the_run_path_imports_torch():
    out = subprocess.run([sys.executable, "-c", _RUN_PATH], cwd=ROOT, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0 and "no torch" in out.stdout, out.stderr[-3000:]


def test_train_without_torch_says_how_to_install_it(tmp_path):
    code = ("import sys; sys.modules['torch'] = None\n"
            "from app.cli.main import main\n"
            f"sys.exit(main(['train', '--demos', {str(tmp_path)!r}, '--out', {str(tmp_path / 'w')!r}]))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode not in (0, 1), (out.returncode, out.stderr[-2000:])
    assert "pip install -e '.[train]'" in out.stdout + out.stderr
    assert "Traceback" not in out.stderr


def test_dockerignore_keeps_local_state_out_of_the_image():
    ignored = (ROOT / ".dockerignore").read_text().split()
    for path in (".venv", ".git", "runs"):
        assert path in ignored
