"""The server settles its heap before it listens (app.web.heap): what sessions load is loaded, and
everything alive then is out of the cyclic collector's scans.

Each test runs in a fresh interpreter: freezing the test process's heap would change its GC.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _python(code: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout, env=dict(os.environ, PYTHONPATH=ROOT))


def test_settle_heap_loads_the_scene_modules_and_freezes_what_is_alive():
    r = _python(
        "import gc, sys\n"
        "from app.web.heap import settle_heap\n"
        "before = len(gc.get_objects())\n"
        "n = settle_heap()\n"
        "left = len(gc.get_objects())\n"
        "print(before, n, left, 'trimesh' in sys.modules, 'mujoco' in sys.modules)\n"
        "from app.view.robot_visuals import panda_visuals\n"
        "assert panda_visuals.cache_info().currsize == 1\n")
    assert r.returncode == 0, r.stderr
    before, frozen, left, trimesh, mujoco = r.stdout.split()
    assert trimesh == mujoco == "True"
    assert int(frozen) > int(before)  # the scene's modules and meshes joined the frozen heap
    assert int(left) < 1000  # what a collection still scans right after: nearly nothing


def test_serve_exits_with_an_error_when_its_port_is_taken():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        r = subprocess.run([sys.executable, "-m", "app.cli", "serve", "--port", str(port),
                            "--log-level", "warning"], cwd=ROOT, capture_output=True, text=True,
                           timeout=180, env=dict(os.environ, PYTHONPATH=ROOT))
    assert r.returncode != 0
    assert "address already in use" in (r.stdout + r.stderr).lower()


def test_missing_optional_modules_are_remembered_so_a_probe_fails_at_once():
    code = """
import sys, importlib.util
from app.web.heap import remember_missing
assert importlib.util.find_spec("json") is not None
marked = remember_missing(("iagf_no_such_module_x", "json"))
assert marked == ["iagf_no_such_module_x"], marked
assert sys.modules["iagf_no_such_module_x"] is None and "json" not in marked
try:
    import iagf_no_such_module_x  # noqa: F401
except ImportError:
    pass
else:
    raise AssertionError("a remembered missing module imported")
import json  # an installed one is untouched
print("ok")
"""
    out = _python(code, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr
