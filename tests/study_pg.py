"""A throwaway PostgreSQL server for the storage tests (loopback port, temp dir).

Found where ``initdb`` and ``pg_ctl`` exist (PATH or Debian's /usr/lib/postgresql/*/bin) and
the ``psycopg`` driver imports; otherwise :func:`start_postgres` returns a reason to skip.
PostgreSQL refuses to run as root, so under root the server runs as the ``postgres`` user via
``runuser``.
"""

from __future__ import annotations

import glob
import os
import shutil
import socket
import subprocess
import tempfile
import time
from dataclasses import dataclass


@dataclass
class PgServer:
    url: str
    datadir: str
    pg_ctl: str
    prefix: list[str]

    def stop(self) -> None:
        subprocess.run([*self.prefix, self.pg_ctl, "-D", self.datadir, "-m", "immediate", "stop"],
                       capture_output=True, timeout=30)
        shutil.rmtree(os.path.dirname(self.datadir), ignore_errors=True)


def _find(tool: str) -> str | None:
    path = shutil.which(tool)
    if path:
        return path
    found = sorted(glob.glob(f"/usr/lib/postgresql/*/bin/{tool}"))
    return found[-1] if found else None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_postgres() -> PgServer | str:
    """Start a server; return it, or a string saying why not."""
    try:
        import psycopg  # noqa: F401
    except ImportError:
        return "psycopg (the PostgreSQL driver) is not installed: pip install 'psycopg[binary]'"
    initdb, pg_ctl = _find("initdb"), _find("pg_ctl")
    if not initdb or not pg_ctl:
        return "PostgreSQL server binaries (initdb, pg_ctl) not found; apt-get install -y postgresql"
    prefix: list[str] = []
    if os.geteuid() == 0:
        runuser = shutil.which("runuser")
        try:
            import pwd
            pwd.getpwnam("postgres")
        except KeyError:
            return "running as root and no 'postgres' user to run the server as"
        if not runuser:
            return "running as root and no runuser to drop to the 'postgres' user"
        prefix = [runuser, "-u", "postgres", "--"]
    base = tempfile.mkdtemp(prefix="iagf-pg-")
    datadir = os.path.join(base, "data")
    if prefix:
        shutil.chown(base, "postgres", "postgres")
    r = subprocess.run([*prefix, initdb, "-D", datadir, "-U", "iagf", "--auth=trust", "-E", "UTF8",
                        "--no-sync"], capture_output=True, text=True, timeout=120)
    if r.returncode != 0:
        shutil.rmtree(base, ignore_errors=True)
        return f"initdb failed: {r.stderr.strip()[-300:]}"
    port = _free_port()
    opts = f"-p {port} -k {base} -c listen_addresses=127.0.0.1 -c fsync=off"
    r = subprocess.run([*prefix, pg_ctl, "-D", datadir, "-o", opts, "-l", os.path.join(base, "log"),
                        "-w", "-t", "60", "start"], capture_output=True, text=True, timeout=90)
    if r.returncode != 0:
        shutil.rmtree(base, ignore_errors=True)
        return f"pg_ctl start failed: {r.stderr.strip()[-300:]}"
    url = f"postgresql+psycopg://iagf@127.0.0.1:{port}/postgres"
    server = PgServer(url, datadir, pg_ctl, prefix)
    deadline = time.monotonic() + 30
    import psycopg
    while True:
        try:
            psycopg.connect(f"host=127.0.0.1 port={port} user=iagf dbname=postgres").close()
            break
        except psycopg.OperationalError:
            if time.monotonic() > deadline:
                server.stop()
                return "PostgreSQL started but accepted no connection within 30 s"
            time.sleep(0.2)
    return server


def new_database(server: PgServer, name: str) -> str:
    import psycopg
    port = server.url.rsplit(":", 1)[1].split("/")[0]
    with psycopg.connect(f"host=127.0.0.1 port={port} user=iagf dbname=postgres", autocommit=True) as c:
        c.execute(f'CREATE DATABASE "{name}"')
    return server.url.rsplit("/", 1)[0] + f"/{name}"
