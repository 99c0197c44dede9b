"""The input websocket's rate cap: a token bucket per connection (:class:`RateCap`).

Invariant: over any window of ``T`` seconds at most ``burst + rate·T`` messages are allowed;
a dropped message changes nothing but the :attr:`RateCap.dropped` count.
"""

from __future__ import annotations

#: Accepted input rate per connection [messages/s] (sustained) and burst [messages].
RATE_PER_S = 250.0
#: (one second's worth: messages that queue up while the server is busy arrive together)
RATE_BURST = 250.0


class RateCap:
    """Token bucket: ``allow(now)`` is False once more than ``burst`` messages arrive faster
    than ``rate`` per second [1/s]. Dropped messages change nothing."""

    def __init__(self, *, rate: float = RATE_PER_S, burst: float = RATE_BURST) -> None:
        if rate <= 0 or burst < 1:
            raise ValueError(f"RateCap needs rate > 0 and burst >= 1, got {rate!r}, {burst!r}")
        self.rate, self.burst = rate, burst
        self._tokens = burst
        self._t: float | None = None
        self.dropped = 0

    def allow(self, now: float) -> bool:
        if self._t is not None:
            self._tokens = min(self.burst, self._tokens + (now - self._t) * self.rate)
        self._t = now
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            return True
        self.dropped += 1
        return False
