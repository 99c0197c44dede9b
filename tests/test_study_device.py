"""The study's device as a controlled, recorded condition (issue #20).

Live (real uvicorn, real websockets, real MuJoCo, real SQLite): in a trial of the gamepad block
the keyboard and the 3D mouse do not move the arm — their readings are refused, counted and
named in the state message — while the gamepad does; the MCAP file names the device that drove
every decision step, the database and the CSV export carry the per-trial counts, and the trial
page is handed the study's input settings (``data-study-input``).
"""

from __future__ import annotations

import asyncio
import contextlib
import html
import io
import json
import re
import time
import zipfile

import httpx
import numpy as np
import pandas as pd
import pytest
import sqlalchemy as sa
import websockets

from app.session.input import InputDevice, DeviceInput, InputLease, input_device_for
from app.web.server import ServerSettings
from app.session.settings import SessionSettings
from app.study.settings import StudySettings
from app.web.viser_wire import SUBPROTOCOL, camera_message_bytes
from participants.recording import read_trial
from participants.storage import StudyStore
from participants.study import StudyConfig
from tests.conftest import LiveServer, host_factor, scaled

CRED = "device-researcher-credential-0123"
R = {"Authorization": f"Bearer {CRED}"}


# --- the lease's restriction (unit) ------------------------------------------------------------
def _reading(seq: int, device: InputDevice, *, enabled: bool | None = None) -> DeviceInput:
    return DeviceInput(seq=seq, t_client=0.0, u=(0.5, 0.0), grasp=True, device=device,
                       enabled=enabled)


def test_a_restricted_lease_refuses_and_counts_other_devices():
    lease = InputLease()
    lease.restrict(InputDevice.GAMEPAD)
    assert not lease.grant(_reading(1, InputDevice.KEYBOARD), 0.0)
    assert not lease.grant(_reading(2, InputDevice.SPACEMOUSE), 0.01)
    cmd = lease.command(0.02)
    assert not cmd.live and cmd.u == (0.0, 0.0) and cmd.reason == "no input yet"
    assert lease.wrong_device == 2 and lease.last_wrong == (InputDevice.SPACEMOUSE, 0.01)
    assert lease.grant(_reading(3, InputDevice.GAMEPAD), 0.03)
    cmd = lease.command(0.04)
    assert cmd.live and cmd.u == (0.5, 0.0) and cmd.device is InputDevice.GAMEPAD
    assert lease.current is cmd and lease.accepted[InputDevice.GAMEPAD] == 1
    lease.restrict(None)  # free play: any device
    assert lease.grant(_reading(4, InputDevice.KEYBOARD), 0.05)
    assert lease.command(0.06).device is InputDevice.KEYBOARD


def test_the_dead_man_is_enforced_by_the_server():
    lease = InputLease()
    lease.restrict(InputDevice.GAMEPAD, require_enable=True)
    assert lease.grant(_reading(1, InputDevice.GAMEPAD), 0.0)  # no "enable" sent: no motion
    assert lease.command(0.01).u == (0.0, 0.0) and not lease.command(0.01).grasp
    assert lease.deadman_released
    assert lease.grant(_reading(2, InputDevice.GAMEPAD, enabled=False), 0.015)
    assert lease.command(0.016).u == (0.0, 0.0)
    assert lease.grant(_reading(3, InputDevice.GAMEPAD, enabled=True), 0.02)
    assert lease.command(0.03).u == (0.5, 0.0) and not lease.deadman_released


def test_study_devices_map_to_input_devices_in_one_place():
    from participants.study import Device as StudyDevice

    assert input_device_for(StudyDevice.JOYSTICK) is InputDevice.GAMEPAD
    assert input_device_for("haptic") is InputDevice.SPACEMOUSE
    with pytest.raises(ValueError, match="valid: \\['haptic', 'joystick'\\]"):
        input_device_for("keyboard")


@pytest.mark.parametrize("kw, msg", [
    (dict(deadzone=0.6), r"deadzone must be a number in \[0.0, 0.5\], got 0.6"),
    (dict(deadzone="0.1"), "deadzone must be a number"),
    (dict(sensitivity=2.0), r"sensitivity must be a number in \[0.2, 1.5\]"),
    (dict(deadman=1), "deadman must be true or false"),
    (dict(contact_email="nobody"), "contact_email must be an e-mail address"),
    (dict(contact_name="<script>"), "contact_name must be one line"),
])
def test_study_input_settings_are_validated(kw, msg):
    from iagf.errors import IAGFError

    with pytest.raises(IAGFError, match=msg):
        StudyConfig(**kw)


def test_study_input_settings_round_trip_and_old_configs_read_defaults():
    c = StudyConfig(deadzone=0.2, sensitivity=0.8, deadman=True, contact_name="Dr. A. Researcher",
                    contact_email="a.researcher@example.org")
    assert StudyConfig.from_json(c.to_json()) == c
    old = json.loads(StudyConfig().to_json())
    for k in ("deadzone", "sensitivity", "deadman", "contact_name", "contact_email"):
        del old[k]
    back = StudyConfig.from_json(json.dumps(old))
    assert (back.deadzone, back.sensitivity, back.deadman) == (0.12, 1.0, False)


# --- live: one gamepad trial ------------------------------------------------------------------
@pytest.fixture(scope="module")
def study(tmp_path_factory):
    d = tmp_path_factory.mktemp("device")
    config = StudyConfig.shortened(seed=2, scenario_ids=("S1",), devices=("joystick",),
                                   trial_timeout_s=3.0, deadzone=0.2, sensitivity=0.7)
    settings = ServerSettings(
        session=SessionSettings(physics_hz=1000.0),
        study=StudySettings(db=str(d / "study.sqlite"), researcher_token=CRED,
                            output_dir=str(d / "out"), config=config))
    server = LiveServer(settings=settings).start()
    yield server, d
    server.stop()


async def _drive(base: str, headers: dict, b: dict) -> dict:
    """Keyboard, then 3D mouse, then gamepad input into the trial until it commits; returns what
    the states showed in each phase."""
    ws_base = "ws" + base[len("http"):]
    tab = b["tab"]
    viser = await websockets.connect(f"{ws_base}/study/session/{tab}",
                                     subprotocols=[websockets.Subprotocol(SUBPROTOCOL)],
                                     max_size=None)
    await viser.send(camera_message_bytes())

    async def drain() -> None:
        with contextlib.suppress(websockets.ConnectionClosed):
            async for _ in viser:
                pass

    drain_task = asyncio.create_task(drain())
    inp = await websockets.connect(f"{ws_base}/ws/input?tab={tab}")
    await inp.send(json.dumps({"type": "auth", "key": b["input_key"]}))
    seen: dict = {"wrong": [], "notices": [], "x_start": None, "x_after_wrong": None,
                  "x_after_gamepad": None, "live_wrong": 0, "committed": False}
    seq, went = 0, False
    phase = "keyboard"  # then "spacemouse", then the block's device, "gamepad"
    deadline = time.monotonic() + scaled(90.0)
    try:
        async with httpx.AsyncClient(base_url=base, headers=headers) as ah:
            while time.monotonic() < deadline:
                m = json.loads(await asyncio.wait_for(inp.recv(), timeout=scaled(15.0)))
                if m.get("type") != "state" or "study" not in m:
                    continue
                s = m["study"]
                if s["state"] in ("committed", "failed", "abandoned"):
                    seen["committed"] = s["state"] == "committed"
                    return seen
                if s["state"] == "ready" and not went:
                    went = True
                    (await ah.post(f"/study/api/me/live/{tab}/go")).raise_for_status()
                    continue
                if not s["started"]:
                    continue
                if seen["x_start"] is None:
                    seen["x_start"] = m["x"]
                if phase != "gamepad":  # the wrong devices, pushing hard, each until refused
                    device = phase
                    if m["live"]:
                        seen["live_wrong"] += 1
                    if s["input"]["wrong_device"]:
                        seen["wrong"].append(s["input"]["wrong_device"])
                        seen["notices"].append(s["input"]["notice"])
                    seen["x_after_wrong"] = m["x"]
                    # the next device once this state shows the current one refused: causal,
                    # whatever the state rate of a loaded host
                    if s["input"]["wrong_device"] == phase:
                        phase = "spacemouse" if phase == "keyboard" else "gamepad"
                else:  # the block's device
                    device = "gamepad"
                    seen["x_after_gamepad"] = m["x"]
                seq += 1
                await inp.send(json.dumps({"type": "input", "seq": seq, "t": time.time() * 1e3,
                                           "v": [0.0, 1.0], "grasp": False, "device": device}))
        raise TimeoutError("the trial did not commit")
    finally:
        for ws in (inp, viser):
            with contextlib.suppress(Exception):
                await asyncio.wait_for(ws.close(), 2.0)
        drain_task.cancel()


def test_only_the_blocks_device_drives_and_the_device_is_recorded(study):
    server, d = study
    http = httpx.Client(base_url=server.url, timeout=scaled(30.0))
    created = http.post("/study/api/researcher/participants", headers=R).json()
    me = {"X-Participant-Token": created["token"]}
    http.post("/study/api/me/consent", headers=me,
              json={"version": http.get("/study/api/me/next", headers=me).json()["version"]})
    step = http.get("/study/api/me/next", headers=me).json()
    while step["kind"] in ("tutorial", "practice"):
        step = http.post(f"/study/api/me/phase/{step['kind']}/done", headers=me).json()
    assert step["kind"] == "trial" and step["device"] == "joystick"
    b = http.post(f"/study/api/me/trials/{step['index']}/live", headers=me).json()

    # the trial page is handed the study's input settings, read-only, for the block's device
    page = http.get(b["url"]).text
    attr = re.search(r'data-study-input="([^"]*)"', page)
    assert attr is not None
    assert json.loads(html.unescape(attr.group(1))) == {
        "device": "gamepad", "deadzone": 0.2, "sensitivity": 0.7, "deadman": False}

    seen = asyncio.run(_drive(server.url, me, b))
    assert seen["committed"]
    # the wrong devices never made the lease live and never moved the arm
    assert seen["live_wrong"] == 0
    moved_wrong = float(np.hypot(*np.subtract(seen["x_after_wrong"], seen["x_start"])))
    moved_right = float(np.hypot(*np.subtract(seen["x_after_gamepad"], seen["x_after_wrong"])))
    assert moved_wrong < 1e-3, moved_wrong
    assert moved_right > 0.02, moved_right  # the gamepad did move it
    assert {"keyboard", "spacemouse"} <= set(seen["wrong"])
    assert "This block uses the gamepad — connect your gamepad" in seen["notices"][0]

    # the database: the device that drove, samples per device, the refused readings
    store = StudyStore(d / "study.sqlite")
    try:
        pid = store.participants(store.study_ids()[-1])[0].id
        row = store.trial(pid, step["index"])
    finally:
        store.close()
    assert row.input["device"] == "gamepad"
    assert row.input["samples_gamepad"] > 0 and row.input["samples_none"] > 0
    assert row.input["samples_keyboard"] == 0 and row.input["samples_spacemouse"] == 0
    assert row.input["wrong_device"] > 0

    # the MCAP file: every sample names its device; the summary agrees with the database
    rec = read_trial(row.mcap_path)
    assert set(rec.devices) == {"none", "gamepad"}
    assert rec.devices.count("gamepad") == row.input["samples_gamepad"]
    assert rec.input["allowed"] == "gamepad" and rec.input["wrong_device"] == row.input["wrong_device"]
    first_driven = rec.devices.index("gamepad")
    assert all(dv == "none" for dv in rec.devices[:first_driven])
    assert rec.spec["input_device"] == "gamepad"
    assert rec.spec["input_settings"] == {"deadzone": 0.2, "sensitivity": 0.7, "deadman": False}

    # the export has the columns; the dashboard's progress counts the refused readings
    z = zipfile.ZipFile(io.BytesIO(http.get("/study/api/researcher/export", headers=R).content))
    trials = pd.read_csv(z.open("trials.csv"))
    for col in ("input_device", "input_samples_gamepad", "input_samples_none", "input_wrong_device"):
        assert col in trials.columns
    assert trials.loc[trials.idx == step["index"], "input_device"].item() == "gamepad"
    prog = http.get("/study/api/researcher/progress", headers=R).json()["participants"][0]
    assert prog["devices_used"] == ["gamepad"] and prog["wrong_device_inputs"] == row.input["wrong_device"]
    http.close()


# --- migration --------------------------------------------------------------------------------
def test_an_older_database_gets_the_new_columns_on_open(tmp_path):
    path = tmp_path / "old.sqlite"
    store = StudyStore(path)
    sid = store.create_study(StudyConfig.shortened(seed=1))
    p, _ = store.create_participant(sid)
    store.close()
    # make it an older file: without the input and decline columns
    eng = sa.create_engine(f"sqlite:///{path}")
    with eng.begin() as c:
        for col in ("input_device", "input_samples_gamepad", "input_samples_spacemouse",
                    "input_samples_keyboard", "input_samples_none", "input_wrong_device"):
            c.execute(sa.text(f"ALTER TABLE trials DROP COLUMN {col}"))
        c.execute(sa.text("ALTER TABLE participants DROP COLUMN declined_at"))
    eng.dispose()
    store = StudyStore(path)
    try:
        assert store.trials(p.id)[0].input is None
        assert not store.participant(p.id).declined
        store.record_decline(p.id, "v")
        assert store.participant(p.id).declined
    finally:
        store.close()
