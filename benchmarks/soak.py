"""Soak: a served app under churn for a long while, then back to where it started.

    python -m benchmarks.soak [--seconds 600] [--clients 8]      (make soak; not in CI)

Starts ``iagf-sa serve`` in a subprocess on a free loopback port (:class:`benchmarks.load.Server`)
and runs, for ``--seconds``:

* ``--clients`` browser-less tabs, each in a loop: a server-made tab id and key from the
  free-play page, its viser websocket through our proxy (camera message, reading frames), its
  input websocket (auth, a circling stick at 60 Hz) for 1–6 s, then a clean close or a TCP
  reset, and again;
* a connect/reset storm: viser sockets of random tabs reset 0–0.3 s after their first message;
* slow clients: connections that send half a request header and stall, and a viewer that stops
  reading its viser websocket.

Then every client stops, and the server's sessions, threads, resident memory, open files and
child processes are compared with their baseline: the figures are printed, and the exit status is
1 when any is not back. The churn runs in ``--rounds`` equal rounds (default 2); the baseline is
taken after the first, so the allocator's high-water mark of a full-concurrency round is part of
it and what the later rounds add is growth (a leak grows every round; a high-water mark does not).
The resident memory after every round is printed.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import os
import random
import socket
import struct
import sys
import time

import httpx
import websockets

from app.web.viser_wire import SUBPROTOCOL, auth_message, camera_message_bytes, free_play_tab
from benchmarks.load import Server

#: How far a figure may end above its baseline and still count as back: threads [count],
#: open files [count], resident memory [MiB] (the allocator keeps some of what churn freed).
SLACK_THREADS = 4
SLACK_FILES = 8
SLACK_RSS_MIB = 64.0


def proc_figures(pid: int) -> dict[str, float]:
    """Threads, resident memory [MiB], open files and child processes of process ``pid``."""
    status = open(f"/proc/{pid}/status", encoding="ascii").read()
    field = {line.split(":")[0]: line.split(":")[1].strip() for line in status.splitlines()}
    return {"threads": int(field["Threads"]), "rss_mib": int(field["VmRSS"].split()[0]) / 1024,
            "open_files": len(os.listdir(f"/proc/{pid}/fd")), "children": len(descendants(pid))}


def fd_kinds(pid: int) -> dict[str, int]:
    """Open files of process ``pid`` by kind (socket, pipe, anon_inode:…, file) [count]."""
    kinds: dict[str, int] = {}
    for fd in os.listdir(f"/proc/{pid}/fd"):
        with contextlib.suppress(OSError):
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
            kind = target.split(":")[0] if ":" in target and not target.startswith("/") else "file"
            if kind == "anon_inode":
                kind = target
            kinds[kind] = kinds.get(kind, 0) + 1
    return kinds


def descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (the loop processes are the fork server's children)."""
    out: list[int] = []
    for task in os.listdir(f"/proc/{pid}/task"):
        with contextlib.suppress(OSError):
            for child in open(f"/proc/{pid}/task/{task}/children").read().split():
                out += [int(child), *descendants(int(child))]
    return out


def reset(ws) -> None:
    """Drop a websocket's TCP connection with a reset (no closing handshake)."""
    sock = ws.transport.get_extra_info("socket")
    if sock is not None:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    ws.transport.abort()


async def tab_client(base: str, stop: float, rng: random.Random, counts: dict) -> None:
    while time.monotonic() < stop:
        try:
            tab, key = await asyncio.to_thread(free_play_tab, f"http://{base}")
            vws = await websockets.connect(f"ws://{base}/session/{tab}", max_size=None,
                                           subprotocols=[websockets.Subprotocol(SUBPROTOCOL)])
            await vws.send(camera_message_bytes())
            reader = asyncio.create_task(_drain(vws))
            iws = await websockets.connect(f"ws://{base}/ws/input?tab={tab}")
            await iws.send(auth_message(key))
            hello = json.loads(await asyncio.wait_for(iws.recv(), 60))
            counts["hellos"] += hello.get("type") == "hello"
            t_end = time.monotonic() + rng.uniform(1.0, 6.0)
            seq = 0
            while time.monotonic() < min(t_end, stop):
                seq += 1
                a = seq / 60.0
                await iws.send(json.dumps({"type": "input", "seq": seq, "t": time.time() * 1e3,
                                           "v": [0.6 * math.cos(a), 0.6 * math.sin(a)],
                                           "grasp": False, "device": "gamepad"}))
                with contextlib.suppress(TimeoutError):
                    while True:
                        await asyncio.wait_for(iws.recv(), 0.0005)
                await asyncio.sleep(1 / 60)
            if rng.random() < 0.5:
                reset(iws)
                reset(vws)
                counts["resets"] += 1
            else:
                await iws.close()
                await vws.close()
            reader.cancel()
            counts["cycles"] += 1
        except (OSError, TimeoutError, websockets.WebSocketException) as exc:
            counts["errors"] += 1
            counts["last_error"] = repr(exc)[:120]
            await asyncio.sleep(0.5)


async def _drain(ws) -> None:
    with contextlib.suppress(websockets.ConnectionClosed):
        async for _ in ws:
            pass


async def storm(base: str, stop: float, rng: random.Random, counts: dict) -> None:
    import secrets

    while time.monotonic() < stop:
        with contextlib.suppress(OSError, TimeoutError, websockets.WebSocketException):
            ws = await websockets.connect(f"ws://{base}/session/{secrets.token_urlsafe(16)}",
                                          subprotocols=[websockets.Subprotocol(SUBPROTOCOL)],
                                          max_size=None)
            await ws.send(camera_message_bytes())
            await asyncio.sleep(rng.uniform(0.0, 0.3))
            reset(ws)
            counts["storm"] += 1
        await asyncio.sleep(rng.uniform(0.2, 1.0))


async def slow_clients(base: str, stop: float, counts: dict) -> None:
    host, port = base.split(":")
    held = []
    while time.monotonic() < stop:
        with contextlib.suppress(OSError):
            r, w = await asyncio.open_connection(host, int(port))
            w.write(b"GET /healthz HTTP/1.1\r\nHost: localhost\r\nX-Slow: ")  # never finished
            held.append(w)
            counts["slow_headers"] += 1
        # a viewer that stops reading: its scene frames pile up on the server, not here
        with contextlib.suppress(OSError, TimeoutError, websockets.WebSocketException):
            tab, _ = await asyncio.to_thread(free_play_tab, f"http://{base}")
            ws = await websockets.connect(f"ws://{base}/session/{tab}", max_size=None,
                                          subprotocols=[websockets.Subprotocol(SUBPROTOCOL)],
                                          max_queue=1)
            await ws.send(camera_message_bytes())
            held.append(ws)
            counts["non_reading"] += 1
        await asyncio.sleep(5.0)
        while len(held) > 40:
            old = held.pop(0)
            with contextlib.suppress(Exception):
                old.transport.abort()
    for h in held:
        with contextlib.suppress(Exception):
            h.transport.abort()


async def run(base: str, seconds: float, clients: int, seed: int) -> dict:
    rng = random.Random(seed)
    counts = {"cycles": 0, "hellos": 0, "resets": 0, "storm": 0, "slow_headers": 0,
              "non_reading": 0, "errors": 0, "last_error": ""}
    stop = time.monotonic() + seconds
    tasks = [tab_client(base, stop, random.Random(rng.random()), counts) for _ in range(clients)]
    tasks += [storm(base, stop, random.Random(rng.random()), counts),
              slow_clients(base, stop, counts)]
    await asyncio.gather(*tasks)
    return counts


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=600.0, help="how long the churn runs [s]")
    ap.add_argument("--clients", type=int, default=8, help="browser-less tabs [default: 8]")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rounds", type=int, default=2,
                    help="equal churn rounds; the baseline is taken after the first [default: 2]")
    args = ap.parse_args(argv)
    if not (args.seconds > 0 and args.clients > 0 and args.rounds >= 2):
        ap.error("--seconds and --clients must be positive and --rounds at least 2")
    with Server(max_sessions=args.clients + 4) as server:
        R = {"Authorization": f"Bearer {server.credential}"}
        http = httpx.Client(base_url=f"http://{server.base}", headers=R, timeout=30)

        def sessions() -> int:
            return len(http.get("/api/sessions").json()["live"])

        per_round = args.seconds / args.rounds
        rss_rounds = []
        t0 = time.monotonic()
        counts = asyncio.run(run(server.base, per_round, args.clients, args.seed))  # round 1
        settle(sessions)
        base = proc_figures(server.proc.pid)
        kinds_base = fd_kinds(server.proc.pid)
        rss_rounds.append(base["rss_mib"])
        for k in range(1, args.rounds):
            more = asyncio.run(run(server.base, per_round, args.clients, args.seed + k))
            for key, v in more.items():
                counts[key] = v if key == "last_error" else counts[key] + v
            settled_in = settle(sessions)
            rss_rounds.append(proc_figures(server.proc.pid)["rss_mib"])
        took = time.monotonic() - t0
        after = proc_figures(server.proc.pid)
        kinds_after = fd_kinds(server.proc.pid)
        live = sessions()
        health = http.get("/healthz").status_code
    print(f"soak: {took:.0f} s, {args.clients} tabs, {counts['cycles']} tab cycles "
          f"({counts['hellos']} hellos, {counts['resets']} ended by reset), "
          f"{counts['storm']} storm sockets, {counts['slow_headers']} stalled headers, "
          f"{counts['non_reading']} non-reading viewers, {counts['errors']} client errors"
          + (f" (last: {counts['last_error']})" if counts["errors"] else ""))
    print("resident memory after each round [MiB]: " + ", ".join(f"{v:.0f}" for v in rss_rounds))
    print(f"back to the baseline of round 1 in {settled_in:.1f} s after the churn stopped:")
    ok = live == 0 and health == 200
    print(f"  sessions      {live} (baseline 0)")
    for name, slack in (("threads", SLACK_THREADS), ("open_files", SLACK_FILES),
                        ("rss_mib", SLACK_RSS_MIB), ("children", 0)):
        back = after[name] <= base[name] + slack
        ok &= back
        print(f"  {name:<13} {after[name]:.1f} (baseline {base[name]:.1f}, slack {slack})"
              f"{'' if back else '  NOT BACK'}")
    print(f"  open files by kind: {kinds_after} (baseline {kinds_base})")
    print("soak:", "everything back to baseline" if ok else "NOT back to baseline")
    return 0 if ok else 1


def settle(sessions, timeout: float = 120.0) -> float:
    """Wait until no session is live (the server ends them as their clients go) [s waited]."""
    t0 = time.monotonic()
    while sessions() and time.monotonic() - t0 < timeout:
        time.sleep(0.5)
    time.sleep(5.0)  # the lifecycle threads and closing connections finish
    return time.monotonic() - t0


if __name__ == "__main__":
    sys.exit(main())
