"""Validation of the decision step on simulated runs that training never saw.

Each run is a demonstrator (:mod:`iagf.demos`) driving the real simulator toward a goal, with a
fresh seed, while a :class:`iagf.decision.DecisionLoop` observes every decision step (the human
is in full control, so inference is judged on its own). Figures:

- ``accuracy_at_half``: over single-goal runs, the fraction whose g* is the true goal at the
  first step where half the start→goal distance is covered (progress 1 − d/d0 ≥ 0.5);
- ``switch_latency``: over goal-switch runs (the goal changes at 40% of the way), the time [s]
  from the switch until g* equals the new goal and stays so for 0.5 s (∞ if never);
- ``direction_cosine``: over every step of every run and every goal g with the goal more than
  2 cm away, cos(a_g − x, p_g − x), the agreement of π_g with the true direction to its goal.

``dims=3`` runs the same in the 3-D mode: 3-D demonstrations (:mod:`iagf.demos`), x and p_g the
TCP position and the goal points; progress and cosines are 3-D.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from numpy.typing import NDArray

from iagf.config import IAGFConfig
from iagf.demos import EpisodeSpec, run_episode
from iagf.policies.encoder import cosine
from iagf.policies.observation import PolicyObservation

#: The paper's S2 goal switches (A→C, C→A, B→A, B→C) as index pairs.
S2_SWITCHES: tuple[tuple[int, int], ...] = ((0, 2), (2, 0), (1, 0), (1, 2))


@dataclass(frozen=True)
class RunTrace:
    """One observed run: per decision step the time t [s], g*, progress 1 − d/d0 toward the
    (first) goal, the per-goal cosines and the posterior P_t (T, G); layout: its name."""

    goal: int
    final_goal: int
    t: NDArray[np.float64]
    g_star: NDArray[np.int64]
    progress: NDArray[np.float64]
    cosines: NDArray[np.float64]
    t_switch: float | None
    layout: str = ""
    posterior: NDArray[np.float64] | None = field(default=None, repr=False)

    def at_half(self) -> int | None:
        """Index of the first step with progress ≥ 0.5 (None if the run never got there)."""
        return self.at_progress(0.5)

    def at_progress(self, fraction: float) -> int | None:
        """Index of the first step with progress ≥ ``fraction`` (None if never)."""
        i = int(np.argmax(self.progress >= fraction))
        return i if self.progress[i] >= fraction else None


@dataclass(frozen=True)
class ValidationFigures:
    accuracy_at_half: float
    n_single: int
    switch_latencies: tuple[float, ...]
    direction_cosine_median: float
    single: tuple[RunTrace, ...] = field(repr=False, default=())

    @property
    def switch_latency_median(self) -> float:
        return float(np.median(self.switch_latencies)) if self.switch_latencies else float("nan")


def observed_run(spec: EpisodeSpec, make_loop: Callable, *, config: IAGFConfig = IAGFConfig(),
                 switch_to: int | None = None, arm=None) -> RunTrace:
    """Run one demonstration with a decision loop observing; returns its trace."""
    loop = make_loop()
    loop.reset()
    rows: list[tuple] = []

    def observer(x, z, grip, items, v):
        out = loop.step(PolicyObservation.make(x, z, grip, items), v)
        d = items - x
        far = np.linalg.norm(d, axis=1) > 0.02
        c = cosine(out.a_g - x, d)
        rows.append((out.g_star, x.copy(), items.copy(), np.where(far & (grip == 0), c, np.nan),
                     out.posterior))

    ep = run_episode(spec, config=config, switch_to=switch_to, observer=observer, arm=arm)
    final = int(ep["goal"])
    g_star = np.array([r[0] for r in rows])
    xs = np.array([r[1] for r in rows])
    goal_xy = np.array([r[2][spec.goal] for r in rows])
    d = np.linalg.norm(goal_xy - xs, axis=1)
    progress = 1.0 - d / d[0]
    cos = np.array([r[3] for r in rows])
    return RunTrace(goal=spec.goal, final_goal=final, t=ep["t"], g_star=g_star, progress=progress,
                    cosines=cos, t_switch=ep.get("t_switch"), layout=spec.layout,
                    posterior=np.array([r[4] for r in rows]))


class PlaneProjectedLoop:
    """A planar decision loop watching a 3-D run through its projection onto the desk plane:
    it sees the x, y of the TCP, of the goal points and of the command only (height-blind).

    The reference against which the 3-D card judges whether the 3-D libraries use height. Its
    outputs are the planar loop's, with a_g given the TCP's height as third column (so the run's
    3-D bookkeeping works; its direction cosines are not meaningful).
    """

    def __init__(self, loop) -> None:
        if getattr(loop, "dims", 2) != 2:
            raise ValueError("PlaneProjectedLoop wraps a planar decision loop")
        self.loop = loop
        self.dims = 3

    def reset(self) -> None:
        self.loop.reset()

    def step(self, obs: PolicyObservation, v_h):
        from dataclasses import replace

        o = PolicyObservation.make(obs.x[:2], obs.z, obs.gripper, obs.items[:, :2])
        out = self.loop.step(o, np.asarray(v_h, dtype=np.float64)[:2])
        a_g = np.column_stack([out.a_g, np.full(out.a_g.shape[0], obs.x[2])])
        return replace(out, a_g=a_g)


HOLD_S = 0.5  # [s] g* must stay on the new goal this long to count as following it


def switch_latency(trace: RunTrace) -> float:
    """Time [s] from the switch until g* = the new goal and stays so for ``HOLD_S`` (or until
    the run ends); ∞ if never."""
    assert trace.t_switch is not None
    t, ok = trace.t, trace.g_star == trace.final_goal
    idx = np.nonzero(t >= trace.t_switch)[0]
    for i in idx:
        if not ok[i]:
            continue
        window = (t >= t[i]) & (t < t[i] + HOLD_S)
        if np.all(ok[window]):
            return float(max(t[i] - trace.t_switch, 0.0))
    return float("inf")


def validate(make_loop: Callable, *, styles: tuple[str, ...], layouts: tuple[str, ...] = ("default",),
             seed: int = 9_000_000, config: IAGFConfig = IAGFConfig(), switches=S2_SWITCHES,
             progress: bool = False, dims: int = 2, goals: tuple[int, ...] = (0, 1, 2),
             reps: int = 1) -> ValidationFigures:
    """Held-out figures over single-goal runs (every goal of ``goals`` × style × layout,
    ``reps`` each) and switch runs (once per switch × style × layout); ``dims`` 3: in 3-D."""
    from tqdm import tqdm

    jobs = []
    k = seed
    for layout in layouts:
        for style in styles:
            for _ in range(reps):
                for g in goals:
                    jobs.append((EpisodeSpec(goal=g, style=style, layout=layout, seed=k, dims=dims), None))
                    k += 1
            for g0, g1 in switches:
                jobs.append((EpisodeSpec(goal=g0, style=style, layout=layout, seed=k, dims=dims), g1))
                k += 1
    single, lat, cos = [], [], []
    for spec, sw in tqdm(jobs, desc="validate", unit="run", disable=not progress):
        tr = observed_run(spec, make_loop, config=config, switch_to=sw)
        cos.append(tr.cosines[np.isfinite(tr.cosines)])
        if sw is None:
            single.append(tr)
        else:
            lat.append(switch_latency(tr))
    correct = []
    for tr in single:
        i = tr.at_half()
        correct.append(bool(i is not None and tr.g_star[i] == tr.goal))
    allcos = np.concatenate(cos) if cos else np.array([np.nan])
    return ValidationFigures(
        accuracy_at_half=float(np.mean(correct)) if correct else float("nan"),
        n_single=len(single),
        switch_latencies=tuple(lat),
        direction_cosine_median=float(np.median(allcos)),
        single=tuple(single),
    )
