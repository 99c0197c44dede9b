"""The loop's latest output as a session's other threads read it: :class:`LoopState` (thread-safe).

Written by the loop's outputs (:class:`app.session.handle.LoopOutputs`: a report at the
publish rate, a crash once); read by the publisher, the spectators and the API. Invariants:
``serial`` counts the reports taken (it rises by one per report); the lease lapses are kept
once each, in the order the loop observed them (``observed_at`` rising).
"""

from __future__ import annotations

import logging
import math
import threading
from collections import deque

from app.session.engine import Snapshot
from app.session.input import LeasedCommand
from app.session.messages import LeaseEvent, LoopReport

log = logging.getLogger("iagf.app.session.session")


class LoopState:
    """See the module. ``stopped``: the session's stop event (set: every wait returns)."""

    def __init__(self, stopped: threading.Event, *, label: str) -> None:
        self._stopped = stopped
        self._label = label
        self.lock = threading.Lock()
        self._changed = threading.Condition(self.lock)
        self.snapshot: Snapshot | None = None
        self.serial = 0
        self.applied_seq = -1
        self.applied_t_client = 0.0
        self.lease: LeasedCommand | None = None
        self._lease_events: deque[LeaseEvent] = deque(maxlen=64)
        self._last_event_at = -math.inf  # observed_at of the newest lease event taken [s]
        self.error: str | None = None
        self.input_accepted = 0

    def take(self, report: LoopReport) -> None:
        """A report of the loop: its snapshot becomes the latest (any thread)."""
        with self.lock:
            self.snapshot = report.snapshot
            self.serial += 1
            self.lease = report.lease
            self.applied_seq = report.lease.seq
            self.applied_t_client = report.lease.t_client
            self.input_accepted = report.input_accepted
            # the report repeats the loop's last few lapses (newest last, observed_at rising):
            # take only those newer than the newest taken, not a search of the deque per event
            for ev in report.lease_events:
                if ev.observed_at > self._last_event_at:
                    self._last_event_at = ev.observed_at
                    self._lease_events.append(ev)
                    log.info("session %s: input lease lapsed (%s)", self._label, ev.reason)
            self._changed.notify_all()

    def fail(self, error: str) -> None:
        """The loop crashed with ``error``: waits return from now on."""
        with self.lock:
            self.error = error
            self._changed.notify_all()

    def wake(self) -> None:
        """Wake every wait (the session is stopping)."""
        with self.lock:
            self._changed.notify_all()

    def lease_events(self) -> list[LeaseEvent]:
        with self.lock:
            return list(self._lease_events)

    def wait_newer(self, serial: int, timeout: float) -> tuple[Snapshot | None, int]:
        """The latest snapshot and its serial once it differs from ``serial``, or after
        ``timeout`` [s], or once the session stops or its loop crashed."""
        with self.lock:
            if self.serial == serial and not self._stopped.is_set() and self.error is None:
                self._changed.wait(timeout)
            return self.snapshot, self.serial

    def next_after(self, serial: int) -> tuple[Snapshot, int, float] | None:
        """Block until a snapshot newer than ``serial``: ``(snapshot, serial, the applied
        input's client time [ms])``; None once the session stops or its loop crashed."""
        with self.lock:
            while self.serial == serial and not self._stopped.is_set():
                if self.error is not None:
                    break
                self._changed.wait(timeout=0.5)
            if self._stopped.is_set() or self.error is not None:
                return None
            return self.snapshot, self.serial, self.applied_t_client  # type: ignore[return-value]
