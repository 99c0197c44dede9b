"""A session's publisher thread: each new snapshot into its tab's view, and its state message.

At most one publish per snapshot the loop reported (``publish_hz`` [Hz]): the state message to
the input websocket first (:meth:`app.session.engine.Snapshot.input_feedback`) — unless the
loop echoed an applied input within the last publish period, which already keeps the page
current — then the scene update, with the panel's plots every ``plot_every``-th publish
(``plot_every_software``-th for a page that draws WebGL in software, whose view is then lit
for it once, ``View.use_software_lighting`` where it has one).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from app.session.engine import Snapshot
from app.session.plan import InputSink, View
from app.session.priority import lower_thread_priority, name_os_thread
from app.session.settings import SessionSettings

log = logging.getLogger("iagf.app.session.publisher")

#: ``next_snapshot(serial)``: block until a snapshot newer than ``serial`` is there, then
#: ``(snapshot, its serial, the applied input's client time [ms])``; None once the session stops.
NextSnapshot = Callable[[int], "tuple[Snapshot, int, float] | None"]


class Publisher:
    """The publisher thread of one session (see the module); :meth:`start` once."""

    def __init__(self, *, make_view: Callable[[], View] | None, next_snapshot: NextSnapshot,
                 send: InputSink, settings: SessionSettings, software_gl: Callable[[], bool],
                 stopped: Callable[[], bool], name: str) -> None:
        self._make_view = make_view
        self._next = next_snapshot
        self._send = send
        self._settings = settings
        self._software_gl = software_gl
        self._stopped = stopped
        self._name = name
        self._nice = 0
        #: the state message is left out when the loop echoed an input this recently [s]
        self._echo_fresh_s = 1.0 / settings.publish_hz
        self._echoed_at = -math.inf  # when the loop last echoed an applied input [perf_counter s]
        self.publishes = 0
        self.publish_times: deque[float] = deque(maxlen=400)
        self.view: View | None = None
        self.thread = threading.Thread(target=self._run, name=f"pub-{name}", daemon=True)

    def start(self, *, nice: int) -> None:
        """Start the thread; ``nice`` > 0: it runs that much lower in priority."""
        self._nice = nice
        self.thread.start()

    def echoed(self) -> None:
        """The loop just echoed an applied input to the page (any thread)."""
        self._echoed_at = time.perf_counter()

    def rate_hz(self) -> float:
        """Publishes per second over the last 400 [Hz] (0 before three)."""
        pub = list(self.publish_times)
        return (len(pub) - 1) / (pub[-1] - pub[0]) if len(pub) > 2 and pub[-1] > pub[0] else 0.0

    def join(self, timeout: float) -> None:
        t = self.thread
        if t.ident is not None and t.is_alive() and t is not threading.current_thread():
            t.join(timeout=timeout)

    def _run(self) -> None:
        view: View | None = None
        name_os_thread()
        if self._nice:
            lower_thread_priority(self._nice)
        try:
            if self._make_view is not None:
                view = self._make_view()
                view.build()
                self.view = view
            serial = 0
            lit = False  # software lighting applied to the view
            while not self._stopped():
                latest = self._next(serial)
                if latest is None:
                    break
                snap, serial, t_echo = latest
                # before the scene update, which it does not depend on
                if time.perf_counter() - self._echoed_at > self._echo_fresh_s:
                    self._send(snap.input_feedback(t_echo=t_echo))
                if view is not None and self._software_gl() and not lit:
                    hook: Any = getattr(view, "use_software_lighting", None)
                    lit = hook is None or bool(hook())
                if view is not None:
                    s = self._settings
                    every = s.plot_every_software if lit else s.plot_every
                    view.update(snap, plots=self.publishes % every == 0)
                self.publishes += 1
                self.publish_times.append(time.perf_counter())
        except Exception:
            log.exception("session %s…: publisher crashed", self._name)
        finally:
            if view is not None:
                try:
                    view.close()
                except Exception:
                    log.exception("session %s…: view close failed", self._name)
