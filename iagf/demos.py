"""Demonstrations for the per-goal policies, collected in the simulator (``iagf-sa collect``).

Paper, Sec. "Robot Decision": "demonstrations are collected from multiple operators under varied
initial conditions". Here the operators are scripted *demonstrator styles* driving the real
MuJoCo :class:`iagf.sim.arm.SimArm` through the same command path a human uses (a plane
velocity v [m/s] at the policy rate, a = x + τ·v, x_d = a, ẋ_d = v held for one decision
period), then pressing grasp over the item.

A demonstrator heading from x0 to item g follows a quadratic Bézier path
``B(s) = (1−s)²x0 + 2s(1−s)c + s²p_g`` (the control point c is bowed sideways by
``curvature``·‖p_g − x0‖, random side) on the minimum-jerk time law ``s = 10φ³ − 15φ⁴ + 6φ⁵``,
``φ = t/T``, ``T = 1.875·L/peak_speed`` (L the path length), so its peak speed is
``peak_speed`` (× U(0.85, 1.15) per episode). The command is the path velocity plus a feedback
``gain·(B(s) − x)``, plus an Ornstein–Uhlenbeck motor noise of standard deviation ``noise``
(time constant 0.3 s), capped at ``max_speed``. ``hesitation`` is the rate [1/s] of pauses of
``pause_s`` during which the path clock stops. The demonstrator presses grasp once within
``GRASP_RADIUS`` of the item and slower than ``GRASP_SPEED``.

Varied initial conditions: the layout jittered by the episode seed (:meth:`Layout.jittered`),
both layouts of :data:`iagf.sim.scene.LAYOUTS`, and a start offset: the arm is first driven (not
recorded) to a start drawn uniformly in a disc of radius ``START_RADIUS`` around the layout's
start (a third of the episodes start at the layout's start itself).

On-disk format (version :data:`FORMAT_VERSION`), one folder::

    manifest.json        {"format_version", "kind": "iagf-demos", "config": {horizon, policy_rate,
                          max_speed, window}, "goals": ["A","B","C"], "styles": {name: style},
                          "seed", "counts": {"total", "per_goal", "per_style", "success"},
                          "episodes": [{"file", "goal", "style", "layout", "seed", "steps",
                          "success"}, ...]}
    episodes/ep_00000.npz  per decision step t (rate policy_rate) of one episode:
        t (T,) [s]          sim time
        x (T, 2) [m]        TCP plane position      z (T,) [m]  TCP height
        x_dot (T, 2) [m/s]  TCP plane velocity      gripper (T,) 0 open / 1 grasp commanded
        items (T, 3, 2) [m] item plane positions (A, B, C)
        v (T, 2) [m/s]      the demonstrator's command velocity
        a (T, 2) [m]        the action a_t = x_t + τ·v_t (next end-effector position)
        goal ()             goal index (0, 1, 2)

3-D mode (``dims=3``; ``iagf-sa collect --dims 3``): the demonstrator steers the TCP in space
through :meth:`iagf.sim.arm.SimArm.tick` of a 3-D arm toward the item's 3-D goal point (its
pre-grasp point, :meth:`iagf.sim.arm.SimArm.goal_points`) and presses grasp there. The Bézier
path is 3-D: its bow is horizontal (perpendicular to the way and to the vertical) and its
control point stands at least :data:`APPROACH_LIFT` above the goal point, so the path ends with
a descent onto the goal from above; the start offset adds a height offset of up to
:data:`START_DZ`; the motor noise has three components. The manifest records ``"dims": 3``
and the arrays are 3-D: x, x_dot, v, a (T, 3), items (T, 3, 3) goal points, z (T,) = x[:, 2].
Default 3-D layouts: :data:`LAYOUTS_3D`.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Iterator

import numpy as np
from numpy.typing import NDArray

from iagf.config import IAGFConfig
from iagf.errors import IAGFError

FORMAT_VERSION = 1
GOALS: tuple[str, ...] = ("A", "B", "C")
GRASP_RADIUS = 0.008  # [m] the demonstrator presses grasp this close to the item centre (3-D: to its goal point)
GRASP_SPEED = 0.03  # [m/s] ... and this slow
START_RADIUS = 0.12  # [m] radius of the start-offset disc
NOISE_TAU = 0.3  # [s] OU noise time constant
APPROACH_TIMEOUT = 4.0  # [s] beyond the nominal duration T
GRASP_TIMEOUT = 3.0  # [s] for the grasp primitive to finish

APPROACH_LIFT = 0.05
"""[m] 3-D demonstrations: the Bézier control point's height is at least the goal point's plus
this, so the path's last part descends onto the pre-grasp point from above (the hand clears the
item's top and a shelf's edge, as an operator reaching for a raised item lifts over its edge);
where the midpoint of start and goal is higher still, the control point keeps the midpoint's height."""

START_DZ = 0.05
"""[m] 3-D demonstrations: half-range of the uniform height offset of the start (with the
horizontal disc of ``START_RADIUS``), clipped to the layout's z_range less 2 cm."""

LAYOUTS_3D: tuple[str, ...] = ("shelf", "default", "mirrored")
"""Layouts of ``iagf-sa collect --dims 3``: the shelf layout (a raised goal next to a desk goal
on nearly the same horizontal heading: the inference must use height) and the two planar layouts
in 3-D (goals on the desk at different heights of their items)."""


@dataclass(frozen=True)
class OperatorStyle:
    """One demonstrator style (see module docstring); speeds [m/s], rates [1/s], times [s]."""

    name: str
    peak_speed: float
    curvature: float
    hesitation: float
    pause_s: float
    noise: float
    gain: float = 3.0

    def __post_init__(self) -> None:
        if not 0 < self.peak_speed <= 0.25:
            raise IAGFError(f"OperatorStyle.peak_speed must lie in (0, 0.25] m/s, got {self.peak_speed}")
        for name in ("curvature", "hesitation", "pause_s", "noise", "gain"):
            if getattr(self, name) < 0:
                raise IAGFError(f"OperatorStyle.{name} must be >= 0, got {getattr(self, name)}")


#: The five demonstrator styles: speed, path curvature, hesitation and noise each vary.
STYLES: tuple[OperatorStyle, ...] = (
    OperatorStyle("steady", peak_speed=0.15, curvature=0.0, hesitation=0.0, pause_s=0.0, noise=0.004),
    OperatorStyle("brisk", peak_speed=0.23, curvature=0.05, hesitation=0.0, pause_s=0.0, noise=0.01),
    OperatorStyle("curved", peak_speed=0.17, curvature=0.25, hesitation=0.0, pause_s=0.0, noise=0.006),
    OperatorStyle("hesitant", peak_speed=0.12, curvature=0.1, hesitation=0.6, pause_s=0.35, noise=0.008),
    OperatorStyle("noisy", peak_speed=0.17, curvature=0.08, hesitation=0.15, pause_s=0.2, noise=0.03),
)


def style_by_name(name: str) -> OperatorStyle:
    for s in STYLES:
        if s.name == name:
            return s
    raise IAGFError(f"unknown operator style {name!r}; valid: {[s.name for s in STYLES]}")


class Demonstrator:
    """A scripted operator driving toward one goal in one style (see module docstring)."""

    def __init__(self, style: OperatorStyle, x0: NDArray, goal_xy: NDArray, rng: np.random.Generator,
                 *, max_speed: float) -> None:
        self.style = style
        self.max_speed = max_speed
        self.rng = rng
        self.dims = int(np.asarray(x0).shape[0])  # 2: plane positions; 3: 3-D positions (goal points)
        self.retarget(x0, goal_xy)
        self.noise = np.zeros(self.dims)
        self.paused_until = -1.0

    def retarget(self, x0: NDArray, goal_xy: NDArray) -> None:
        """Plan a new path from x0 to goal_xy (also used for a change of goal)."""
        st = self.style
        self.x0 = np.asarray(x0, dtype=float).copy()
        self.goal = np.asarray(goal_xy, dtype=float).copy()
        d = self.goal - self.x0
        D = float(np.linalg.norm(d))
        if self.dims == 2:
            n = np.array([-d[1], d[0]]) / max(D, 1e-9)
        else:  # the bow lies horizontal: perpendicular to the way and to the vertical
            h = np.array([-d[1], d[0], 0.0])
            nh = float(np.linalg.norm(h))
            n = h / nh if nh > 1e-9 else np.array([0.0, 1.0, 0.0])
        bow = st.curvature * D * self.rng.uniform(0.5, 1.0) * self.rng.choice([-1.0, 1.0])
        self.c = 0.5 * (self.x0 + self.goal) + bow * n
        if self.dims == 3:
            self.c[2] = max(self.c[2], self.goal[2] + APPROACH_LIFT)
        s = np.linspace(0, 1, 65)
        pts = self._bezier(s)
        L = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
        peak = st.peak_speed * self.rng.uniform(0.85, 1.15)
        self.T = max(1.875 * L / peak, 0.3)
        self.clock = 0.0

    def _bezier(self, s):
        s = np.asarray(s)[..., None]
        return (1 - s) ** 2 * self.x0 + 2 * s * (1 - s) * self.c + s**2 * self.goal

    def _bezier_d(self, s):
        return 2 * (1 - s) * (self.c - self.x0) + 2 * s * (self.goal - self.c)

    def command(self, t: float, x: NDArray, dt: float) -> NDArray[np.float64]:
        """Command velocity v (D,) [m/s] at sim time t with the TCP at x (D,); advances by dt [s]."""
        st = self.style
        moving = t >= self.paused_until
        if moving and st.hesitation > 0 and self.rng.random() < st.hesitation * dt and self.clock < self.T:
            self.paused_until = t + st.pause_s * self.rng.uniform(0.5, 1.5)
            moving = False
        phi = min(self.clock / self.T, 1.0)
        s = 10 * phi**3 - 15 * phi**4 + 6 * phi**5
        s_dot = (30 * phi**2 - 60 * phi**3 + 30 * phi**4) / self.T if phi < 1.0 else 0.0
        ref = self._bezier(s)
        v = (self._bezier_d(s) * s_dot if moving else np.zeros(self.dims)) + st.gain * (ref - x) * (1.0 if moving else 0.3)
        a = dt / NOISE_TAU
        self.noise = (1 - a) * self.noise + st.noise * np.sqrt(2 * a) * self.rng.standard_normal(self.dims)
        v = v + self.noise
        if moving:
            self.clock += dt
        speed = float(np.linalg.norm(v))
        if speed > self.max_speed:
            v = v * (self.max_speed / speed)
        return v


def gripper_state(arm) -> float:
    """0 while no grasp was commanded, 1 once the grasp primitive runs or finished."""
    from iagf.sim.grasp import GraspPhase

    return 0.0 if arm.grasp_status.phase is GraspPhase.IDLE else 1.0


def item_plane_positions(arm) -> NDArray[np.float64]:
    """(3, 2) [m] plane positions of items A, B, C."""
    pos = arm.item_positions()
    return np.array([pos[g][:2] for g in GOALS])


def item_goal_points(arm) -> NDArray[np.float64]:
    """(3, 3) [m] 3-D goal (pre-grasp) points of items A, B, C where they stand now."""
    pts = arm.goal_points()
    return np.array([pts[g] for g in GOALS], dtype=np.float64)


def _arm_dims(arm) -> int:
    return int(getattr(arm, "dims", 2))


def arm_position(arm) -> NDArray[np.float64]:
    """The TCP position the demonstrator steers: plane (2,) or 3-D (3,) [m] by the arm's dims."""
    return arm.x if _arm_dims(arm) == 2 else np.array(arm.position, dtype=np.float64)


def arm_velocity(arm) -> NDArray[np.float64]:
    """The TCP velocity (2,) or (3,) [m/s] by the arm's dims."""
    return arm.x_dot if _arm_dims(arm) == 2 else np.array(arm.velocity, dtype=np.float64)


def goal_positions(arm) -> NDArray[np.float64]:
    """The goals the demonstrator and the policies aim at: plane positions (3, 2) or 3-D goal
    points (3, 3) [m] by the arm's dims."""
    return item_plane_positions(arm) if _arm_dims(arm) == 2 else item_goal_points(arm)


def drive(arm, v: NDArray, ticks: int, tau: float, *, hold_z: float | None = None) -> None:
    """Hold the command a = x + τ·v, ẋ_d = v for ``ticks`` 1 ms ticks (one decision period).

    A 3-D arm gets the command on all three axes; ``hold_z`` [m] (3-D only) replaces the
    commanded height (while the grasp primitive moves the TCP in z, the command keeps the height
    where the grasp began)."""
    x_d = arm_position(arm) + tau * v
    if hold_z is not None and _arm_dims(arm) == 3:
        x_d[2] = float(hold_z)
    for _ in range(ticks):
        arm.tick(x_d, v)


def move_to(arm, target: NDArray, *, config: IAGFConfig, timeout_s: float = 2.0) -> None:
    """Drive the TCP to ``target`` (plane or 3-D by the arm's dims, [m]) with a capped P-law,
    not recorded."""
    ticks = int(round(1.0 / (config.policy_rate * 1e-3)))
    for _ in range(int(timeout_s * config.policy_rate)):
        err = target - arm_position(arm)
        if np.linalg.norm(err) < 0.004 and np.linalg.norm(arm_velocity(arm)) < 0.02:
            return
        v = 3.0 * err
        n = float(np.linalg.norm(v))
        if n > config.max_speed:
            v *= config.max_speed / n
        drive(arm, v, ticks, config.horizon)


@dataclass(frozen=True)
class EpisodeSpec:
    """One demonstration: goal index, style, layout name, seed (jitter, start offset, noise),
    dims (2: planar, 3: the 3-D mode)."""

    goal: int
    style: str
    layout: str
    seed: int
    dims: int = 2


def _check_dims(dims) -> int:
    if isinstance(dims, bool) or dims not in (2, 3):
        raise IAGFError(f"dims must be 2 (planar) or 3 (3-D mode), got {dims!r}")
    return int(dims)


def episode_specs(reps: int, *, seed: int = 0, layouts: tuple[str, ...] | None = None,
                  styles: tuple[str, ...] | None = None, dims: int = 2) -> list[EpisodeSpec]:
    """``reps`` episodes per (goal, style, layout); seeds derived from ``seed``. Layouts default
    to ("default", "mirrored") in the plane and :data:`LAYOUTS_3D` in 3-D; each must support
    ``dims``."""
    if reps < 1:
        raise IAGFError(f"reps must be >= 1, got {reps}")
    dims = _check_dims(dims)
    if layouts is None:
        layouts = ("default", "mirrored") if dims == 2 else LAYOUTS_3D
    from iagf.sim.scene import get_layout

    for name in layouts:
        supported = tuple(getattr(get_layout(name), "dims", (2,)))
        if dims not in supported:
            raise IAGFError(f"layout {name!r} supports dims {supported}, not {dims}")
    chosen = STYLES if styles is None else tuple(style_by_name(n) for n in styles)
    specs = []
    k = 0
    for r in range(reps):
        for layout in layouts:
            for st in chosen:
                for g in range(len(GOALS)):
                    specs.append(EpisodeSpec(goal=g, style=st.name, layout=layout, seed=seed * 100_000 + k,
                                             dims=dims))
                    k += 1
    return specs


def run_episode(spec: EpisodeSpec, *, config: IAGFConfig = IAGFConfig(), arm=None,
                switch_to: int | None = None, switch_fraction: float = 0.4,
                observer=None) -> dict[str, Any]:
    """Collect one demonstration in the simulator; returns the episode arrays (module doc).

    ``switch_to``: change the goal to this index once ``switch_fraction`` of the start→goal
    distance is covered (validation runs of goal switching; extra key ``t_switch`` [s]).
    ``observer(arrays_so_far_step)``: optional callable called each decision step with
    (x, z, gripper, items, v) — the validation feeds the decision loop this way. With
    ``spec.dims`` = 3 x, items and v are 3-D (module docstring); a passed ``arm`` must have the
    spec's dims.
    """
    from iagf.sim.arm import SimArm
    from iagf.sim.scene import get_layout

    style = style_by_name(spec.style)
    layout = get_layout(spec.layout)
    dims = _check_dims(spec.dims)
    rng = np.random.default_rng(spec.seed)
    if arm is None:
        arm = (SimArm(layout, config=config, seed=spec.seed) if dims == 2
               else SimArm(layout, config=config, seed=spec.seed, dims=3))
    else:
        if _arm_dims(arm) != dims:
            raise IAGFError(f"run_episode: the arm has dims {_arm_dims(arm)}, the episode {dims}")
        arm.reset(spec.seed)
    if rng.random() > 1 / 3:
        r = START_RADIUS * np.sqrt(rng.random())
        ang = rng.uniform(0, 2 * np.pi)
        if dims == 2:
            move_to(arm, arm.x + r * np.array([np.cos(ang), np.sin(ang)]), config=config)
        else:
            z_lo, z_hi = layout.z_range
            p = arm_position(arm)
            z = float(np.clip(p[2] + rng.uniform(-START_DZ, START_DZ), z_lo + 0.02, z_hi - 0.02))
            move_to(arm, np.array([p[0] + r * np.cos(ang), p[1] + r * np.sin(ang), z]), config=config)
    ticks = int(round(1.0 / (config.policy_rate * 1e-3)))
    dt = ticks * 1e-3
    goal = spec.goal
    items = goal_positions(arm)
    x_start = arm_position(arm).copy()
    d_total = float(np.linalg.norm(items[goal] - x_start))
    demo = Demonstrator(style, x_start, items[goal], rng, max_speed=config.max_speed)
    rec: dict[str, list] = {k: [] for k in ("t", "x", "z", "x_dot", "gripper", "items", "v")}
    t_switch = None
    grasp_started_at = None
    t0 = arm.time
    while True:
        x = arm_position(arm)
        items = goal_positions(arm)
        grip = gripper_state(arm)
        if switch_to is not None and t_switch is None:
            if np.linalg.norm(x - x_start) >= switch_fraction * d_total:
                goal = switch_to
                t_switch = arm.time - t0
                demo.retarget(x, items[goal])
        if grasp_started_at is None:
            v = demo.command(arm.time - t0, x, dt)
            near = np.linalg.norm(items[goal] - x) < GRASP_RADIUS and np.linalg.norm(arm_velocity(arm)) < GRASP_SPEED
            if near and demo.clock >= demo.T:
                arm.start_grasp()
                grasp_started_at = arm.time
                grasp_z = float(x[-1]) if dims == 3 else None
                v = np.zeros(dims)
                grip = 1.0
        else:
            v = np.zeros(dims)
        z_now = arm.z if dims == 2 else float(x[2])
        for k, val in (("t", arm.time - t0), ("x", x), ("z", z_now), ("x_dot", arm_velocity(arm)), ("gripper", grip),
                       ("items", items), ("v", v)):
            rec[k].append(val)
        if observer is not None:
            observer(x, rec["z"][-1], grip, items, v)
        if grasp_started_at is not None and (arm.grasp_status.phase.finished or arm.time - grasp_started_at > GRASP_TIMEOUT):
            break
        if grasp_started_at is None and arm.time - t0 > demo.T + APPROACH_TIMEOUT + (t_switch or 0.0):
            break
        if grasp_started_at is None or dims == 2:
            drive(arm, v, ticks, config.horizon)
        else:
            drive(arm, v, ticks, config.horizon, hold_z=grasp_z)
    out = {k: np.asarray(val, dtype=np.float64) for k, val in rec.items()}
    out["a"] = out["x"] + config.horizon * out["v"]
    out["goal"] = np.asarray(goal)
    out["success"] = bool(arm.grasp_status.succeeded(GOALS[goal]))
    if t_switch is not None:
        out["t_switch"] = t_switch
    return out


EPISODE_KEYS = ("t", "x", "z", "x_dot", "gripper", "items", "v", "a", "goal")


def collect(out_dir: Path, *, reps: int, seed: int = 0, config: IAGFConfig = IAGFConfig(),
            layouts: tuple[str, ...] | None = None, styles: tuple[str, ...] | None = None,
            progress: bool = True, dims: int = 2) -> dict[str, Any]:
    """Collect ``reps`` demonstrations per (goal, style, layout) into ``out_dir`` (module doc).

    Writes ``episodes/*.npz`` and ``manifest.json``; returns the manifest. ``dims`` 3: the 3-D
    demonstrations (layouts default to :data:`LAYOUTS_3D`).
    """
    from tqdm import tqdm

    from iagf.sim.arm import SimArm
    from iagf.sim.scene import get_layout

    out_dir = Path(out_dir)
    (out_dir / "episodes").mkdir(parents=True, exist_ok=True)
    dims = _check_dims(dims)
    specs = episode_specs(reps, seed=seed, layouts=layouts, styles=styles, dims=dims)
    arms: dict[str, Any] = {}
    entries = []
    for i, spec in enumerate(tqdm(specs, desc="collect demos", unit="ep", disable=not progress)):
        if spec.layout not in arms:
            kw = {} if dims == 2 else {"dims": 3}
            arms[spec.layout] = SimArm(get_layout(spec.layout), config=config, seed=spec.seed, **kw)
        ep = run_episode(spec, config=config, arm=arms[spec.layout])
        name = f"episodes/ep_{i:05d}.npz"
        np.savez_compressed(out_dir / name, **{k: ep[k] for k in EPISODE_KEYS})
        entries.append({"file": name, "goal": GOALS[spec.goal], "style": spec.style, "layout": spec.layout,
                        "seed": spec.seed, "steps": int(ep["t"].shape[0]), "success": ep["success"]})
    manifest = {
        "format_version": FORMAT_VERSION,
        "kind": "iagf-demos",
        "config": {"horizon": config.horizon, "policy_rate": config.policy_rate,
                   "max_speed": config.max_speed, "window": config.window},
        "goals": list(GOALS),
        "dims": dims,
        "layouts": sorted({s.layout for s in specs}),
        "styles": {s.name: asdict(s) for s in STYLES if styles is None or s.name in styles},
        "seed": seed,
        "reps": reps,
        "counts": {
            "total": len(entries),
            "per_goal": {g: sum(e["goal"] == g for e in entries) for g in GOALS},
            "per_style": {s.name: sum(e["style"] == s.name for e in entries) for s in STYLES},
            "success": sum(e["success"] for e in entries),
        },
        "episodes": entries,
    }
    (out_dir / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
    return manifest


def manifest_dims(manifest: dict[str, Any]) -> int:
    """The manifest's dims (2 for manifests written before the 3-D mode)."""
    return int(manifest.get("dims", 2))


def read_manifest(directory: Path) -> dict[str, Any]:
    """The checked manifest of a demonstration folder (:class:`IAGFError` if wrong)."""
    path = Path(directory) / "manifest.json"
    if not path.is_file():
        raise IAGFError(f"no demonstrations at {directory} (manifest.json missing); run `iagf-sa collect`")
    manifest = json.loads(path.read_text())
    if manifest.get("format_version") != FORMAT_VERSION or manifest.get("kind") != "iagf-demos":
        raise IAGFError(f"{path}: not an iagf-demos manifest of format {FORMAT_VERSION}; run `iagf-sa collect`")
    return manifest


def iter_episodes(directory: Path) -> Iterator[tuple[dict[str, Any], dict[str, NDArray]]]:
    """(manifest entry, arrays) for every episode of a demonstration folder."""
    directory = Path(directory)
    for entry in read_manifest(directory)["episodes"]:
        with np.load(directory / entry["file"]) as z:
            missing = [k for k in EPISODE_KEYS if k not in z]
            if missing:
                raise IAGFError(f"{entry['file']}: missing arrays {missing}")
            yield entry, {k: z[k] for k in EPISODE_KEYS}
