"""A scripted study participant that talks to a real server like the browser pages do.

HTTP: the participant API with the ``X-Participant-Token`` header. A live trial: the viser
websocket of the trial page (through our proxy, with viser's subprotocol and first camera
message — :mod:`app.web.viser_wire`) and the input websocket, over which the server pushes the
state (with its ``study`` part) and this driver sends device deflections. The operator is
:class:`iagf.operators.GoalDirectedOperator`, fed only with what the page can know: the
published end-effector state, the item positions, the first goal and the goals the server
announced (switch prompts) — never the task's future goals or the method.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import time
from dataclasses import dataclass, field
from typing import Any

import httpx
import numpy as np
import websockets

from app.web.viser_wire import SUBPROTOCOL, camera_message_bytes
from iagf.config import IAGFConfig
from iagf.operators import GoalDirectedOperator, OperatorObservation, OperatorParams, device_named

#: The scripted operator: the nominal human model at full pace, no hesitation.
FAST = OperatorParams(pace=1.0, hesitation=0.0)
#: Input device names of the study devices as the page reports them.
DEVICE_INPUT = {"joystick": "gamepad", "haptic": "spacemouse"}


@dataclass
class LiveRun:
    """What the driver saw of one live trial."""

    tab: str
    states: list[dict[str, Any]] = field(default_factory=list)
    prompts: list[dict[str, Any]] = field(default_factory=list)
    viser_frames: int = 0
    hello: dict[str, Any] | None = None
    inputs_sent: int = 0

    @property
    def last(self) -> dict[str, Any]:
        return self.states[-1]


class Participant:
    def __init__(self, base_url: str, token: str, *, timeout: float = 20.0) -> None:
        self.base = base_url.rstrip("/")
        self.ws_base = "ws" + self.base[len("http"):]
        self.http = httpx.Client(base_url=self.base, headers={"X-Participant-Token": token},
                                 timeout=timeout)

    def close(self) -> None:
        self.http.close()

    def call(self, method: str, path: str, **kw) -> httpx.Response:
        return self.http.request(method, "/study/api/me" + path, **kw)

    def next(self) -> dict[str, Any]:
        r = self.call("GET", "/next")
        r.raise_for_status()
        return r.json()

    def bind(self, index: int) -> dict[str, Any]:
        r = self.call("POST", f"/trials/{index}/live")
        r.raise_for_status()
        return r.json()

    # ------------------------------------------------------------------ one live trial
    def run_trial(self, index: int, *, params: OperatorParams = FAST, seed: int = 0,
                  stop_when=None, wall_limit_s: float | None = None) -> LiveRun:
        """Bind, open the trial page's websockets, start and drive the trial to its commit.

        ``stop_when(run) -> bool``: return early (websockets left open until return) — e.g. to
        SIGKILL the server mid-trial.
        """
        from tests.conftest import scaled

        if wall_limit_s is None:
            wall_limit_s = scaled(60.0)
        b = self.bind(index)
        return asyncio.run(self._drive(b, params=params, seed=seed, stop_when=stop_when,
                                       wall_limit_s=wall_limit_s))

    async def _drive(self, b: dict[str, Any], *, params: OperatorParams, seed: int, stop_when,
                     wall_limit_s: float) -> LiveRun:
        from tests.conftest import scaled

        recv_timeout = scaled(10.0)
        tab = b["tab"]
        run = LiveRun(tab=tab)
        cfg = IAGFConfig()
        operator = GoalDirectedOperator(params, device_named(b["device"]), max_speed=cfg.max_speed,
                                        rng=np.random.default_rng(seed))
        device = DEVICE_INPUT[b["device"]]
        viser = await websockets.connect(f"{self.ws_base}/study/session/{tab}",
                                         subprotocols=[websockets.Subprotocol(SUBPROTOCOL)],
                                         max_size=None)
        await viser.send(camera_message_bytes())

        async def drain() -> None:
            try:
                async for data in viser:
                    if isinstance(data, bytes):
                        run.viser_frames += 1
            except websockets.ConnectionClosed:
                pass

        drain_task = asyncio.create_task(drain())
        inp = await websockets.connect(f"{self.ws_base}/ws/input?tab={tab}")
        await inp.send(json.dumps({"type": "auth", "key": b["input_key"]}))
        try:
            seq = 0
            rtt: float | None = None  # the input→state round trip [ms], as the page reports it
            last_echo = -1
            grasp_hold_until = -1.0
            went = False
            deadline = time.monotonic() + wall_limit_s
            async with httpx.AsyncClient(base_url=self.base, headers=self.http.headers) as ah:
                while time.monotonic() < deadline:
                    raw = await asyncio.wait_for(inp.recv(), timeout=recv_timeout)
                    m = json.loads(raw)
                    if m.get("type") == "hello":
                        run.hello = m
                        continue
                    if m.get("type") != "state" or "study" not in m:
                        continue
                    s = m["study"]
                    run.states.append(m)
                    if m.get("seq", -1) > last_echo and m.get("t", 0) > 0:
                        last_echo = m["seq"]
                        rtt = min(max(time.time() * 1e3 - m["t"], 0.0), 60_000.0)
                    for p in s["prompts"]:
                        if p["n"] > len(run.prompts):
                            run.prompts.append(p)
                    if stop_when is not None and stop_when(run):
                        return run
                    if s["state"] in ("committed", "failed", "abandoned"):
                        return run
                    if s["state"] == "ready" and not went:
                        went = True
                        (await ah.post(f"/study/api/me/live/{tab}/go")).raise_for_status()
                        continue
                    if not s["started"] or s["done"]:
                        u, grasp = [0.0, 0.0], False
                    else:
                        known = (s["first_goal"], *[p["goal"] for p in run.prompts])
                        obs = OperatorObservation(
                            t=s["t"], x=np.array(m["x"]), x_dot=np.array(m["x_dot"]),
                            goals={g: np.array(xy) for g, xy in s["goals"].items()},
                            goal_sequence=known, prompts=tuple(p["t"] for p in run.prompts),
                            grasp_busy=s["grasp_phase"] not in ("idle", "grasped", "missed"))
                        if s["grasp_phase"] == "missed":
                            operator.retry_grasp()
                        cmd = operator.act(obs)
                        if cmd.grasp:
                            grasp_hold_until = s["t"] + 0.15
                        u = (np.asarray(cmd.v) / cfg.max_speed).tolist()
                        n = float(np.hypot(*u))
                        if n > 1.0:
                            u = [u[0] / n, u[1] / n]
                        grasp = s["t"] <= grasp_hold_until
                    seq += 1
                    msg = {"type": "input", "seq": seq, "t": time.time() * 1e3, "v": u,
                           "grasp": grasp, "device": device}
                    if rtt is not None:
                        msg["rtt"] = round(rtt, 1)
                    await inp.send(json.dumps(msg))
                    run.inputs_sent += 1
            raise TimeoutError(f"trial {b['index']} did not end within {wall_limit_s} s "
                               f"(last state {run.states[-1]['study'] if run.states else None})")
        finally:
            for ws in (inp, viser):
                with contextlib.suppress(Exception):
                    await asyncio.wait_for(ws.close(), 2.0)
            drain_task.cancel()
