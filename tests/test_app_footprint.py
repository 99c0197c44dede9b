"""What the server process loads: the compiled kernels (numba, llvmlite: ~100 MB resident) run
in the sessions' loop processes, so a served app with process isolation (the default) must not
import them itself. Naming a policy kind or building the parser is vocabulary, not numerics
(:mod:`iagf.policies.kind`)."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

_SERVE = """
import sys, threading, time, urllib.request, os
from app.cli.main import main
port = int(sys.argv[1])
threading.Thread(target=main, args=(["serve", "--port", str(port), "--log-level", "warning"],),
                 daemon=True).start()
for _ in range(600):
    time.sleep(0.1)
    try:
        urllib.request.urlopen(f"http://127.0.0.1:{port}/healthz", timeout=2)
        break
    except Exception:
        pass
else:
    print("server did not come up"); os._exit(3)
urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10).read()  # the page, as a browser asks
loaded = sorted(m for m in ("numba", "llvmlite", "torch") if m in sys.modules)
print("LOADED", loaded)
os._exit(0)
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_served_app_loads_no_compiled_kernels_in_the_server_process():
    out = subprocess.run([sys.executable, "-c", _SERVE, str(_free_port())], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert "LOADED" in out.stdout, (out.stdout[-2000:], out.stderr[-3000:])
    assert "LOADED []" in out.stdout, out.stdout
