"""The replay page of one browser tab: the live view's scene, a timeline and the trial's plots.

The 3-D scene is :class:`app.view.scene.SceneView` — the same drawing code as the live view, fed
with :class:`app.watch.replay.TrialReplay` snapshots. The GUI (viser) holds:

* a summary line (participant, trial, method, task, outcome);
* the timeline: a slider over trial time [s] with the trial's events (switch prompts, grasps,
  timeout) as marks, *Play* / *Pause* buttons and a speed of 0.25×–4×;
* the overlay toggles of the live panel (fused, IntGF, SinGF, arrows);
* the plots of the live panel — posterior P(g), confidence C against C_th and β, m(q) against
  m_th and m_crit — over the trial up to the current time.

One player thread per tab advances the slider while playing (trial time advances by the wall
time elapsed × speed); every change of the slider's value, from the player or from the user's
scrub, draws the frame at that time (:meth:`ReplayView.show`), under one lock.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import numpy as np

from app.view.flags import OverlayFlags
from app.view.plots import GOAL_COLORS, X_SERIES, scales, series
from app.view.scene import SceneView
from app.view.toggles import add_overlay_toggles
from app.watch.replay import TrialReplay
from iagf.config import IAGFConfig
from participants.recording import FRAME_PERIOD_S

log = logging.getLogger("iagf.app.watch.replay")

#: Playback speeds offered (label -> factor of trial time per wall time).
SPEEDS = {"0.25×": 0.25, "0.5×": 0.5, "1×": 1.0, "2×": 2.0, "4×": 4.0}
#: How often the player advances the timeline while playing [s] (30 Hz).
PLAYER_PERIOD_S = 1.0 / 30.0


class ReplayView:
    """Scene + timeline + plots of one client. ``build`` once (off viser's callback thread),
    then the player and the GUI callbacks call :meth:`show`; :meth:`close` stops the player."""

    def __init__(self, client: Any, replay: TrialReplay, *, config: IAGFConfig = IAGFConfig()) -> None:
        self.client = client
        self.replay = replay
        self.config = config
        self.flags = OverlayFlags()
        self.scene: SceneView | None = None
        self.playing = False
        self.speed = 1.0
        self.t = 0.0
        self.index = -1
        self.shown = 0  # frames drawn so far
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._player = threading.Thread(target=self._play_loop, daemon=True, name="replay-player")

    # ------------------------------------------------------------------ build
    def build(self) -> None:
        r = self.replay
        snap = r.snapshot(0)
        gui = self.client.gui
        with self.client.atomic():
            s = r.summary()
            gui.add_markdown(
                f"**Replay** · participant {s['participant'] or '—'} · trial "
                f"{'—' if s['index'] is None else s['index'] + 1} · **{s['method'] or '—'}** "
                f"({s['mode_label'] or '—'}) · task {s['task'] or '—'} · {s['device'] or '—'} · "
                f"outcome **{s['status'] or '—'}** after {s['duration_s']:.2f} s"
                + (f" · **3-D field** ({s['layout']})" if s.get("dims") == 3 else ""))
            with gui.add_folder("Timeline"):
                marks = tuple((round(m.t, 3), m.label) for m in r.marks) or None
                self.slider = gui.add_slider("t [s]", min=0.0, max=round(r.duration, 3),
                                             step=FRAME_PERIOD_S, initial_value=0.0, marks=marks)
                self.play_button = gui.add_button("Play", hint="Play from the current time.")
                self.pause_button = gui.add_button("Pause")
                self.speed_box = gui.add_dropdown("Speed", tuple(SPEEDS), initial_value="1×")
                self.events_md = gui.add_markdown(self._events_text())
            add_overlay_toggles(gui, self.flags, "Field overlay",
                                on_change=lambda: self.show(self.t, force=True))
            self._add_plots(snap)
            self.scene = SceneView(self.client, model=r.model, flags=self.flags)
            self.scene.build(snap)
        self.client.flush()
        @self.slider.on_update
        def _(_: Any) -> None:
            self.show(float(self.slider.value))

        @self.play_button.on_click
        def _(_: Any) -> None:
            self.play()

        @self.pause_button.on_click
        def _(_: Any) -> None:
            self.pause()

        @self.speed_box.on_update
        def _(_: Any) -> None:
            self.speed = SPEEDS.get(self.speed_box.value, self.speed)

        self.show(0.0, force=True)
        self._player.start()

    def _add_plots(self, snap: Any) -> None:
        gui, cfg = self.client.gui, self.config
        empty = np.zeros(0)
        with gui.add_folder("Goal inference"):
            self.plot_p = gui.add_uplot(
                (empty,) * (1 + len(snap.goals)),
                (X_SERIES,) + tuple(series(f"P({g})", GOAL_COLORS[i % 3]) for i, g in enumerate(snap.goals)),
                title="posterior P(g)", aspect=2.2, scales=scales(0.0, 1.0))
            self.plot_cb = gui.add_uplot(
                (empty,) * 4,
                (X_SERIES, series("C", "#7c3aed"), series("C_th", "#7c3aed", 1, [4, 4]),
                 series("β", "#0f766e")),
                title="confidence C and arbitration β", aspect=2.2, scales=scales(0.0, 1.0))
        with gui.add_folder("Manipulability"):
            self.plot_m = gui.add_uplot(
                (empty,) * 4,
                (X_SERIES, series("m(q)", "#1f2937"), series(f"m_th={cfg.m_th:g}", "#d97706", 1, [4, 4]),
                 series(f"m_crit={cfg.m_crit:g}", "#dc2626", 1, [2, 3])),
                title="m(q) vs m_th, m_crit", aspect=2.2, scales=scales(0.0, 0.12))

    def _events_text(self) -> str:
        marks = self.replay.marks
        if not marks:
            return "no events recorded"
        return "<br>".join(("▶ " if m.t <= self.t else "· ") + f"{m.t:.2f} s — {m.label}" for m in marks)

    # ------------------------------------------------------------------ drawing
    def show(self, t: float, *, force: bool = False) -> None:
        """Draw the frame at trial time ``t`` [s] (clamped to the trial) and the plots up to it."""
        r = self.replay
        with self._lock:
            if self.scene is None:
                return
            t = min(max(float(t), 0.0), r.duration)
            self.t = t
            i = r.frame_index(t)
            if i == self.index and not force:
                return
            self.index = i
            snap = r.snapshot(i)
            s = r.series_until(snap.t)
            n = len(s["t"])
            cfg = self.config
            with self.client.atomic():
                self.scene.update(snap, labels=True)
                self.plot_p.data = (s["t"],) + tuple(s["posterior"][:, k] if n else np.zeros(0)
                                                     for k in range(len(snap.goals)))
                self.plot_cb.data = (s["t"], s["C"], np.full(n, cfg.C_th), s["beta"])
                self.plot_m.data = (s["t"], s["m"], np.full(n, cfg.m_th), np.full(n, cfg.m_crit))
                self.events_md.content = self._events_text()
            self.client.flush()
            self.shown += 1

    # ------------------------------------------------------------------ playing
    def play(self) -> None:
        with self._lock:
            if self.t >= self.replay.duration:
                self.slider.value = 0.0  # at the end: play from the start
            self.playing = True

    def pause(self) -> None:
        with self._lock:
            self.playing = False

    def _play_loop(self) -> None:
        last = time.monotonic()
        while not self._stop.wait(PLAYER_PERIOD_S):
            now = time.monotonic()
            dt, last = now - last, now
            if not self.playing:
                continue
            try:
                with self._lock:
                    t = min(self.t + dt * self.speed, self.replay.duration)
                    if t >= self.replay.duration:
                        self.playing = False
                    self.slider.value = round(t, 3)  # its callback draws the frame
                    self.t = t
            except Exception:  # a client gone mid-update: stop this tab's player, say why
                log.exception("replay player stopped")
                return

    def describe(self) -> dict[str, Any]:
        """What this tab's scene shows now (for the API and the tests): time, frame, playing,
        the Panda hand's and the items' node positions as sent to the client, the overlay."""
        with self._lock:
            out: dict[str, Any] = {"t": self.t, "index": self.index, "playing": self.playing,
                                   "speed": self.speed, "shown": self.shown,
                                   "slider": float(self.slider.value) if self.scene else None}
            if self.scene is not None:
                out["scene"] = self.scene.describe()
                out["poses"] = self.scene.body_positions()
                out["plot_points"] = int(len(self.plot_m.data[0]))
            return out

    def close(self) -> None:
        self._stop.set()
