"""Headless evaluation: the paper's protocol with simulated participants.

Each simulated participant is one draw of :meth:`iagf.operators.OperatorParams.sample` (pace,
visual delay, switch reaction time, motor noise; hesitant in S3), seeded by the study seed and
the participant's ordinal. They run the counterbalanced schedule of :mod:`participants.schedule`
— 36 trials each by default — through the same :class:`iagf.trial.Trial` pipeline as the
browser; every trial yields the paper's four objective metrics (:mod:`iagf.metrics`). The
statistics and figures are those of the study (:func:`participants.analysis.analyze`), and
:func:`hypotheses` says for H1 and H2 whether the simulated data support each, with the numbers.

Simulated participants answer no questionnaires, so H3 (subjective experience) is not
evaluated here.

3-D mode (beyond the paper): ``EvaluationConfig(dims=3)`` runs the same protocol through the
3-D trial (``TrialSpec(dims=3)``) on a layout that supports it — "shelf" by default
(:data:`DEFAULT_LAYOUT_3D`), where one goal stands on a raised shelf — with the operators in 3-D
(:mod:`iagf.operators`) and the same four metrics (alignment in a ball around the goal point, m(q)
of the full 6-D Jacobian). Its rows carry ``dims`` and ``layout`` columns; rows of a planar
evaluation on the default desk have neither.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from iagf.policies.kind import PolicyKind
from iagf.devices import Device
from iagf.errors import IAGFError
from iagf.events import TrialOutcome
from iagf.methods import Method
from iagf.metrics import METRIC_NAMES
from iagf.operators import OperatorParams
from iagf.scenarios import Scenario
from participants.schedule import TrialPlan, make_schedule
from participants.storage import TrialStatus
from participants.study import StudyConfig

PARTICIPANT_CODE = "SIM-{:02d}"

#: The layout of a planar evaluation: the paper's desk.
DEFAULT_LAYOUT_2D = "default"
#: The layout of a 3-D evaluation unless one is named. Criterion: the layout built for 3-D, where a
#: goal on the raised shelf and one on the desk share a horizontal heading from the start, so that
#: only the vertical component of the human's command tells them apart.
DEFAULT_LAYOUT_3D = "shelf"


@dataclass(frozen=True)
class EvaluationConfig:
    """What to evaluate.

    participants: simulated participants (paper: 12). seed: study seed (schedules, layouts,
    operators). trial_timeout_s: simulated seconds before a trial times out. policy: a
    :class:`iagf.policies.kind.PolicyKind` or its name ("act" or "analytic"). tasks_per_scenario: paper 2; 1 for quick runs. scenarios: which of S1–S3 run
    (all three in the paper). dims: 2 (the paper) or 3 (the 3-D mode). layout: the desk layout,
    None for the default of ``dims`` (:data:`DEFAULT_LAYOUT_2D`, :data:`DEFAULT_LAYOUT_3D`).
    """

    participants: int = 12
    seed: int = 0
    trial_timeout_s: float = 60.0
    policy: PolicyKind = PolicyKind.ACT
    tasks_per_scenario: int = 2
    scenarios: tuple[str, ...] = ("S1", "S2", "S3")
    dims: int = 2
    layout: str | None = None

    def __post_init__(self) -> None:
        if isinstance(self.participants, bool) or not isinstance(self.participants, int) or self.participants < 1:
            raise IAGFError(f"participants must be a positive integer, got {self.participants!r}")
        if not (math.isfinite(self.trial_timeout_s) and self.trial_timeout_s > 0):
            raise IAGFError(f"trial_timeout_s must be > 0 [s], got {self.trial_timeout_s!r}")
        try:
            object.__setattr__(self, "policy", PolicyKind(self.policy))
        except (ValueError, TypeError):
            raise IAGFError(f"policy must be 'act' or 'analytic', got {self.policy!r}") from None
        if isinstance(self.dims, bool) or self.dims not in (2, 3):
            raise IAGFError(f"dims must be 2 (planar, the paper) or 3 (the 3-D mode), got {self.dims!r}")
        if self.layout is not None or self.dims == 3:
            from iagf.trial import TrialSpec

            # the layout and (in 3-D) the weights checked once, as every trial would
            TrialSpec(method=Method.NA, task="A", layout=self.layout_name, policy=self.policy, dims=self.dims)

    @property
    def layout_name(self) -> str:
        """The layout the trials run on (``layout``, else the default of ``dims``)."""
        if self.layout is not None:
            return self.layout
        return DEFAULT_LAYOUT_3D if self.dims == 3 else DEFAULT_LAYOUT_2D

    @property
    def study(self) -> StudyConfig:
        return StudyConfig(seed=self.seed, tasks_per_scenario=self.tasks_per_scenario,
                           trial_timeout_s=self.trial_timeout_s, tutorial_s=0, practice_s=0,
                           scenario_ids=tuple(self.scenarios))


def participant_params(seed: int, ordinal: int) -> OperatorParams:
    """The simulated participant ``ordinal`` of study ``seed`` (between-subject draw)."""
    rng = np.random.default_rng([seed, ordinal, 0x1A6F])
    return OperatorParams.sample(rng, hesitant=True)


@dataclass(frozen=True)
class Job:
    ordinal: int
    plan: TrialPlan
    params: OperatorParams
    timeout_s: float
    policy: PolicyKind
    dims: int = 2
    layout: str = DEFAULT_LAYOUT_2D


def jobs(cfg: EvaluationConfig) -> list[Job]:
    """Every trial of every simulated participant, in schedule order."""
    out = []
    for p in range(cfg.participants):
        params = participant_params(cfg.seed, p)
        for plan in make_schedule(cfg.study, p).trials:
            out.append(Job(p, plan, params, cfg.trial_timeout_s, cfg.policy, cfg.dims, cfg.layout_name))
    return out


def run_job(job: Job) -> dict:
    """One trial → one row of the trials table (the study's column names; plain strings).

    ``status``: "completed" for a successful trial, else "timeout" (a simulated operator that
    grasps the wrong item counts as not completing); ``outcome``: the trial's own outcome."""
    from dataclasses import replace

    from iagf.simulate import run_trial
    from iagf.trial import TrialSpec

    plan = job.plan
    task = plan.task.pipeline_task()
    params = job.params if task.scenario is Scenario.S3 else replace(job.params, hesitation=0.0)
    spec = TrialSpec(method=plan.method, task=task, device=plan.device, seed=plan.seed,
                     timeout_s=job.timeout_s, policy=job.policy, layout=job.layout, dims=job.dims)
    trial = run_trial(spec, params=params, operator_seed=plan.seed).trial
    metrics = trial.metrics()
    extra = {} if job.dims == 2 and job.layout == DEFAULT_LAYOUT_2D else {"dims": job.dims, "layout": job.layout}
    return {
        "participant_id": job.ordinal + 1,
        "idx": plan.index,
        "device": plan.device.value,
        "method": plan.method.value,
        "scenario": plan.scenario,
        "task": plan.task.id,
        "status": (TrialStatus.COMPLETED if trial.outcome == TrialOutcome.SUCCESS
                   else TrialStatus.TIMEOUT).value,
        "outcome": TrialOutcome(trial.outcome).value,
        "sim_time_s": trial.t,
        **{k: float(metrics[k]) for k in METRIC_NAMES},
        **extra,
    }


def _init_worker() -> None:
    # one BLAS thread per process: the work is many small trials, not big matrices
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)


def run_jobs(
    all_jobs: list[Job],
    *,
    workers: int = 1,
    progress: Callable[[Iterable], Iterable] | None = None,
    ray_address: str | None = None,
) -> list[dict]:
    """Run ``all_jobs`` on ``workers`` local processes (or a Ray cluster); rows in job order."""
    wrap = progress or (lambda it: it)
    if ray_address:
        import ray  # optional extra: pip install 'iagf-sa[ray]'

        ray.init(address=ray_address, ignore_reinit_error=True)
        remote = ray.remote(run_job)
        refs = [remote.remote(j) for j in all_jobs]
        rows = [ray.get(r) for r in wrap(refs)]
    elif workers <= 1:
        _init_worker()
        rows = [run_job(j) for j in wrap(all_jobs)]
    else:
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        with ctx.Pool(workers, initializer=_init_worker) as pool:
            rows = list(wrap(pool.imap(run_job, all_jobs, chunksize=1)))
    return sorted(rows, key=lambda r: (r["participant_id"], r["idx"]))


def frames(rows: list[dict]) -> dict[str, pd.DataFrame]:
    """The study's table layout (participants, trials, empty answers) for the analysis."""
    trials = pd.DataFrame(rows)
    pids = sorted(trials["participant_id"].unique())
    participants = pd.DataFrame({"id": pids, "code": [PARTICIPANT_CODE.format(p) for p in pids]})
    answers = pd.DataFrame(columns=["participant_id", "device", "method", "instrument", "item", "value"])
    return {"participants": participants, "trials": trials, "answers": answers}


# --- hypotheses ------------------------------------------------------------------------------

#: For each metric of H1/H2, whether IAGF-SA should be lower (−1) or higher (+1) than the others.
BETTER = {"completion_time": -1, "alignment_time": -1, "min_manipulability": +1, "disagreement": -1}
H1_METRICS = ("completion_time", "alignment_time", "min_manipulability")


def _cell_verdict(cell: pd.DataFrame, pairs: pd.DataFrame, metric: str) -> dict:
    """Means per method, omnibus p, and whether IAGF-SA beats NA and SA significantly."""
    means = cell.groupby("method")[metric].mean()
    ours = Method.IAGF_SA.value
    row = {f"mean_{m.value}": float(means.get(m.value, np.nan)) for m in Method}
    sign = BETTER[metric]
    beats = {}
    for other in (Method.NA.value, Method.SA.value):
        pr = pairs[((pairs["A"] == other) & (pairs["B"] == ours)) | ((pairs["A"] == ours) & (pairs["B"] == other))] \
            if len(pairs) else pairs  # no pairwise tests (e.g. one participant): p is nan
        p = float(pr["p_corr"].iloc[0]) if len(pr) else np.nan
        direction = sign * (row[f"mean_{ours}"] - row[f"mean_{other}"]) > 0
        beats[other] = bool(direction and np.isfinite(p) and p < 0.05)
        row[f"p_vs_{other}"] = p
    row["supported"] = beats[Method.NA.value] and beats[Method.SA.value]
    return row


def hypotheses(trials: pd.DataFrame, anova: pd.DataFrame, pairwise: pd.DataFrame) -> pd.DataFrame:
    """One row per (hypothesis, device, scenario, metric): means, p values, supported?

    A cell supports H1 (H2) when the omnibus rANOVA is significant (p < .05) and IAGF-SA differs
    from both NA and SA in the better direction at Bonferroni-corrected p < .05; H2 also
    reports whether SA shows no significant advantage over NA (the paper's expectation).
    """
    from participants.analysis import cell_means

    cells = cell_means(trials[trials["status"].isin([TrialStatus.COMPLETED.value, TrialStatus.TIMEOUT.value])])
    out = []
    for (device, scenario), cell in cells.groupby(["device", "scenario"]):
        for hyp, metrics in (("H1", H1_METRICS), ("H2", ("disagreement",))):
            for metric in metrics:
                a = anova[(anova["device"] == device) & (anova["scenario"] == scenario) & (anova["dv"] == metric)]
                p_omni = float(a["p"].iloc[0]) if len(a) else np.nan
                pr = pairwise[(pairwise["device"] == device) & (pairwise["scenario"] == scenario) & (pairwise["dv"] == metric)] \
                    if len(pairwise) else pairwise
                v = _cell_verdict(cell, pr, metric)
                v["supported"] = bool(v["supported"] and np.isfinite(p_omni) and p_omni < 0.05)
                row = {"hypothesis": hyp, "device": device, "scenario": scenario, "metric": metric,
                       "p_anova": p_omni, **v}
                if hyp == "H2":
                    na, sa = Method.NA.value, Method.SA.value
                    sa_na = pr[((pr["A"] == na) & (pr["B"] == sa)) | ((pr["A"] == sa) & (pr["B"] == na))] if len(pr) else pr
                    p = float(sa_na["p_corr"].iloc[0]) if len(sa_na) else np.nan
                    row["SA_better_than_NA"] = bool(np.isfinite(p) and p < 0.05 and v["mean_SA"] < v["mean_NA"])
                out.append(row)
    return pd.DataFrame(out)


def confidence_course(cfg: EvaluationConfig, path: Path) -> Path:
    """Re-run participant 1's first IAGF-SA joystick trial of each scenario and plot C(t), the
    field's mode and d_h (:func:`participants.timecourse.plot_confidence_course`)."""
    from dataclasses import replace

    from iagf.simulate import run_trial
    from iagf.trial import TrialSpec
    from participants.timecourse import plot_confidence_course

    params = participant_params(cfg.seed, 0)
    panels = []
    for scenario in cfg.scenarios:
        plan = next((p for p in make_schedule(cfg.study, 0).trials
                     if p.scenario == scenario and p.method is Method.IAGF_SA and p.device is Device.JOYSTICK), None)
        if plan is None:
            continue
        task = plan.task.pipeline_task()
        prm = params if task.scenario is Scenario.S3 else replace(params, hesitation=0.0)
        spec = TrialSpec(method=Method.IAGF_SA, task=task, device=Device.JOYSTICK, seed=plan.seed,
                         timeout_s=cfg.trial_timeout_s, policy=cfg.policy, layout=cfg.layout_name,
                         dims=cfg.dims)
        trial = run_trial(spec, params=prm, operator_seed=plan.seed).trial
        panels.append((f"{scenario} {task.name}", trial, prm.switch_reaction))
    return plot_confidence_course(panels, path)


@dataclass(frozen=True)
class EvaluationResult:
    rows: list[dict]
    hypotheses: pd.DataFrame
    files: dict[str, Path]


def evaluate(
    cfg: EvaluationConfig,
    out_dir: str | Path,
    *,
    workers: int = 1,
    progress: Callable[[Iterable], Iterable] | None = None,
    ray_address: str | None = None,
) -> EvaluationResult:
    """Run the whole simulated study, analyse it, write tables, figures and the report."""
    from participants.analysis import analyze, objective_stats, trial_table

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = run_jobs(jobs(cfg), workers=workers, progress=progress, ray_address=ray_address)
    fr = frames(rows)
    course = confidence_course(cfg, out / "confidence_course.png")
    mode = "" if cfg.dims == 2 and cfg.layout is None else f", {cfg.dims}-D, layout {cfg.layout_name}"
    files = analyze(fr, out, extra_figures=(("Confidence, field mode and d_h in one S1, S2 and S3 trial "
                                             f"(participant 1, IAGF-SA, joystick{mode})", course),))
    files["confidence_course"] = course
    trials = trial_table(fr)
    anova, pairwise = objective_stats(trials)
    hyp = hypotheses(trials, anova, pairwise)
    files["hypotheses"] = out / "hypotheses.csv"
    hyp.to_csv(files["hypotheses"], index=False)
    files["trials_raw"] = out / "simulated_trials.csv"
    pd.DataFrame(rows).to_csv(files["trials_raw"], index=False)
    return EvaluationResult(rows=rows, hypotheses=hyp, files=files)


def summary_table(hyp: pd.DataFrame) -> str:
    """A plain-text table of the hypotheses' verdicts, one line per cell."""
    lines = [f"{'hyp':4s} {'device':9s} {'scen':4s} {'metric':19s} {'NA':>8s} {'SA':>8s} {'IAGF-SA':>8s} "
             f"{'p(ANOVA)':>9s} {'p vs NA':>8s} {'p vs SA':>8s}  supported"]
    for _, r in hyp.iterrows():
        lines.append(
            f"{r['hypothesis']:4s} {r['device']:9s} {r['scenario']:4s} {r['metric']:19s} "
            f"{r['mean_NA']:8.3f} {r['mean_SA']:8.3f} {r['mean_IAGF-SA']:8.3f} "
            f"{r['p_anova']:9.3g} {r['p_vs_NA']:8.3g} {r['p_vs_SA']:8.3g}  {'yes' if r['supported'] else 'no'}"
        )
    for h in ("H1", "H2"):
        sub = hyp[hyp["hypothesis"] == h]
        lines.append(f"{h}: supported in {int(sub['supported'].sum())} of {len(sub)} cells")
    return "\n".join(lines)
