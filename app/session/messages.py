"""The messages of a session's control loop: what goes into its inbox and what comes out.

Into the loop (:data:`ToLoop`, each stamped with ``t``, the server time it was sent
[``time.perf_counter`` s]): the session's :class:`app.session.handle.LoopHandle` queues them
(a thread's loop drains the queue each tick, a process's loop reads them from its pipe) and
:meth:`app.session.loop.ControlLoop.handle` applies them with ``match``.

Out of a loop process (:data:`FromLoop`, over the same pipe): :class:`LoopReady` once,
:class:`LoopReport` at the publish rate, :class:`InputEcho` when a new input is applied,
:class:`app.session.clock.TickStats` periodically, :class:`LoopCrashed` before it exits on an
error. A loop in a thread hands the same records to the session's callbacks directly.

All are frozen slotted dataclasses: immutable once sent, and pickled small across the pipe.
A receiver refuses any other object with :class:`UnknownMessage`, before it changes anything.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from app.session.clock import TickStats
from app.session.engine import Snapshot
from app.session.input import DeviceInput, LeasedCommand


class UnknownMessage(TypeError):
    """A loop or its session received an object that is none of its messages; nothing changed."""


# ---------------------------------------------------------------------- into the loop
@dataclass(frozen=True, slots=True)
class InputReading:
    """A validated device reading from the page (granted by the loop's input lease or not)."""

    reading: DeviceInput
    t: float


@dataclass(frozen=True, slots=True)
class PageVisibility:
    """The page was hidden (``hidden``: the lease is revoked at once) or shown again."""

    hidden: bool
    t: float


@dataclass(frozen=True, slots=True)
class InputConnected:
    """A new input connection attached: its sequence numbers start afresh."""

    t: float


@dataclass(frozen=True, slots=True)
class InputDisconnected:
    """The input connection closed: the lease is revoked until a new one grants."""

    t: float


@dataclass(frozen=True, slots=True)
class EchoInputs:
    """Echo each applied input to the page at once (``on``), or let the state ride with the
    publishes (the registry decides, :func:`app.session.registry.echo_on`)."""

    on: bool
    t: float


@dataclass(frozen=True, slots=True)
class SwitchMethod:
    """Restart the trial with ``method`` (free play: NA / SA / IAGF-SA)."""

    method: str
    t: float


@dataclass(frozen=True, slots=True)
class SwitchLayout:
    """Restart the trial on another desk layout: a layout name, or the engine factory of another
    mode (``FreePlayEngines.with_dims``'s result), handed to the factory's ``with_layout``."""

    layout: Any
    t: float


@dataclass(frozen=True, slots=True)
class Restart:
    """Restart the trial (same method, same layout)."""

    t: float


@dataclass(frozen=True, slots=True)
class StopLoop:
    """End the loop (the session is closing)."""

    t: float


ToLoop = (InputReading | PageVisibility | InputConnected | InputDisconnected | EchoInputs
          | SwitchMethod | SwitchLayout | Restart | StopLoop)
#: The types of :data:`ToLoop`, for checks at the boundary (``isinstance(msg, TO_LOOP)``).
TO_LOOP: tuple[type, ...] = ToLoop.__args__  # type: ignore[attr-defined]


# ---------------------------------------------------------------------- out of the loop
@dataclass(frozen=True, slots=True)
class LeaseEvent:
    """A lapse of the input lease as the loop saw it (server perf_counter seconds)."""

    reason: str
    last_input_at: float | None  # when the last fresh input arrived
    expired_at: float | None  # when the lease lapsed by rule (last input + lease_s)
    observed_at: float  # the tick that first executed the zero command
    seq: int


@dataclass(frozen=True, slots=True)
class LoopReport:
    """What the loop hands out at the publish rate: the snapshot and the lease it ran under."""

    snapshot: Snapshot
    lease: LeasedCommand
    ticks: int
    missed: int
    dropped: int
    input_accepted: int
    lease_events: tuple[LeaseEvent, ...]  # the last few lapses (newest last)


@dataclass(frozen=True, slots=True)
class LoopReady:
    """The loop is built: its engine's MuJoCo model (read-only, for drawing the static scene)."""

    model: Any


@dataclass(frozen=True, slots=True)
class InputEcho:
    """The input websocket's state message right after the tick that applied a new input
    (:meth:`app.session.engine.Snapshot.input_feedback`)."""

    state: dict[str, Any]


@dataclass(frozen=True, slots=True)
class LoopCrashed:
    """The loop raised: ``error`` (the exception's repr) and its traceback; the loop has ended."""

    error: str
    detail: str | None = None


FromLoop = LoopReady | LoopReport | InputEcho | TickStats | LoopCrashed
FROM_LOOP: tuple[type, ...] = FromLoop.__args__  # type: ignore[attr-defined]


def refuse(msg: object, takes: tuple[type, ...]) -> UnknownMessage:
    """The :class:`UnknownMessage` for ``msg``, naming what the receiver takes."""
    return UnknownMessage(f"unknown loop message {msg!r} (a {type(msg).__name__}); "
                          f"takes {', '.join(t.__name__ for t in takes)}")
