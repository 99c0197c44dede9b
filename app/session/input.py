"""Operator input from the browser: message validation, the input lease and the rate cap.

The browser's injected script (``web_assets/iagf_input.js``) reads a gamepad, a SpaceMouse or the
keyboard and sends JSON messages over ``/ws/input``. Nothing it sends is trusted:

* :func:`parse_input_message` validates every message (size, JSON, types, finite numbers, the
  device deflection ``|v| ≤ 1``) and raises :class:`InputRejected` naming what was wrong.
* :class:`InputLease` turns accepted deflections into the command the control loop uses. The
  command is a *lease*: it is only valid for ``lease_s`` (150 ms, the stale-input stop of teleop
  servo stacks) after the last fresh message; a hidden tab or a disconnect revokes it at once.
  An expired or revoked lease commands zero deflection, so the arm holds.
* :class:`app.session.rate_cap.RateCap` (a token bucket per connection) drops messages over
  the cap before they are parsed.

Deflection ``u`` is dimensionless in the unit disc (planar sessions: ``[u_x, u_y]``) or the unit
ball (3-D sessions: ``[u_x, u_y, u_z]``, ``u_z > 0`` up); the session scales it by
``max_speed`` [m/s] to the paper's human command velocity ``v_h``. A reading keeps the number of
components it came with; the engine takes ``v_h[:dims]`` and pads a missing ``u_z`` with 0.
Times here are seconds of a monotonic server clock passed in by the caller (this module reads
no clock itself).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from enum import StrEnum

from iagf.devices import INPUT_DEVICE_OF, Device, InputDevice

#: Largest accepted input message [bytes]; a gamepad message is ~150 bytes.
MAX_MESSAGE_BYTES = 4096
#: Input lease [s]: no fresh input for this long and the command decays to zero. It is measured
#: from the server's receipt times, so a steady one-way delay shifts every receipt alike and
#: never lapses it; a one-way jitter of ±J widens a 60 Hz gap to at most 1/60 s + 2J, under the
#: lease while J < 66 ms (lapses per minute behind a proxy: ``benchmarks/network.py``). Only a
#: stall (no input for 150 ms at the server) lapses it — the hold it exists for.
LEASE_S = 0.150
#: Largest accepted sequence number: 2^31 − 1, over a year of messages at 60 Hz. Sequence
#: numbers start afresh with each input connection (:meth:`InputLease.connect`), so neither a
#: huge one nor a long session can leave a tab unable to send newer ones.
MAX_SEQ = 2**31 - 1
#: Largest round trip a page may report in ``rtt`` [ms] (a minute; anything longer is a lie).
MAX_RTT_MS = 60_000.0
#: Deepest JSON nesting accepted in an input message (a valid one has depth 2).
MAX_DEPTH = 8
#: Most components of a deflection ``v``: (u_x, u_y) in the desk plane, u_z (up) in a 3-D
#: session. A free-play lease takes either; a study's lease takes 2 (planar).
MAX_INPUT_DIMS = 3


class InputRejected(ValueError):
    """An input message was refused; the message says why. Nothing was changed."""


#: Plain words for each input device, for what the participant's page says.
DEVICE_WORDS: dict[InputDevice, str] = {
    InputDevice.GAMEPAD: "gamepad",
    InputDevice.SPACEMOUSE: "3D mouse",
    InputDevice.KEYBOARD: "keyboard",
}


def input_device_for(study_device: object) -> InputDevice:
    """The input device that drives trials of ``study_device`` (a ``participants.study.Device``
    or its value); raises ``ValueError`` naming the valid study devices."""
    try:
        return INPUT_DEVICE_OF[Device(study_device)]
    except (ValueError, KeyError, TypeError):
        raise ValueError(f"unknown study device {study_device!r}; valid: "
                         f"{sorted(d.value for d in INPUT_DEVICE_OF)}") from None


@dataclass(frozen=True)
class DeviceInput:
    """One device reading: deflection ``u`` (|u| ≤ 1 over all its components), grasp button,
    enable. ``u`` = (u_x, u_y) in the desk plane, or (u_x, u_y, u_z) from a page in a 3-D
    session (u_z > 0: up), as the page sent it."""

    seq: int
    t_client: float  # client timestamp [ms], echoed back for latency
    u: tuple[float, float] | tuple[float, float, float]
    grasp: bool
    device: InputDevice
    #: the page's latest measured input→state round trip [ms] (``rtt``), None if not sent
    rtt_ms: float | None = None
    #: the dead-man state the page sent (``enable``), None if it sent none
    enabled: bool | None = None


@dataclass(frozen=True)
class Visibility:
    """The page became hidden (revoke the lease) or visible again."""

    seq: int
    t_client: float
    hidden: bool


@dataclass(frozen=True)
class Ping:
    """A latency probe; the server answers with the echoed timestamp."""

    seq: int
    t_client: float


InputMessage = DeviceInput | Visibility | Ping

_TYPES = ("input", "visibility", "ping")
_ALLOWED_KEYS = {
    "input": {"type", "seq", "t", "v", "grasp", "device", "enable", "rtt"},
    "visibility": {"type", "seq", "t", "hidden"},
    "ping": {"type", "seq", "t"},
}


def _finite(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputRejected(f"{name} must be a number, got {type(value).__name__}")
    try:
        f = float(value)
    except OverflowError:
        raise InputRejected(f"{name} must be finite, got an integer of "
                            f"{len(str(abs(value)))} digits") from None
    if not math.isfinite(f):
        raise InputRejected(f"{name} must be finite, got {value!r}")
    return f


def _bool(name: str, value: object) -> bool:
    if not isinstance(value, bool):
        raise InputRejected(f"{name} must be true or false, got {type(value).__name__}")
    return value


def parse_input_message(raw: str | bytes) -> InputMessage:
    """Validate one websocket message and return it typed; raise :class:`InputRejected`.

    Format (JSON object): ``{"type": "input", "seq": int ≥ 0, "t": client time [ms],
    "v": [u_x, u_y] with u_x² + u_y² ≤ 1 (a 3-D session's page: [u_x, u_y, u_z] with
    u_x² + u_y² + u_z² ≤ 1, u_z > 0 up), "grasp": bool, "device": "gamepad" | "spacemouse" |
    "keyboard", "enable"?: bool, "rtt"?: 0 ≤ ms ≤ 60000}`` (``rtt``: the page's latest measured
    input→state round trip, recorded in the trial's network statistics, never used to steer);
    ``{"type": "visibility", "seq", "t", "hidden": bool}``;
    ``{"type": "ping", "seq", "t"}``. An input with ``enable: false`` (dead-man released)
    is read as zero deflection and no grasp.
    """
    size = len(raw.encode() if isinstance(raw, str) else raw)
    if size > MAX_MESSAGE_BYTES:
        raise InputRejected(f"message of {size} bytes exceeds the {MAX_MESSAGE_BYTES}-byte cap")
    depth = _nesting(raw)
    if depth > MAX_DEPTH:
        raise InputRejected(f"message nests {depth} levels deep (at most {MAX_DEPTH})")
    try:
        obj = json.loads(raw)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputRejected(f"message is not valid JSON: {exc}") from None
    except ValueError as exc:  # e.g. an integer past Python's digit limit
        raise InputRejected(f"message holds a value Python cannot read: {exc}") from None
    if not isinstance(obj, dict):
        raise InputRejected(f"message must be a JSON object, got {type(obj).__name__}")
    kind = obj.get("type")
    if kind not in _TYPES:
        raise InputRejected(f"type must be one of {list(_TYPES)}, got {kind!r}")
    unknown = set(obj) - _ALLOWED_KEYS[kind]
    if unknown:
        raise InputRejected(f"unknown field(s) {sorted(unknown)} in a {kind!r} message")
    seq = obj.get("seq")
    if isinstance(seq, bool) or not isinstance(seq, int) or not 0 <= seq <= MAX_SEQ:
        shown = (f"an integer of {len(str(abs(seq)))} digits"
                 if isinstance(seq, int) and abs(seq) > 10**12 else repr(seq)[:40])
        raise InputRejected(f"seq must be an integer in [0, 2^31), got {shown}")
    if "t" not in obj:
        raise InputRejected("t (client timestamp [ms]) is missing")
    t = _finite("t", obj["t"])
    if kind == "ping":
        return Ping(seq=seq, t_client=t)
    if kind == "visibility":
        if "hidden" not in obj:
            raise InputRejected("hidden is missing in a 'visibility' message")
        return Visibility(seq=seq, t_client=t, hidden=_bool("hidden", obj["hidden"]))
    v = obj.get("v")
    if not isinstance(v, list) or len(v) not in (2, 3):
        shown = repr(v) if len(repr(v)) <= 80 else repr(v)[:77] + "..."
        raise InputRejected("v must be a list of two numbers [u_x, u_y] (or three, "
                            f"[u_x, u_y, u_z], in a 3-D session), got {shown}")
    u = tuple(_finite(f"v[{i}]", c) for i, c in enumerate(v))
    norm = math.hypot(*u)
    if norm > 1.0 + 1e-6:
        raise InputRejected(f"|v| must be <= 1 (a device deflection), got {norm:.4g}")
    if norm > 1.0:
        u = tuple(c / norm for c in u)
    grasp = _bool("grasp", obj.get("grasp", False))
    try:
        device = InputDevice(obj.get("device"))
    except ValueError:
        raise InputRejected(
            f"device must be one of {[d.value for d in InputDevice]}, got {obj.get('device')!r}"
        ) from None
    enabled = None
    if "enable" in obj:
        enabled = _bool("enable", obj["enable"])
        if not enabled:
            u, grasp = (0.0,) * len(u), False
    rtt = None
    if "rtt" in obj:
        rtt = _finite("rtt", obj["rtt"])
        if not 0.0 <= rtt <= MAX_RTT_MS:
            raise InputRejected(f"rtt must be in [0, {MAX_RTT_MS:.0f}] ms, got {rtt!r}")
    return DeviceInput(seq=seq, t_client=t, u=u, grasp=grasp, device=device, rtt_ms=rtt,
                       enabled=enabled)


def _nesting(raw: str | bytes) -> int:
    """The deepest bracket nesting in ``raw``, counting brackets outside JSON strings only
    (one linear pass; the parser's recursion is never reached on deep input)."""
    text = raw.decode("utf-8", "replace") if isinstance(raw, bytes) else raw
    depth = deepest = 0
    in_str = escaped = False
    for ch in text:
        if in_str:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_str = False
        elif ch == '"':
            in_str = True
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth -= 1
    return deepest


class LeaseReason(StrEnum):
    """Why the lease commands what it does (:attr:`LeasedCommand.reason`): LIVE, or why not."""

    LIVE = "live"
    NO_INPUT_YET = "no input yet"
    STALE = "stale"  # no fresh input for lease_s
    HIDDEN = "hidden"
    DISCONNECTED = "disconnected"


@dataclass(frozen=True)
class LeasedCommand:
    """What the control loop executes now: deflection ``u`` and grasp, and why.

    ``u`` has the components of the reading granted (2, or 3 from a 3-D session's page); the
    zero command of a lapsed, hidden or disconnected lease is ``(0.0, 0.0)`` (an engine pads
    a missing u_z with 0)."""

    u: tuple[float, float] | tuple[float, float, float]
    grasp: bool
    live: bool  # False: expired, hidden or disconnected -> u = 0
    reason: LeaseReason  # LIVE, or why the command is zero
    seq: int  # sequence number of the last accepted input (-1: none)
    t_client: float  # its client timestamp [ms] (for the latency echo)
    expired_at: float | None  # server time [s] at which the lease lapsed, if it did
    #: the device of the last accepted input (None: none yet); it drives while ``live``
    device: InputDevice | None = None


class InputLease:
    """The operator command as a lease of ``lease_s`` seconds (not thread-safe; lock outside).

    ``grant`` records a fresh device reading at server time ``now`` [s]; ``command(now)``
    returns it while ``now − t_last ≤ lease_s`` and the page is visible, else zero deflection
    and no grasp. Out-of-order messages (``seq`` not above the last accepted) are ignored.

    :meth:`restrict` (a study trial) lets only one input device drive: a reading of any other
    device is refused (no grant, so without the right device the lease lapses and the arm
    holds) and counted in :attr:`wrong_device`, and :attr:`last_wrong` names the device and
    when it was last refused. With ``require_enable`` a reading of the allowed device that does
    not say ``enable: true`` (the dead-man held) is granted as zero deflection, no grasp
    (:attr:`deadman_released` says the last one was).
    :attr:`dims` (set by :meth:`restrict`) is the most components a reading may have: a
    study trial is planar (the paper's protocol), so its restricted lease refuses a
    3-component reading (counted in :attr:`wrong_dims`; nothing else changes) rather than hand
    its planar engine a command it cannot take; free play (``restrict(None)``) takes 2 or 3
    and its engine takes ``v_h[:dims]``.
    :attr:`accepted` counts the accepted readings per device; :attr:`current` is the command
    :meth:`command` handed out last (the loop's, read by its engine on the same thread).
    """

    def __init__(self, *, lease_s: float = LEASE_S) -> None:
        if not (math.isfinite(lease_s) and lease_s > 0):
            raise ValueError(f"lease_s must be a positive number of seconds, got {lease_s!r}")
        self.lease_s = lease_s
        self._u: tuple[float, ...] = (0.0, 0.0)
        self._grasp = False
        self._t_last: float | None = None
        self._seq = -1
        self._t_client = 0.0
        self._hidden = False
        self._connected = True
        self._revoked_at: float | None = None
        self._device: InputDevice | None = None
        self.only: InputDevice | None = None  # restrict(): the one device that may drive
        self.require_enable = False
        self.dims = MAX_INPUT_DIMS  # restrict(): the most components a reading may have
        self.wrong_dims = 0  # readings refused: more components than ``dims``
        self.deadman_released = False  # the last granted reading was held by the dead-man rule
        self.wrong_device = 0  # readings refused: another device than ``only``
        self.last_wrong: tuple[InputDevice, float] | None = None  # (device, server time [s])
        self.accepted: dict[InputDevice, int] = {d: 0 for d in InputDevice}
        self.current: LeasedCommand | None = None

    def restrict(self, device: InputDevice | None, *, require_enable: bool = False,
                 dims: int | None = None) -> None:
        """Let only ``device`` drive from now on (None: any device, as in free play);
        ``require_enable``: its readings move the arm only with the dead-man held; ``dims``:
        the most components a reading may have (None: 2 for a restricted lease — a study
        trial is planar — and :data:`MAX_INPUT_DIMS` for free play)."""
        if device is not None and not isinstance(device, InputDevice):
            raise ValueError(f"restrict() takes an app.session.input.InputDevice or None, got {device!r}")
        if dims is None:
            dims = MAX_INPUT_DIMS if device is None else 2
        if isinstance(dims, bool) or dims not in (2, 3):
            raise ValueError(f"restrict(dims=...) takes 2 or 3 (components of a reading), "
                             f"got {dims!r}")
        self.only = device
        self.require_enable = bool(require_enable) and device is not None
        self.dims = int(dims)

    def grant(self, msg: DeviceInput, now: float) -> bool:
        """Accept a fresh reading; False (and no change) when it is older than the last one,
        or from another device than the one :meth:`restrict` allows (counted), or with more
        components than :attr:`dims` (counted)."""
        if msg.seq <= self._seq:
            return False
        device = InputDevice(msg.device)  # an InputDevice, or its value
        if self.only is not None and device is not self.only:
            self.wrong_device += 1
            self.last_wrong = (device, now)
            return False
        u, grasp = msg.u, msg.grasp
        if len(u) > self.dims:
            self.wrong_dims += 1
            return False
        self.deadman_released = self.require_enable and msg.enabled is not True
        if self.deadman_released:
            u, grasp = (0.0,) * len(u), False
        self._u, self._grasp, self._t_last = u, grasp, now
        self._seq, self._t_client = msg.seq, msg.t_client
        self._device = device
        self.accepted[device] += 1
        self._revoked_at = None
        return True

    def set_hidden(self, hidden: bool, now: float) -> None:
        """The page was hidden (revokes the lease at once) or shown again."""
        self._hidden = hidden
        if hidden:
            self._revoked_at = now

    def disconnect(self, now: float) -> None:
        """The input connection closed: revoke until a new connection grants again."""
        self._connected = False
        self._revoked_at = now

    def connect(self) -> None:
        """A new input connection attached; it must still send fresh input to move, and its
        sequence numbers start afresh (any ``seq`` ≥ 0 is newer than the last connection's)."""
        self._connected = True
        self._t_last = None
        self._seq = -1
        self._t_client = 0.0

    def command(self, now: float) -> LeasedCommand:
        """The command valid at server time ``now`` [s] (also kept as :attr:`current`)."""
        self.current = cmd = self._command(now)
        return cmd

    def _command(self, now: float) -> LeasedCommand:
        zero = (0.0, 0.0)
        dev, seq, t_client = self._device, self._seq, self._t_client
        if not self._connected:
            return LeasedCommand(zero, False, False, LeaseReason.DISCONNECTED, seq, t_client,
                                 self._revoked_at, dev)
        if self._hidden:
            return LeasedCommand(zero, False, False, LeaseReason.HIDDEN, seq, t_client,
                                 self._revoked_at, dev)
        if self._t_last is None:
            return LeasedCommand(zero, False, False, LeaseReason.NO_INPUT_YET, seq, t_client,
                                 None, dev)
        if now - self._t_last > self.lease_s:
            return LeasedCommand(zero, False, False, LeaseReason.STALE, seq, t_client,
                                 self._t_last + self.lease_s, dev)
        return LeasedCommand(self._u, self._grasp, True, LeaseReason.LIVE, seq, t_client, None,
                             dev)
