"""Calibration of the goal inference's time scale: the fit of η and ε, and the confidence targets.

Run: ``python -m benchmarks.calibration [--fit] [--trials N] [--json FILE]``.

Data: NA trials of every task (S1–S3) on both devices, driven by simulated participants drawn
with :meth:`iagf.operators.OperatorParams.sample` from seeds disjoint from the evaluation's
(``CALIBRATION_SEED``). In NA the posterior does not act on the arm, so each trial's per-step
similarities (sim_enc, sim_dir) can be replayed offline under any (η, ε): the fit is exact.

``--fit`` grid-searches the Boltzmann rationality η and the switch probability ε of
:func:`iagf.inference.update_posterior` for the largest mean log-probability of the goal the
operator is pursuing at each decision step (a proper scoring rule: it rewards calibrated
probabilities, not any method's performance). γ stays at its config value.

Then, with the configured (η, ε), it prints the inference's targets, measured on IAGF-SA trials
(where the field is on, so the damping field's share is what a participant would feel):

* goal accuracy at 50 % of the path (S1: g* = the goal when the end-effector has covered half
  of the start → goal distance), target ≥ 90 %;
* a heading that bisects two items: the share of decision steps with C < C_th over 1 s;
* after each switch (S2, S3): from the operator's turn (prompt + its switch reaction), the delay
  until C < C_th (target ≤ 0.2 s) and until the new goal is g* with C ≥ C_th (target 0.3–1.0 s),
  and the share of the hand-over (turn → new goal confident) with the damping field on.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass, replace

import numpy as np

from iagf.command import HumanCommand
from iagf.config import IAGFConfig
from iagf.devices import Device
from iagf.field import FieldMode
from iagf.operators import OperatorParams
from iagf.scenarios import GOALS, TASKS, Scenario
from iagf.simulate import run_trial
from iagf.trial import Trial, TrialSpec

CALIBRATION_SEED = 7_000
"""Seeds of the calibration participants and desks (the evaluation uses 0…N with its own salt)."""


@dataclass
class Steps:
    """One trial's decision steps: similarities (N, G), updated (N,), true goal index (N,), t (N,)."""

    sim_enc: np.ndarray
    sim_dir: np.ndarray
    updated: np.ndarray
    truth: np.ndarray
    t: np.ndarray


def _participant(k: int, scenario: Scenario) -> OperatorParams:
    rng = np.random.default_rng([CALIBRATION_SEED, k])
    p = OperatorParams.sample(rng, hesitant=True)
    return p if scenario is Scenario.S3 else replace(p, hesitation=0.0)


def record(method: str, task, device: Device, k: int, cfg: IAGFConfig) -> tuple[Trial, Steps, OperatorParams]:
    """Run one trial; the decision outputs of every step and the operator's current goal."""
    params = _participant(k, task.scenario)
    spec = TrialSpec(method=method, task=task, device=device, seed=CALIBRATION_SEED + k, config=cfg,
                     timeout_s=40.0)
    rows: list = []
    last = [None]

    def on_tick(trial: Trial) -> None:
        out = trial.decision_output
        if out is not None and out is not last[0]:
            last[0] = out
            t = trial.t - trial.dt
            turned = sum(1 for tp in trial.prompts if t >= tp + params.switch_reaction)
            goal = task.goals[min(turned, len(task.goals) - 1)]
            rows.append((out.sim_enc, out.sim_dir, out.updated, GOALS.index(goal), t))

    run = run_trial(spec, params=params, operator_seed=CALIBRATION_SEED + k, on_tick=on_tick)
    steps = Steps(np.array([r[0] for r in rows]), np.array([r[1] for r in rows]),
                  np.array([r[2] for r in rows]), np.array([r[3] for r in rows]), np.array([r[4] for r in rows]))
    return run.trial, steps, params


def replay(steps: Steps, *, eta: float, eps: float, gamma: float) -> np.ndarray:
    """Posteriors (N, G) of the recursion under (η, ε, γ), as :func:`update_posterior` computes."""
    G = steps.sim_enc.shape[1]
    p = np.full(G, 1.0 / G)
    out = np.empty((len(steps.t), G))
    for i in range(len(steps.t)):
        if steps.updated[i]:
            q = (1.0 - eps) * p + eps / G
            ll = eta * (gamma * steps.sim_enc[i] + (1.0 - gamma) * steps.sim_dir[i])
            lp = np.log(q) + ll
            lp -= lp.max()
            p = np.exp(lp)
            p /= p.sum()
        out[i] = p
    return out


def log_score(data: list[Steps], eta: float, eps: float, gamma: float) -> float:
    """Mean log P(true goal) over every updated decision step of ``data``."""
    total, n = 0.0, 0
    for s in data:
        P = replay(s, eta=eta, eps=eps, gamma=gamma)
        m = s.updated
        total += float(np.log(np.maximum(P[m, s.truth[m]], 1e-300)).sum())
        n += int(m.sum())
    return total / max(n, 1)


@dataclass
class Episode:
    """One NA calibration trial: its steps, the operator's turns [s] with the new goal's index, and
    (S1) the step at which half the start → goal distance was covered."""

    steps: Steps
    turns: list[tuple[float, int]]
    half: int | None


def collect(cfg: IAGFConfig, participants: int) -> list[Episode]:
    """NA trials of every task on both devices for ``participants`` simulated participants."""
    eps = []
    for k in range(participants):
        for device in Device:
            for sc in Scenario:
                for task in TASKS[sc]:
                    trial, steps, params = record("NA", task, device, k, cfg)
                    turns = [(tp + params.switch_reaction, GOALS.index(task.goals[j + 1]))
                             for j, tp in enumerate(trial.prompts)]
                    half = None
                    if sc is Scenario.S1:
                        start = trial.samples[0].x
                        total = float(np.hypot(*(trial.start_goal_positions[task.goals[0]] - start)))
                        idx = [i for i, s in enumerate(trial.samples) if np.hypot(*(s.x - start)) >= 0.5 * total]
                        half = idx[0] if idx else None
                    eps.append(Episode(steps, turns, half))
    return eps


def timing(data: list[Episode], eta: float, eps: float, gamma: float, C_th: float) -> dict:
    """Replayed under (η, ε): accuracy at half path, and per turn the delay until C < C_th and until
    the new goal is g* with C ≥ C_th [s]."""
    hits = n = 0
    drops, rises = [], []
    for e in data:
        P = replay(e.steps, eta=eta, eps=eps, gamma=gamma)
        srt = np.sort(P, axis=1)
        C = srt[:, -1] - srt[:, -2]
        g = np.argmax(P, axis=1)
        t = e.steps.t
        if e.half is not None and e.half < len(g):
            n += 1
            hits += int(g[e.half] == e.steps.truth[0])
        for turn, new in e.turns:
            drops.append(_first(t, C < C_th, turn))
            rises.append(_first(t, (g == new) & (C >= C_th), turn))
    return {"accuracy": hits / max(n, 1), "drop_median_s": float(np.nanmedian(drops)),
            "rise_median_s": float(np.nanmedian(rises))}


def feasible(tm: dict) -> bool:
    """The hand-over window and the accuracy floor (medians over the turns): C < C_th within
    0.2 s of the turn, the new goal confident 0.3–1.0 s after it, C < C_th for at least half of
    that hand-over, and g* right at half the path in ≥ 90 % of S1 trials."""
    drop, rise = tm["drop_median_s"], tm["rise_median_s"]
    return tm["accuracy"] >= 0.9 and drop <= 0.2 and 0.3 <= rise <= 1.0 and drop <= 0.5 * rise


ETAS = (0.2, 0.25, 0.35, 0.5, 0.7, 1.0, 1.4)
EPSS = (0.02, 0.04, 0.08, 0.12, 0.16, 0.2, 0.25)


def fit(cfg: IAGFConfig, participants: int) -> dict:
    """Grid of (η, ε): log score and timing; the best log score among the feasible pairs."""
    data = collect(cfg, participants)
    rows = {}
    for e in ETAS:
        for s in EPSS:
            tm = timing(data, e, s, cfg.gamma, cfg.C_th)
            rows[(e, s)] = {"log_score": log_score([d.steps for d in data], e, s, cfg.gamma), **tm,
                            "feasible": feasible(tm)}
    ok = [k for k, r in rows.items() if r["feasible"]]
    best_any = max(rows, key=lambda k: rows[k]["log_score"])
    best = max(ok, key=lambda k: rows[k]["log_score"]) if ok else None
    nsteps = sum(len(d.steps.t) for d in data)
    print(f"fit over {len(data)} NA trials ({nsteps} decision steps, {sum(len(d.turns) for d in data)} turns)")
    print("  eta    eps    log P(goal)  acc@50%  drop med  rise med  feasible")
    for (e, s), r in rows.items():
        mark = " <- chosen" if (e, s) == best else (" <- best unconstrained" if (e, s) == best_any else "")
        print(f"  {e:<5g}  {s:<5g}  {r['log_score']:9.4f}   {r['accuracy']:5.0%}   {r['drop_median_s']:6.2f} s  "
              f"{r['rise_median_s']:6.2f} s  {'yes' if r['feasible'] else 'no '}{mark}")
    print(f"chosen: {best}; best unconstrained: {best_any}")
    return {"chosen": best, "best_unconstrained": best_any,
            "grid": {f"{e},{s}": r for (e, s), r in rows.items()}}


def _first(t: np.ndarray, mask: np.ndarray, after: float) -> float:
    idx = np.nonzero(mask & (t >= after))[0]
    return float(t[idx[0]] - after) if idx.size else math.nan


def targets(cfg: IAGFConfig, trials: int, method: str = "IAGF-SA") -> dict:
    acc_hits = acc_n = 0
    drops, rises, shares = [], [], []
    for k in range(trials):
        for device in Device:
            for sc in Scenario:
                task = TASKS[sc][k % len(TASKS[sc])]
                trial, steps, params = record(method, task, device, k, cfg)
                samples = trial.samples
                C = np.array([s.C for s in samples])
                g = np.array([s.g_star for s in samples])
                mode = [s.field_mode for s in samples]
                t = np.array([s.t for s in samples])
                if sc is Scenario.S1:
                    start = samples[0].x
                    goal = trial.start_goal_positions[task.goals[0]]
                    total = float(np.hypot(*(goal - start)))
                    half = [i for i, s in enumerate(samples) if np.hypot(*(s.x - start)) >= 0.5 * total]
                    if half:
                        acc_n += 1
                        acc_hits += int(g[half[0]] == GOALS.index(task.goals[0]))
                    continue
                for j, tp in enumerate(trial.prompts):
                    turn = tp + params.switch_reaction
                    new = GOALS.index(task.goals[j + 1])
                    drop = _first(t, C < cfg.C_th, turn)
                    rise = _first(t, (g == new) & (C >= cfg.C_th), turn)
                    drops.append(drop)
                    rises.append(rise)
                    if math.isfinite(rise) and rise > 0:
                        w = (t >= turn) & (t < turn + rise)
                        shares.append(float(np.mean([mode[i] == FieldMode.PASSIVE.value for i in np.nonzero(w)[0]])))
    bis = bisector_share(cfg)
    res = {
        "accuracy_at_half_path": acc_hits / max(acc_n, 1),
        "bisector_share_below_C_th": bis,
        "drop_median_s": float(np.nanmedian(drops)) if drops else math.nan,
        "drop_within_0.2s": float(np.mean(np.array(drops) <= 0.2)) if drops else math.nan,
        "rise_median_s": float(np.nanmedian(rises)) if rises else math.nan,
        "rise_in_0.3_1.0s": float(np.mean((np.array(rises) >= 0.3) & (np.array(rises) <= 1.0))) if rises else math.nan,
        "handover_damping_share_median": float(np.median(shares)) if shares else math.nan,
        "switches": len(drops),
    }
    print(f"[{method}, eta={cfg.eta}, eps={cfg.switch_prob}] accuracy at 50% path "
          f"{res['accuracy_at_half_path']:.0%} ({acc_n} S1 trials); bisector C<C_th "
          f"{min(bis.values()):.0%}-{max(bis.values()):.0%} of steps; after a turn ({len(drops)} switches): "
          f"C<C_th in median {res['drop_median_s']:.2f} s ({res['drop_within_0.2s']:.0%} within 0.2 s), "
          f"new goal confident in median {res['rise_median_s']:.2f} s ({res['rise_in_0.3_1.0s']:.0%} in 0.3-1.0 s), "
          f"damping field on {res['handover_damping_share_median']:.0%} of the hand-over (median)")
    return res


def bisector_share(cfg: IAGFConfig) -> dict:
    """Share of decision steps with C < C_th while the stick points between two items for 1 s."""
    out = {}
    base = Trial(TrialSpec(method="NA", task="A", config=cfg))
    items = base.goal_positions
    x0 = base.arm.x
    for a, b in (("A", "B"), ("B", "C"), ("A", "C")):
        ua = (items[a] - x0) / np.hypot(*(items[a] - x0))
        ub = (items[b] - x0) / np.hypot(*(items[b] - x0))
        d = (ua + ub) / np.hypot(*(ua + ub))
        trial = Trial(TrialSpec(method="NA", task="A", config=cfg))  # the arm follows the heading
        cmd = HumanCommand(v=0.1 * d, grasp=False)
        trial.step(cmd, 1.0)
        C = np.array([s.C for s in trial.samples if s.t > 0])
        out[f"{a}|{b}"] = float(np.mean(C < cfg.C_th))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fit", action="store_true", help="grid-search eta and eps on NA trials first")
    ap.add_argument("--trials", type=int, default=8, help="participants per device (fit and targets)")
    ap.add_argument("--eta", type=float, default=None, help="evaluate the targets at this eta")
    ap.add_argument("--eps", type=float, default=None, help="evaluate the targets at this eps")
    ap.add_argument("--json", type=str, default=None)
    a = ap.parse_args()
    if a.trials < 1:
        ap.error("--trials must be >= 1")
    cfg = IAGFConfig()
    if a.eta is not None:
        cfg = replace(cfg, eta=a.eta)
    if a.eps is not None:
        cfg = replace(cfg, switch_prob=a.eps)
    res: dict = {}
    if a.fit:
        res["fit"] = fit(cfg, a.trials)
    res["targets"] = targets(cfg, a.trials)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=1)


if __name__ == "__main__":
    main()
