"""The session's engine: ``iagf.trial.Trial`` behind the :class:`app.session.engine.Engine` protocol.

The trial pipeline (sim + decision + field + controller) lives in :mod:`iagf.trial`; this
module only adapts: the human command in, a :class:`app.session.engine.Snapshot` out (the
trial's state projected by name, :func:`iagf.records.project`).
"""

from __future__ import annotations

from dataclasses import dataclass

import logging

import numpy as np
from numpy.typing import NDArray

from app.session.engine import Engine, Snapshot
from app.session.input import LeasedCommand
from iagf.config import IAGFConfig
from iagf.policies.kind import PolicyKind
from iagf.outcome import free_play_outcome
from iagf.records import project
from iagf.sim.scene import ITEM_NAMES

log = logging.getLogger("iagf.app.session.engine")

#: Bodies the scene renders: the Panda's links (URDF names) and the items.
ROBOT_BODIES = (
    "panda_link0", "panda_link1", "panda_link2", "panda_link3", "panda_link4", "panda_link5",
    "panda_link6", "panda_link7", "panda_hand", "panda_leftfinger", "panda_rightfinger",
)


def rendered_bodies(model) -> tuple[tuple[str, ...], NDArray[np.int64]]:
    """Names and MuJoCo ids of the bodies to render (robot links present in the model, items)."""
    names = [n for n in ROBOT_BODIES if _body_id(model, n) >= 0]
    names += [f"item_{n}" for n in ITEM_NAMES]
    return tuple(names), np.array([_body_id(model, n) for n in names], dtype=np.int64)


def _body_id(model, name: str) -> int:
    import mujoco

    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)


#: Free play: an S1 task (the trial needs one); a grasped round resets (arm and items back to
#: the layout) after this much simulated time [s] — long enough to read the banner "Grasped B ✓"
#: that says so — or at once on Restart.
FREE_PLAY_RESTART_S = 5.0
FREE_PLAY_TIMEOUT_S = 3600.0


#: The free-play modes: 2 = the paper's planar protocol (the default), 3 = the 3-D extension.
DIMS = (2, 3)
#: The layout a 3-D free-play session starts on when none that supports 3-D is asked for: the
#: one made for 3-D (a raised item whose heading from the start nearly coincides with one on
#: the desk, so only the vertical component of the command tells them apart).
LAYOUT_3D = "shelf"
#: The layout a session falls back to when it goes back to 2-D from a 3-D-only layout and has
#: no planar layout of its own to return to.
LAYOUT_2D = "default"


def check_dims(dims: object) -> int:
    """``dims`` as an int of :data:`DIMS`; :class:`iagf.errors.IAGFError` naming it otherwise."""
    from iagf.errors import IAGFError

    if isinstance(dims, bool) or not isinstance(dims, (int, np.integer)) or int(dims) not in DIMS:
        raise IAGFError(f"dims must be 2 (planar) or 3, got {dims!r}")
    return int(dims)


def layout_dims(layout: str) -> tuple[int, ...]:
    """The modes the desk layout ``layout`` supports (``Layout.dims``; (2,) for a layout that
    does not say). :class:`iagf.errors.IAGFError` lists the valid layouts for an unknown name."""
    from iagf.sim.scene import get_layout

    return tuple(getattr(get_layout(layout), "dims", (2,)))


def check_layout_dims(layout: str, dims: int) -> None:
    """Refuse (:class:`iagf.errors.IAGFError`) a layout that does not support ``dims``."""
    from iagf.errors import IAGFError
    from iagf.sim.scene import LAYOUTS

    if dims not in layout_dims(layout):
        fits = [n for n in LAYOUTS if dims in layout_dims(n)]
        raise IAGFError(f"layout {layout!r} does not support {dims}-D free play "
                        f"(it supports {'/'.join(f'{d}-D' for d in layout_dims(layout))}); "
                        f"layouts for {dims}-D: {fits}")


class TrialEngine:
    """A free-play ``iagf.trial.Trial`` of ``method``; restarts itself when the trial ends.

    ``dims`` 2 (the paper's planar protocol) or 3: the trial's mode (``TrialSpec.dims``);
    :meth:`command` takes v_h of 2 or 3 components and uses the first ``dims`` of them (a
    missing z is 0)."""

    def __init__(self, method: str, *, policy: PolicyKind | str = PolicyKind.ACT,
                 config: IAGFConfig = IAGFConfig(), seed: int = 0, layout: str = "default",
                 dims: int = 2) -> None:
        self.method = method
        self.layout = layout
        self.policy = PolicyKind.parse(policy)
        self.config = config
        self.seed = seed
        self.dims = check_dims(dims)
        self._v_h = np.zeros(self.dims)
        self._grasp = False
        self._restarts = 0
        self._new_trial()

    def _new_trial(self) -> None:
        from iagf.methods import Method
        from iagf.scenarios import TASKS, Scenario
        from iagf.trial import Trial, TrialSpec

        spec = TrialSpec(method=Method.parse(self.method), task=TASKS[Scenario.S1][0],
                         timeout_s=FREE_PLAY_TIMEOUT_S, policy=self.policy, config=self.config,
                         seed=self.seed, free_play=True, layout=self.layout, dims=self.dims)
        self.trial = Trial(spec)
        self.arm = self.trial.arm
        self.model = self.arm.model
        self._names, self._ids = rendered_bodies(self.model)
        self._done_at: float | None = None
        self._last_key: tuple | None = None  # new trial: resend the command
        self._items = [i for i, n in enumerate(self._names) if n.startswith("item_")]
        self._standing_key: int | None = None
        self._standing: dict | None = None

    def command(self, v_h: NDArray[np.float64], grasp: bool) -> None:
        """The leased command, validated into a :class:`~iagf.command.HumanCommand` only when it
        changes (the loop calls this every tick; the input arrives at ~60 Hz).

        ``v_h`` [m/s]: 2 or 3 components; the trial takes the first :attr:`dims` of them (a
        planar trial ignores a z, a 3-D trial gets z = 0 for a 2-component input)."""
        from iagf.command import HumanCommand

        if self.dims == 3:
            self._command3(v_h, grasp)
            return
        key = (float(v_h[0]), float(v_h[1]), bool(grasp))
        if key == self._last_key:
            return
        if len(v_h) != 2:
            v_h = np.asarray(v_h, dtype=float)[:2]
        self._v_h, self._grasp = v_h, grasp
        self.trial.set_command(HumanCommand.from_velocity(v_h, grasp=grasp,
                                                          max_speed=self.config.max_speed))
        self._last_key = key

    def _command3(self, v_h: NDArray[np.float64], grasp: bool) -> None:
        from iagf.command import HumanCommand

        v = np.zeros(3)
        n = min(len(v_h), 3)
        v[:n] = np.asarray(v_h, dtype=float)[:n]
        key = (float(v[0]), float(v[1]), float(v[2]), bool(grasp))
        if key == self._last_key:
            return
        self._v_h, self._grasp = v, grasp
        self.trial.set_command(HumanCommand.from_velocity(v, grasp=grasp,
                                                          max_speed=self.config.max_speed))
        self._last_key = key

    def tick(self) -> None:
        trial = self.trial
        trial.tick()
        if trial.done:
            if self._done_at is None:
                self._done_at = trial.t
                log.info("free-play trial ended (%s); restarting in %.1f s", trial.outcome,
                         FREE_PLAY_RESTART_S)
            elif trial.t - self._done_at >= FREE_PLAY_RESTART_S:
                self._restarts += 1
                self._new_trial()

    def observe(self, *, method: str, lease: LeasedCommand) -> Snapshot:
        """The trial's state (:attr:`iagf.trial.Trial.state`) projected onto a
        :class:`~app.session.engine.Snapshot` by field name (t, x, x_dot, z, v_h, posterior,
        C, beta, m, f_c, dims), plus what the session adds: the rendered bodies' poses, the
        goals, the fields by overlay key, the grasp command, the lease, the recent events as
        text, the standing fields, the free-play outcome and the reset countdown."""
        st = self.trial.state  # (reads arm.x first: the kinematics below are of this state)
        d = self.arm.data
        goals = tuple(ITEM_NAMES)
        events = tuple(f"{e.t:.1f}s {e.kind}" + (f" {e.goal}" if e.goal else "")
                       for e in st.events[-4:])
        if st.done:
            events += (f"trial ended: {st.outcome}",)
        body_quat = d.xquat[self._ids].copy()
        outcome = free_play_outcome(
            st.events, {self._names[i][5:]: body_quat[i] for i in self._items}, t=float(st.t))
        reset_in = None
        if self._done_at is not None:
            reset_in = max(0.0, FREE_PLAY_RESTART_S - (float(st.t) - self._done_at))
        return project(
            st, Snapshot, method=method, body_names=self._names,
            body_pos=d.xpos[self._ids].copy(), body_quat=body_quat, goals=goals,
            goal_pos=np.array([self.trial.goal_positions[g] for g in goals]),
            g_star=int(st.g_star) if self.trial.samples else None,
            fields={"IntGF": st.intent, "SinGF": st.singular, "fused": st.field},
            grasp=self._grasp, lease=lease, events=events, standing=self._standing_fields(st),
            outcome=outcome, reset_in=reset_in)

    def _standing_fields(self, st) -> dict | None:
        """The fields' shapes while the human gives no direction (:mod:`iagf.field_shape`),
        once per decision step; None while the acting fields exist or before the first step.
        v_r,S with no motion: the plane direction of ∇_x m, as the trial takes it."""
        out = self.trial.decision_output
        if out is None or st.intent is not None or st.done:
            return None
        key = len(self.trial.samples)
        if key != self._standing_key:
            from iagf.field_shape import standing_fields

            cfg = self.config
            spec = self.trial.spec
            v_r_S = None
            if spec.use_singularity_field and st.m <= cfg.m_th:
                g = self.arm.manipulability_gradient()[:self.dims]  # (3,) in 3-D
                n = float(np.linalg.norm(g))
                v_r_S = g / n if n > 1e-12 else None
            self._standing = standing_fields(
                v_r_I=out.v_r_I if spec.use_intent_field else None, C=float(out.C),
                m=float(st.m), v_r_S=v_r_S, config=cfg)
            self._standing_key = key
        return self._standing


def make_trial_engine(method: str, layout: str = "default", dims: int = 2, *,
                      policy: PolicyKind | str = PolicyKind.ACT) -> Engine:
    """The engine of one free-play session for ``method`` ("NA", "SA" or "IAGF-SA") on the desk
    ``layout`` (a name of :data:`iagf.sim.scene.LAYOUTS`) in ``dims`` (2: planar, 3): the trial
    pipeline with the learned (ACT) policies (``policy="analytic"``: the analytic ones).
    Missing or malformed weights raise :class:`iagf.errors.ModelFormatError` (the session ends
    and its page says what to run)."""
    return TrialEngine(method, policy=policy, layout=layout, dims=dims)


@dataclass(frozen=True)
class FreePlayEngines:
    """``make_engine(method)`` of free play on the desk ``layout`` in ``dims`` (2: the paper's
    planar protocol, 3: the extension); picklable, so process-isolated loops can build it.
    :meth:`with_layout` is how a session switches layout (the researcher panel's "Layout" menu)
    or mode (its "3-D field" toggle). ``planar_layout``: the layout to return to when a session
    goes back to 2-D (the one it had before it went to 3-D); None: :attr:`layout` if it is
    planar, else :data:`LAYOUT_2D`. ``policy``: the robot policies (a
    :class:`iagf.policies.kind.PolicyKind` or its name: "act", the learned ones, or "analytic"),
    kept across switches."""

    layout: str = "default"
    dims: int = 2
    planar_layout: str | None = None
    policy: PolicyKind = PolicyKind.ACT

    def __post_init__(self) -> None:
        from iagf.errors import IAGFError

        object.__setattr__(self, "dims", check_dims(self.dims))
        try:
            object.__setattr__(self, "policy", PolicyKind(self.policy))
        except (ValueError, TypeError):
            raise IAGFError(f"policy must be 'act' or 'analytic', got {self.policy!r}") from None
        check_layout_dims(self.layout, self.dims)  # IAGFError: unknown layout, or not this mode
        if self.planar_layout is not None:
            check_layout_dims(self.planar_layout, 2)

    def __call__(self, method: str) -> Engine:
        return make_trial_engine(method, layout=self.layout, dims=self.dims, policy=self.policy)

    def with_layout(self, layout: "str | FreePlayEngines") -> "FreePlayEngines":
        """Another layout in the same mode (a name; :class:`iagf.errors.IAGFError` if it does
        not support the mode), or the factory a session chose (:meth:`with_dims`'s result,
        which the loop's "layout" message carries as it is)."""
        if isinstance(layout, FreePlayEngines):
            return layout
        return FreePlayEngines(layout, self.dims, self.planar_layout, self.policy)

    def with_dims(self, dims: int) -> "FreePlayEngines":
        """The same free play in ``dims``: to 3-D the layout is kept where it supports 3-D, else
        :data:`LAYOUT_3D`, and the planar layout is remembered; back to 2-D the session gets
        the layout it had (a 3-D-only one: :data:`LAYOUT_2D`)."""
        dims = check_dims(dims)
        if dims == self.dims:
            return self
        if dims == 3:
            name = self.layout if 3 in layout_dims(self.layout) else LAYOUT_3D
            return FreePlayEngines(name, 3, self.layout, self.policy)
        name = self.planar_layout or self.layout
        return FreePlayEngines(name if 2 in layout_dims(name) else LAYOUT_2D, 2, None, self.policy)

    def target(self, dims: int) -> tuple[str, int]:
        """(layout, dims) that :meth:`with_dims` would switch to."""
        f = self.with_dims(dims)
        return f.layout, f.dims


def free_play_engines(layout: str | None = None, dims: int = 2) -> FreePlayEngines:
    """``make_engine(method)`` for free play on ``layout`` in ``dims`` (``iagf-sa serve --layout
    --dims``); layout None: "default" in 2-D, :data:`LAYOUT_3D` in 3-D.
    :class:`iagf.errors.IAGFError` lists the valid layouts for an unknown name and names a
    layout that does not support ``dims``."""
    dims = check_dims(dims)
    if layout is None:
        layout = "default" if dims == 2 else LAYOUT_3D
    return FreePlayEngines(layout, dims)
