"""A session's rates and limits (:class:`SessionSettings`), where its loop runs (:class:`Isolation`).

Invariants: every rate is a positive finite number [Hz], ``publish_hz ≤ physics_hz``; the
capacities are integers ≥ 0 or None (None: derived from the CPU count).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from enum import StrEnum

from app.session.input import LEASE_S
from iagf.config import IAGFConfig


class Isolation(StrEnum):
    """Where a session's control loop runs (one :mod:`app.session.handle` implementation each)."""

    #: its own process (``multiprocessing`` forkserver) with its own interpreter lock: no other
    #: session, publisher or the proxy can delay its ticks, and a crash ends only that session
    PROCESS = "process"
    #: a thread of the server process (for engine factories that cannot be pickled)
    THREAD = "thread"


ISOLATIONS = tuple(i.value for i in Isolation)
#: Scene updates per second of a best-effort session, at most [Hz] (half the default 40: its
#: share of the server's CPU halves with it; see :mod:`app.session.priority`).
BEST_EFFORT_PUBLISH_HZ = 20.0


@dataclass(frozen=True)
class SessionSettings:
    """Rates and limits of a session (keyword-only options, SI units)."""

    physics_hz: float = 1000.0  # MuJoCo step and Eq. 1 impedance [Hz]
    publish_hz: float = 40.0  # scene updates to the browser [Hz] (30–60 Hz)
    plot_every: int = 4  # update the panel's plots every n-th publish (10 Hz at 40 Hz)
    #: ... and every n-th publish for a page that draws WebGL in software (2 Hz at 40 Hz): each
    #: redraw of the three plots is a long task there (benchmarks.frame_gaps)
    plot_every_software: int = 20
    lease_s: float = LEASE_S  # input lease [s]
    max_speed: float = IAGFConfig().max_speed  # deflection 1 -> this speed [m/s]
    #: Where the control loop runs (:class:`Isolation`; its value as a string is accepted).
    isolation: Isolation = Isolation.PROCESS
    #: Sessions whose loops run at full priority; later ones (while that many are live) run
    #: best-effort at a lower priority (see :mod:`app.session.priority`). None: 2 per CPU core
    #: (what a 2-core machine holds in real time with its scenes, benchmarks/serve.py).
    realtime_sessions: int | None = None
    #: While at most this many sessions are live, each loop echoes every applied input to its
    #: page at once; past it the state rides with the scene at the publish rate (the extra
    #: messages of a saturated machine cost scene rate; figures in benchmarks/README.md).
    #: None: as many as realtime sessions (:attr:`realtime_capacity`).
    echo_sessions: int | None = None

    def __post_init__(self) -> None:
        for name in ("realtime_sessions", "echo_sessions"):
            n = getattr(self, name)
            if n is not None and (isinstance(n, bool) or not isinstance(n, int) or n < 0):
                raise ValueError(f"SessionSettings.{name} must be an integer >= 0 or None, "
                                 f"got {n!r}")
        if self.isolation not in ISOLATIONS:
            raise ValueError(f"SessionSettings.isolation must be one of {ISOLATIONS}, "
                             f"got {self.isolation!r}")
        object.__setattr__(self, "isolation", Isolation(self.isolation))
        for name in ("physics_hz", "publish_hz", "lease_s", "max_speed"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"SessionSettings.{name} must be a positive number, got {v!r}")
        if self.publish_hz > self.physics_hz:
            raise ValueError("SessionSettings.publish_hz must not exceed physics_hz")

    @property
    def realtime_capacity(self) -> int:
        """How many sessions run at full priority at once."""
        if self.realtime_sessions is not None:
            return self.realtime_sessions
        return 2 * (os.cpu_count() or 1)

    @property
    def echo_capacity(self) -> int:
        """Up to how many live sessions the loops echo inputs at once."""
        if self.echo_sessions is not None:
            return self.echo_sessions
        return self.realtime_capacity

    def loop_options(self, *, realtime: bool = True) -> dict[str, float]:
        """The :class:`app.session.loop.ControlLoop` options these settings give; a best-effort
        session (``realtime=False``) publishes at most :data:`BEST_EFFORT_PUBLISH_HZ`."""
        options = {"physics_hz": self.physics_hz, "publish_hz": self.publish_hz,
                   "lease_s": self.lease_s, "max_speed": self.max_speed}
        if not realtime:
            options["publish_hz"] = min(options["publish_hz"], BEST_EFFORT_PUBLISH_HZ)
        return options
