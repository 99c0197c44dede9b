"""The researcher panel of one tab (viser GUI): method, overlay toggles, live inference plots.

* Header: names the method now driving the arm, and under it the round's outcome banner
  (:mod:`iagf.outcome`: "Grasped B ✓", "Missed — nothing between the fingers", "Item C knocked
  over — Restart"), also raised as a viser notification; *Restart* puts the arm and the items
  back to the layout.
* Method: NA / SA / IAGF-SA (paper, Sec. "User Study": NA executes the raw input, SA the
  blended action, IAGF-SA the blended action plus the guidance force f_c). Switching restarts
  the free-play trial with the new method; the header renames it at once and the plots start
  empty from the new trial's t = 0 (so does a restart).
* 3-D field (free play only): the 3-D field mode (the command, the field and Eq. 1
  in x, y and z; the overlay a surface about the gripper) or the paper's planar protocol; a
  switch starts a new trial with the method kept, on the layout where it supports the mode
  (else "shelf" in 3-D; back in 2-D the layout the session had).
* Field overlay: IntGF, SinGF, the fused field and the direction arrows, each toggleable.
* Live plots (10 s window, 10 Hz): the posterior P(g) per goal; the confidence C against C_th
  and the arbitration β; the manipulability m(q) against m_th and m_crit.
* Status: the input lease, the latest command, and the control loop's timing.

GUI callbacks run on viser's threads: they only enqueue requests to the session (or flip the
view's overlay flags), never touch the simulation.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from app.session.engine import Snapshot
from app.view.flags import OverlayFlags
from app.view.plots import GOAL_COLORS, LIVE_X_SERIES, WINDOW_S, live_scales, series
from app.view.style import field_applied
from app.view.toggles import add_overlay_toggles
from iagf.config import IAGFConfig
from iagf.field import FieldMode
from iagf.methods import Method
from iagf.outcome import OutcomeKind
from iagf.sim.scene import LAYOUTS

#: The method menu's choices (their names), in the paper's order.
METHODS = tuple(m.value for m in Method)
METHOD_HELP = {
    Method.NA: "No assistance: the raw human command drives the impedance controller.",
    Method.SA: "Shared autonomy: the blended action a_SA = (1−β)·a_h + β·a_r; f_c = 0.",
    Method.IAGF_SA: "Blended action plus the guidance force f_c of the fused field (Eq. 1).",
}
#: The outcome banner's colour (CSS) and the notification's colour (viser), by outcome.
OUTCOME_COLOR = {OutcomeKind.GRASPED: "#16a34a", OutcomeKind.MISSED: "#b45309",
                 OutcomeKind.KNOCKED_OVER: "#dc2626"}
OUTCOME_NOTIFICATION = {OutcomeKind.GRASPED: "green", OutcomeKind.MISSED: "yellow",
                        OutcomeKind.KNOCKED_OVER: "red"}


class ResearcherPanel:
    """GUI of one client; ``update`` is called by the session's publisher thread."""

    def __init__(self, client: Any, session: Any, flags: OverlayFlags,
                 config: IAGFConfig = IAGFConfig()) -> None:
        self.client = client
        self.session = session
        self.flags = flags
        self.config = config
        n = int(WINDOW_S * 10) + 1
        self._t: deque[float] = deque(maxlen=n)
        self._p: list[deque[float]] = []
        self._C: deque[float] = deque(maxlen=n)
        self._beta: deque[float] = deque(maxlen=n)
        self._m: deque[float] = deque(maxlen=n)
        self._n = n

    def build(self, snap: Snapshot) -> None:
        gui = self.client.gui
        self.header = gui.add_markdown(self._header(self.session.method, self._dims()))
        self.banner = gui.add_markdown("")
        restart = gui.add_button("Restart", hint="Arm back to the start pose, items back to "
                                                 "the layout.")
        self._outcome_key: tuple | None = None
        self._scene_banner: Any = None  # the outcome's label in the 3-D view
        self._notification: Any = None
        self._round: tuple[str, float, int] | None = (snap.method, snap.t, len(snap.x))
        with gui.add_folder("Method"):
            self.method = gui.add_dropdown("Method", METHODS, initial_value=self.session.method,
                                           hint="Switching restarts the free-play trial.")
            self.method_help = gui.add_markdown(METHOD_HELP[self.session.method])
            layout = getattr(self.session, "layout", None)
            self.layout = None
            if layout is not None:
                self.layout = gui.add_dropdown(
                    "Layout", tuple(LAYOUTS), initial_value=layout,
                    hint="Desk layout; 'singular' puts C by the base column, where SinGF acts; "
                         "'shelf' (3-D only) raises B on a shelf above A. Switching restarts "
                         "the trial.")
            self.dims_box = None
            if getattr(self.session, "dims", None) is not None and hasattr(self.session,
                                                                          "request_dims"):
                self.dims_box = gui.add_checkbox(
                    "3-D field", initial_value=self.session.dims == 3,
                    hint="Steer in x, y and z (the field a surface about the gripper); off: the "
                         "paper's planar protocol. Switching restarts the trial.")

        @self.method.on_update
        def _(_: Any) -> None:
            value = self.method.value
            if value in METHODS and value != self.session.method:
                self.session.request_method(value)
                # at once, before the new trial's snapshot
                self.header.content = self._header(value, self._dims())
            self.method_help.content = METHOD_HELP.get(value, "")

        @restart.on_click
        def _(_: Any) -> None:
            self.session.request_reset()

        if self.layout is not None:
            @self.layout.on_update
            def _(_: Any) -> None:
                from iagf.errors import IAGFError

                value = self.layout.value
                if value in LAYOUTS and value != self.session.layout:
                    try:
                        self.session.request_layout(value)
                    except IAGFError as exc:  # a 3-D-only layout in 2-D, or the reverse
                        self.layout.value = self.session.layout
                        self.client.add_notification("Layout not switched", str(exc),
                                                     with_close_button=True,
                                                     auto_close_seconds=8.0, color="yellow")

        if self.dims_box is not None:
            @self.dims_box.on_update
            def _(_: Any) -> None:
                dims = 3 if self.dims_box.value else 2
                if dims != self.session.dims:
                    self.session.request_dims(dims)
                    self.header.content = self._header(self.session.method, dims)
                    if self.layout is not None and self.layout.value != self.session.layout:
                        self.layout.value = self.session.layout  # "shelf", or back

        self.build_overlay_toggles("Field overlay")
        self.build_plots(snap)

    def build_overlay_toggles(self, title: str) -> None:
        """The overlay's checkboxes and legend in a folder ``title``; they set :attr:`flags`."""
        self.toggles = add_overlay_toggles(self.client.gui, self.flags, title)

    def build_plots(self, snap: Snapshot) -> None:
        """The read-only part: the summary line, the three live plots and the status line
        (what :meth:`update` fills; the spectator's panel, :mod:`app.watch.spectator_view`, too).

        The plots' x axis is time relative to the latest sample, fixed at [−WINDOW_S, 0] s
        (:func:`app.view.plots.live_scales`). Criterion: the browser's cost per update. viser's
        client re-scales an auto-scaled x axis after every data update, a second full redraw of
        the plot; a fixed range is not re-scaled, so each update redraws each plot once, and the
        tick labels stay put (``benchmarks/frame_gaps.py`` measures the frame gaps)."""
        gui = self.client.gui
        cfg = self.config
        goals = snap.goals
        self._p = [deque(maxlen=self._n) for _ in goals]
        empty = np.zeros(0)
        with gui.add_folder("Goal inference"):
            self.summary = gui.add_markdown(self._summary(snap))
            self.plot_p = gui.add_uplot(
                (empty,) * (1 + len(goals)),
                (LIVE_X_SERIES,) + tuple(series(f"P({g})", GOAL_COLORS[i % 3])
                                         for i, g in enumerate(goals)),
                title="posterior P(g)", aspect=2.2, scales=live_scales(0.0, 1.0),
            )
            self.plot_cb = gui.add_uplot(
                (empty,) * 4,
                (LIVE_X_SERIES, series("C", "#7c3aed"), series("C_th", "#7c3aed", 1, [4, 4]),
                 series("β", "#0f766e")),
                title="confidence C and arbitration β", aspect=2.2, scales=live_scales(0.0, 1.0),
            )
        with gui.add_folder("Manipulability"):
            self.plot_m = gui.add_uplot(
                (empty,) * 4,
                (LIVE_X_SERIES, series("m(q)", "#1f2937"),
                 series(f"m_th={cfg.m_th:g}", "#d97706", 1, [4, 4]),
                 series(f"m_crit={cfg.m_crit:g}", "#dc2626", 1, [2, 3])),
                title="m(q) vs m_th, m_crit", aspect=2.2, scales=live_scales(0.0, 0.12),
            )
        with gui.add_folder("Status", expand_by_default=False):
            self.status = gui.add_markdown("")

    def _summary(self, snap: Snapshot) -> str:
        g = "—" if snap.g_star is None else snap.goals[snap.g_star]
        fused = snap.fields.get("fused")
        shape = snap.overlay_fields.get("fused")  # the standing shape while no push is given
        mode = "—" if shape is None else ("damping" if shape.mode is FieldMode.PASSIVE else "stiffness")
        acts = field_applied(snap.method)
        applied = "applied" if acts else "not applied (f_c = 0)"
        if fused is None and shape is not None:
            applied = "no push: no force" if acts else applied
        return (f"g* = **{g}** · C = {snap.C:.2f} · β = {snap.beta:.2f} · m = {snap.m:.3f}<br>"
                f"field: {mode}, {applied} · |f_c| = {float(np.linalg.norm(snap.f_c)):.2f} N")

    def _dims(self) -> int:
        """The session's free-play mode (2 where it has none: a study)."""
        return getattr(self.session, "dims", None) or 2

    @staticmethod
    def _header(method: str, dims: int = 2) -> str:
        mode = " · **3-D field**" if dims == 3 else ""
        return (f"**IAGF-SA demo** · free play · method **{method}**{mode}<br>"
                "Steer the end-effector to an item and grasp it"
                + (" (up/down: right stick or triggers, E/Q)." if dims == 3 else "."))

    def new_round(self, snap: Snapshot) -> bool:
        """Whether ``snap`` starts a new trial (another method, or time ran back: a restart,
        a layout switch, the reset after a grasp); if so the header names its method and the
        plots are emptied, so no line runs back in time."""
        prev = self._round
        self._round = (snap.method, snap.t, len(snap.x))
        if prev is None or (prev[0] == snap.method and snap.t >= prev[1]
                            and prev[2] == len(snap.x)):  # (another mode: a new trial)
            return False
        self.header.content = self._header(snap.method, len(snap.x))
        # switched elsewhere (the API): the menu follows, unless a newer choice is on its way
        if self.method.value != snap.method and self.session.method == snap.method:
            self.method.value = snap.method
            self.method_help.content = METHOD_HELP.get(snap.method, "")
        self._follow_mode(len(snap.x))
        self.clear_plots()
        self.summary.content = self._summary(snap)
        return True

    def clear_plots(self) -> None:
        """Empty the plots and their windows (a new trial: no line runs back in time)."""
        for d in (self._t, self._C, self._beta, self._m, *self._p):
            d.clear()
        empty = np.zeros(0)
        for plot in (self.plot_p, self.plot_cb, self.plot_m):
            plot.data = tuple(empty for _ in plot.data)

    def _follow_mode(self, dims: int) -> None:
        """The "3-D field" box and the layout menu follow a switch made elsewhere (the API,
        ``Session.request_dims`` / ``request_layout``) once a trial of the session's new mode
        (``dims``, from the snapshot) runs; not while a newer choice is on its way."""
        box = self.dims_box
        if box is not None and getattr(self.session, "dims", None) == dims and box.value != (dims == 3):
            box.value = dims == 3
        menu = self.layout
        layout = getattr(self.session, "layout", None)
        if menu is not None and layout in LAYOUTS and menu.value != layout:
            menu.value = layout

    def update_outcome(self, snap: Snapshot) -> None:
        """The outcome banner (and a notification when it changes); empty while none."""
        o = snap.outcome
        key = None if o is None else (o.kind, o.item, o.t)
        if key == self._outcome_key:
            return
        self._outcome_key = key
        old, self._notification = self._notification, None
        if old is not None:
            old.remove()
        label = self._scene_banner
        if o is None:
            self.banner.content = ""
            if label is not None:
                label.visible = False
            return
        color = OUTCOME_COLOR[o.kind]
        body = "Press <b>Restart</b> to set the desk up again."
        if snap.reset_in is not None:
            body = f"The desk resets in {snap.reset_in:.0f} s — or press <b>Restart</b>."
        elif o.kind is OutcomeKind.MISSED:
            body = "Line the gripper up over the item (the footprint turns green), then grasp."
        self.banner.content = (f"<div style='font-size:1.15em;font-weight:700;color:{color}'>"
                               f"{o.title}</div>{body}")
        x, y, z = (float(v) for v in (snap.x[0], snap.x[1], snap.z))
        if label is None:  # one label, in the 3-D view over the gripper, reused
            self._scene_banner = self.client.scene.add_label(
                "/outcome", o.title, position=(x, y, z + 0.16), anchor="bottom-center",
                font_screen_scale=1.6)
        else:
            label.text = o.title
            label.position = (x, y, z + 0.16)
            label.visible = True
        self._notification = self.client.add_notification(
            o.title, body.replace("<b>", "").replace("</b>", ""), with_close_button=True,
            auto_close_seconds=None if o.sticky else 4.0,
            color=OUTCOME_NOTIFICATION[o.kind])

    def describe(self) -> dict[str, Any]:
        """What the panel shows now (for the API and the tests): header, banner, the outcome's
        label in the scene, the plotted times [s] and the number of points plotted."""
        label = self._scene_banner
        return {"header": self.header.content, "banner": self.banner.content,
                "outcome_label": None if label is None or not label.visible else label.text,
                "plot_t": [float(v) for v in self._t],  # simulated times [s] plotted
                "plot_points": int(len(self.plot_p.data[0]))}

    def update(self, snap: Snapshot, *, plots: bool) -> None:
        if not plots:
            return
        cfg = self.config
        self._t.append(snap.t)
        for i, d in enumerate(self._p):
            d.append(float(snap.posterior[i]))
        self._C.append(snap.C)
        self._beta.append(snap.beta)
        self._m.append(snap.m)
        t = np.fromiter(self._t, float)
        t -= t[-1]  # [s] before the latest sample: the fixed x range of build_plots
        n = len(t)
        self.plot_p.data = (t,) + tuple(np.fromiter(d, float) for d in self._p)
        self.plot_cb.data = (t, np.fromiter(self._C, float), np.full(n, cfg.C_th),
                             np.fromiter(self._beta, float))
        self.plot_m.data = (t, np.fromiter(self._m, float), np.full(n, cfg.m_th),
                            np.full(n, cfg.m_crit))
        self.summary.content = self._summary(snap)
        st = self.session.status_light()
        lease = snap.lease
        self.status.content = (
            f"input lease: **{lease.reason}** (seq {lease.seq}) · "
            f"v_h = [{', '.join(f'{float(v):+.3f}' for v in snap.v_h)}] m/s<br>"
            f"loop: {st['ticks']} ticks, {st['missed']} missed, jitter p99 "
            f"{st['jitter_p99'] * 1e3:.2f} ms · scene {st['publish_hz']:.0f} Hz"
        )
