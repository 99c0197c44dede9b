"""A researcher's read-only live view of a running session (free play or a study trial).

Drawn by the same code as free play: the 3-D scene is :class:`app.view.scene.SceneView` (the arm,
the desk, the items, the field overlay and the direction arrows) and the plots are the
researcher panel's (:meth:`app.view.panel.ResearcherPanel.build_plots` / ``update``: posterior P(g),
C against C_th and β, m(q) against m_th and m_crit, the loop's status). Added for watching: the
participant's stick as a dot (what the session's input lease executes now, grey while the lease
is not live) and a header that says whose session this is and, once it ends, that it ended.

Invariants:

* Nothing here writes to the session: no method, layout, reset or input request, no lease, no
  input connection, no viser client of the session's own (the spectator's client belongs to
  :class:`app.watch.spectate.SpectateHub`'s separate viser server). The only GUI inputs are this
  spectator's own overlay toggles and camera preset, which change this spectator's picture only.
* The drawing runs on the spectator's own thread, at best-effort priority and at most
  :data:`SPECTATE_HZ` scene updates per second, reading the session's latest snapshot
  (:meth:`app.session.session.Session.wait_snapshot`); a slow spectator skips snapshots, it never
  delays the session's publisher or its 1 kHz loop.
* The method's name is shown only when one is given (free play always; a study trial only when
  its :attr:`participants.study.StudyConfig.spectator_sees_method` is set); otherwise the
  header says it is hidden (the title carries the participant's blind mode label) and the
  summary leaves out whether f_c acts.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.session.engine import Snapshot
from app.session.priority import BEST_EFFORT_NICE, lower_thread_priority
from app.view.flags import OverlayFlags
from app.view.panel import ResearcherPanel
from app.view.scene import SceneView

log = logging.getLogger("iagf.app.watch.spectate")

#: Most scene updates per second a spectator gets [1/s] (the participant's tab gets 40).
SPECTATE_HZ = 20.0
#: Update the plots every n-th spectator update (10 Hz at 20 Hz, the participant panel's rate).
PLOT_EVERY = 2
#: Side of the stick image [px]; the dot's radius [px].
STICK_PX = 96
STICK_DOT_PX = 6
COLOR_STICK_LIVE = (220, 38, 38)
COLOR_STICK_IDLE = (150, 150, 150)


#: Width [px] of the vertical bar beside the ring in a 3-D session (u_z: up above the middle).
STICK_BAR_PX = 20


def stick_image(u: tuple[float, ...] | NDArray[np.float64], live: bool,
                dims: int = 2) -> NDArray[np.uint8]:
    """The stick's deflection ``u`` (unit ball; u[0] away from the base = up, u[1] left = left,
    u[2] up) as a dot in a ring (STICK_PX² RGB) and, in a 3-D session (``dims`` 3), a bar to the
    ring's right whose marker sits above its middle for up (u[2] > 0), below for down, in the
    middle where ``u`` has no third component (a lapsed lease's zero command)
    (STICK_PX × (STICK_PX + STICK_BAR_PX)); red while the lease is live, grey otherwise."""
    n = STICK_PX
    c = (n - 1) / 2.0
    r_ring = c - 2
    three = dims == 3
    width = n + STICK_BAR_PX if three else n
    yy, xx = np.mgrid[0:n, 0:width].astype(float)
    img = np.full((n, width, 3), 250, dtype=np.uint8)
    d = np.hypot(xx - c, yy - c)
    img[np.abs(d - r_ring) <= 0.8] = (120, 120, 120)
    img[((np.abs(xx - c) <= 0.5) | (np.abs(yy - c) <= 0.5)) & (xx < n)] = (215, 215, 215)
    ux, uy = float(u[0]), float(u[1])
    uz = float(u[2]) if three and len(u) >= 3 else 0.0
    norm = float(np.sqrt(ux * ux + uy * uy + uz * uz))
    if norm > 1.0:
        ux, uy, uz = ux / norm, uy / norm, uz / norm
    color = COLOR_STICK_LIVE if live else COLOR_STICK_IDLE
    row, col = c - ux * (r_ring - STICK_DOT_PX), c - uy * (r_ring - STICK_DOT_PX)
    img[np.hypot(xx - col, yy - row) <= STICK_DOT_PX] = color
    if three:
        bc = n + (STICK_BAR_PX - 1) / 2.0  # the bar's centre column
        half = STICK_BAR_PX / 2.0 - 4.0
        top, bottom = 2.0, n - 3.0
        img[(np.abs(xx - bc) <= half) & (yy >= top) & (yy <= bottom)
            & ((np.abs(xx - bc) >= half - 0.8) | (np.abs(yy - top) <= 0.8)
               | (np.abs(yy - bottom) <= 0.8))] = (120, 120, 120)
        img[(np.abs(xx - bc) <= half) & (np.abs(yy - c) <= 0.5)] = (215, 215, 215)
        zrow = c - uz * (c - 2.0 - 3.0)
        img[(np.abs(xx - bc) <= half - 1.5) & (np.abs(yy - zrow) <= 3.0)] = color
    return img


class SpectatorPanel(ResearcherPanel):
    """The researcher panel without its controls: a header, the stick dot, this spectator's
    own overlay toggles and the panel's plots (filled by :meth:`ResearcherPanel.update`)."""

    def __init__(self, client: Any, session: Any, flags: OverlayFlags, *, method: str | None,
                 title: str) -> None:
        super().__init__(client, session, flags)
        self.method = method
        self.method_visible = method is not None
        self.title = title
        self._stick_key: tuple | None = None
        self._stick_dims = 2

    def header_text(self, ended: str | None = None) -> str:
        who = f"**Watching live** · {self.title} · read-only"
        what = (f"method **{self.method}**" if self.method is not None
                else "method hidden by the study's settings")
        if ended is not None:
            return f"{who}<br>**The session has ended** ({ended}); this view no longer updates."
        return f"{who}<br>{what}"

    def build(self, snap: Snapshot) -> None:
        gui = self.client.gui
        self.header = gui.add_markdown(self.header_text())
        self._round = (snap.method, snap.t, len(snap.x))
        with gui.add_folder("Participant's stick"):
            self._stick_dims = len(snap.x)
            self.stick = gui.add_image(stick_image(snap.lease.u, snap.lease.live, self._stick_dims),
                                       label=self.stick_label(self._stick_dims), format="png")
        self.build_overlay_toggles("Field overlay (this view only)")
        self.build_plots(snap)

    def new_round(self, snap: Snapshot) -> bool:
        """Whether ``snap`` starts a new trial (another method, time ran back, another mode);
        if so the plots are emptied. The header is the spectator's own and the panel has no
        controls to follow the switch."""
        prev = self._round
        self._round = (snap.method, snap.t, len(snap.x))
        if prev is None or (prev[0] == snap.method and snap.t >= prev[1] and prev[2] == len(snap.x)):
            return False
        self.clear_plots()
        return True

    def _summary(self, snap: Snapshot) -> str:
        text = super()._summary(snap)
        if self.method_visible:
            return text
        # leave out "applied / not applied (f_c = 0)", which names the method by its effect
        head, _, _ = text.partition("<br>")
        return head

    @staticmethod
    def stick_label(dims: int) -> str:
        """The stick picture's label: what its parts mean in the session's mode."""
        if dims == 3:
            return "deflection (up = away from the base; bar: up/down)"
        return "deflection (up = away from the base)"

    def update_stick(self, snap: Snapshot) -> None:
        u = snap.lease.u
        dims = len(snap.x)
        uz = round(float(u[2]) * 40) if len(u) >= 3 else 0
        key = (round(float(u[0]) * 40), round(float(u[1]) * 40), uz, bool(snap.lease.live), dims)
        if key != self._stick_key:
            self._stick_key = key
            self.stick.image = stick_image(u, snap.lease.live, dims)
            if dims != self._stick_dims:
                self._stick_dims = dims
                self.stick.label = self.stick_label(dims)


def _layout_model(name: str) -> Any:
    """The compiled model of the layout ``name`` (``iagf.sim.scene.build_model``, cached per
    layout), None for a name that is not a layout."""
    from iagf.sim.scene import LAYOUTS, build_model

    layout = LAYOUTS.get(name)
    return None if layout is None else build_model(layout)


class SpectatorView:
    """One spectator's scene and panel over one session; :meth:`start` runs its own thread
    (build, then draw the session's snapshots until it ends or :meth:`close`)."""

    def __init__(self, client: Any, session: Any, *, method: str | None, title: str) -> None:
        self.client = client
        self.session = session
        self.flags = OverlayFlags()
        self.panel = SpectatorPanel(client, session, self.flags, method=method,
                                    title=title)
        self.scene: SceneView | None = None
        self.updates = 0
        self.ended: str | None = None
        self._layout: str | None = None  # the layout whose desk is drawn (None: the engine's)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True,
                                        name=f"spectate-{client.client_id}")

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        lower_thread_priority(BEST_EFFORT_NICE)
        self.session.spectator_joined()
        try:
            serial = -1
            snap, serial = self.session.wait_snapshot(serial, 0.0)
            while snap is None and self.session.alive and not self._stop.is_set():
                snap, serial = self.session.wait_snapshot(serial, 0.5)
            if snap is not None and not self._stop.is_set():
                self._build(snap)
            period = 1.0 / SPECTATE_HZ
            next_at = time.monotonic()
            while not self._stop.is_set() and self.session.alive and snap is not None:
                snap, serial = self.session.wait_snapshot(serial, 0.5)
                if not self.session.alive or self._stop.is_set():
                    break
                now = time.monotonic()
                if now < next_at:
                    self._stop.wait(next_at - now)  # then draw the latest snapshot
                    snap, serial = self.session.wait_snapshot(serial, 0.0)
                next_at = max(next_at + period, time.monotonic())
                self._draw(snap)
            if not self._stop.is_set():
                self._tell_ended(self.session.end_reason or "ended")
        except Exception:
            if not self._stop.is_set():
                log.exception("spectator view stopped")
        finally:
            self.session.spectator_left()

    def _build(self, snap: Snapshot) -> None:
        model = self.session.engine_model()
        layout = getattr(self.session, "layout", None)
        if layout is not None:  # free play: the desk of the layout asked for last (the loop
            model = _layout_model(layout) or model  # sends its first model only)
            self._layout = layout
        with self.client.atomic():
            self.client.gui.configure_theme(control_width="medium", show_logo=False,
                                            show_share_button=False, brand_color=(33, 78, 140))
            self.panel.build(snap)
            self.scene = SceneView(self.client, model=model, flags=self.flags,
                                   method_visible=self.panel.method_visible)
            self.scene.build(snap)
        self.client.flush()

    def _draw(self, snap: Snapshot) -> None:
        if self.scene is None:
            return
        plots = self.updates % PLOT_EVERY == 0
        with self.client.atomic():
            fresh = self.panel.new_round(snap)  # plots emptied
            self._follow_layout()
            self.scene.update(snap, labels=plots or fresh)
            self.panel.update(snap, plots=plots)
            self.panel.update_stick(snap)
        self.client.flush()
        self.updates += 1

    def _follow_layout(self) -> None:
        """Another free-play layout or mode switched to (the participant's panel, the API): draw
        its desk (a shelf) and items from its model, as the session's own view does."""
        layout = getattr(self.session, "layout", None)
        if layout is None or layout == self._layout or self.scene is None:
            return
        model = _layout_model(layout)
        if model is not None:
            self._layout = layout
            self.scene.set_model(model)

    def _tell_ended(self, reason: str) -> None:
        self.ended = reason
        if self.scene is None:
            self.client.gui.add_markdown(f"**The session has ended** ({reason}).")
        else:
            self.panel.header.content = self.panel.header_text(ended=reason)
        self.client.add_notification("Session ended", f"The session you are watching ended "
                                     f"({reason}).", with_close_button=True)
        self.client.flush()

    def describe(self) -> dict[str, Any]:
        """What this spectator's scene shows now (for the API and the tests)."""
        out: dict[str, Any] = {"built": self.scene is not None, "updates": self.updates,
                               "ended": self.ended, "flags": dict(self.flags.__dict__),
                               "method_visible": self.panel.method_visible}
        if self.scene is not None:
            out.update(self.scene.describe())
            out["header"] = self.panel.header.content
            out["poses"] = self.scene.body_positions()
        return out

    def close(self) -> None:
        self._stop.set()
