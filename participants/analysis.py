"""The paper's statistics, figures, report and exports (Sec. "Results and Analysis").

For each objective metric, per device and scenario: a one-way repeated-measures ANOVA across
the three methods, on the participant × method cell means (each participant's trials in a cell
are averaged first; timeouts give ``nan`` completion/alignment times, which the mean skips).
Mauchly's test checks sphericity; when it is violated (p < .05) the Greenhouse–Geisser
corrected p is used (pingouin 0.7, ``rm_anova(correction=True)``). Post-hoc paired t-tests with
Bonferroni correction (``pairwise_tests(padjust="bonf")``); stars mark p < .05 *, < .01 **,
< .001 *** and are drawn only where the omnibus test is significant, as in the paper. The same
per device for every CAS item and for the SUS score, and — when the study gave the optional
NASA-TLX (Hart & Staveland 1988) — for the raw TLX (mean of the six subscales, 0–100, higher =
more workload), the weighted TLX where the pairwise comparisons were given, and each subscale.

Outputs: PNG figures laid out like the paper's (objective metrics per scenario, one figure per
device; CAS per item; SUS), CSV tables of the tests, one self-contained HTML report (figures
embedded), and CSV + Parquet exports of every table, plain or anonymised.
"""

from __future__ import annotations

import base64
import html
import json
import secrets
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from iagf.metrics import METRIC_NAMES
from participants.questionnaires import (
    CAS_ITEMS, CAS_KEYS, SUS_KEYS, TLX_KEYS, TLX_NAMES, TLX_SCALES, TLX_WEIGHT_KEYS, QuestionnaireError,
    raw_tlx, sus_score, weighted_tlx,
)
from participants.storage import ENDED_STATUSES
from participants.study import Device, Method

METHOD_ORDER = [m.value for m in Method]
METRIC_LABELS = {
    "completion_time": "Task completion time [s]",
    "alignment_time": "Alignment time [s]",
    "min_manipulability": "Minimum manipulability",
    "disagreement": "Disagreement",
}
#: Panel order of the paper's objective figures: the three of H1, then disagreement (H2).
PANEL_ORDER = ("completion_time", "alignment_time", "min_manipulability", "disagreement")
METHOD_COLORS = {Method.NA.value: "#9e9e9e", Method.SA.value: "#4f81bd", Method.IAGF_SA.value: "#c0504d"}
ALPHA = 0.05


def stars(p: float) -> str:
    if not np.isfinite(p):
        return ""
    return "***" if p < 0.001 else "**" if p < 0.01 else "*" if p < 0.05 else "ns"


# --- tidy tables ----------------------------------------------------------------------------
def trial_table(frames: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """Ended trials with the participant's code: one row per trial."""
    t = frames["trials"]
    t = t[t["status"].isin([s.value for s in ENDED_STATUSES])]
    p = frames["participants"][["id", "code"]].rename(columns={"id": "participant_id"})
    cols = ["participant_id", "code", "idx", "device", "method", "scenario", "task", "status", *METRIC_NAMES]
    return t.merge(p, on="participant_id")[cols].reset_index(drop=True)


def cell_means(trials: pd.DataFrame) -> pd.DataFrame:
    """Participant × device × scenario × method means of every metric (trials averaged first)."""
    return (trials.groupby(["participant_id", "device", "scenario", "method"], as_index=False)[list(METRIC_NAMES)]
            .mean())


def questionnaire_tables(frames: dict[str, pd.DataFrame]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(CAS long table: participant_id, device, method, item, value; SUS: …, sus score)."""
    a = frames["answers"]
    cas = a[a["instrument"] == "CAS"][["participant_id", "device", "method", "item", "value"]].reset_index(drop=True)
    rows = []
    sus = a[a["instrument"] == "SUS"]
    for (pid, dev, meth), g in sus.groupby(["participant_id", "device", "method"]):
        vals = g.set_index("item").loc[list(SUS_KEYS), "value"].tolist()
        rows.append(dict(participant_id=pid, device=dev, method=meth, sus=sus_score(vals)))
    return cas, pd.DataFrame(rows, columns=["participant_id", "device", "method", "sus"])


TLX_COLUMNS = ["participant_id", "device", "method", *TLX_KEYS, "raw_tlx", "weighted_tlx"]


def tlx_table(frames: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """NASA-TLX per participant × device × method: the six ratings, raw and weighted TLX (0–100).

    ``weighted_tlx`` is ``nan`` for a raw-only form. A stored form whose ratings or weights are
    inconsistent (a weight outside 0–5, weights not summing to 15) raises
    :class:`QuestionnaireError` naming the participant, device and method: the analysis never
    silently scores a corrupted form.
    """
    a = frames["answers"]
    a = a[a["instrument"] == "TLX"]
    rows = []
    for (pid, dev, meth), g in a.groupby(["participant_id", "device", "method"]):
        v = g.set_index("item")["value"]
        where = f"TLX of participant {pid}, {dev}/{meth}"
        missing = [k for k in TLX_KEYS if k not in v.index]
        if missing:
            raise QuestionnaireError(f"answers.{missing[0]}", f"{where}: rating missing in the store")
        ratings = [float(v[k]) for k in TLX_KEYS]
        try:
            raw = raw_tlx(ratings)
            w = None
            if any(k in v.index for k in TLX_WEIGHT_KEYS):
                w = weighted_tlx(ratings, [float(v.get(k, np.nan)) for k in TLX_WEIGHT_KEYS])
        except QuestionnaireError as e:
            raise QuestionnaireError(e.field, f"{where}: {e.reason}") from None
        rows.append(dict(participant_id=pid, device=dev, method=meth, **dict(zip(TLX_KEYS, ratings)),
                         raw_tlx=raw, weighted_tlx=np.nan if w is None else w))
    return pd.DataFrame(rows, columns=TLX_COLUMNS)


# --- statistics -----------------------------------------------------------------------------
def _rm_anova_uncorrected(d: pd.DataFrame, *, dv: str, within: str, subject: str) -> pd.DataFrame:
    """One-way repeated-measures ANOVA without sphericity test (for n <= number of levels).

    F = MS_conditions / MS_error with df1 = k − 1 and df2 = (k − 1)(n − 1).
    """
    from scipy import stats

    wide = d.pivot_table(index=subject, columns=within, values=dv, aggfunc="mean")
    n, k = wide.shape
    grand = wide.values.mean()
    ss_cond = n * ((wide.mean(axis=0) - grand) ** 2).sum()
    ss_subj = k * ((wide.mean(axis=1) - grand) ** 2).sum()
    ss_total = ((wide.values - grand) ** 2).sum()
    ss_err = ss_total - ss_cond - ss_subj
    df1, df2 = k - 1, (k - 1) * (n - 1)
    F = (ss_cond / df1) / (ss_err / df2) if ss_err > 0 and df2 > 0 else np.inf
    p = float(stats.f.sf(F, df1, df2)) if np.isfinite(F) else 0.0
    return pd.DataFrame([{"F": F, "ddof1": df1, "ddof2": df2, "p_unc": p, "eps": np.nan}])


def rm_anova(df: pd.DataFrame, dv: str, *, subject: str = "participant_id", within: str = "method") -> tuple[dict, pd.DataFrame]:
    """One-way rANOVA of ``dv`` across ``within`` with sphericity check and GG correction.

    Subjects missing any level (or with nan) are dropped first. Returns (test row, pairwise
    Bonferroni table). With fewer than 2 complete subjects the test is ``nan`` and ``note``
    says why.
    """
    import pingouin as pg

    d = df[[subject, within, dv]].dropna()
    levels = sorted(d[within].unique(), key=lambda m: METHOD_ORDER.index(m) if m in METHOD_ORDER else 99)
    complete = d.groupby(subject)[within].nunique()
    keep = complete[complete == len(levels)].index
    d = d[d[subject].isin(keep)]
    n = int(d[subject].nunique())
    row = dict(dv=dv, n=n, F=np.nan, ddof1=np.nan, ddof2=np.nan, p_unc=np.nan, p_GG_corr=np.nan,
               eps=np.nan, sphericity=np.nan, W_spher=np.nan, p_spher=np.nan, p=np.nan, note="")
    empty = pd.DataFrame(columns=["A", "B", "T", "dof", "p_unc", "p_corr", "hedges"])
    if n < 2 or len(levels) < 2:
        row["note"] = f"needs >= 2 participants with every {within} (have {n})"
        return row, empty
    if np.allclose(d.groupby(within)[dv].var().fillna(0), 0) and d[dv].nunique() <= 1:
        row["note"] = "no variance"
        return row, empty
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        # Mauchly's test needs more subjects than levels; with fewer it is undefined (and
        # pingouin divides by zero), so those fits are uncorrected and say so.
        can_test = n > len(levels)
        if can_test:
            a = pg.rm_anova(data=d, dv=dv, within=within, subject=subject, correction=True, detailed=False)
        else:
            a = _rm_anova_uncorrected(d, dv=dv, within=within, subject=subject)
        pw = pg.pairwise_tests(data=d, dv=dv, within=within, subject=subject, padjust="bonf")
    r = a.iloc[0]
    row.update(F=float(r["F"]), ddof1=float(r["ddof1"]), ddof2=float(r["ddof2"]), p_unc=float(r["p_unc"]),
               eps=float(r.get("eps", np.nan)))
    if "p_GG_corr" in a.columns:
        row.update(p_GG_corr=float(r["p_GG_corr"]), sphericity=bool(r["sphericity"]),
                   W_spher=float(r["W_spher"]), p_spher=float(r["p_spher"]))
        row["p"] = row["p_GG_corr"] if not row["sphericity"] else row["p_unc"]
        row["note"] = "Greenhouse-Geisser corrected" if not row["sphericity"] else "sphericity holds"
    elif len(levels) == 2:  # two levels: sphericity holds trivially
        row["p"] = row["p_unc"]
        row["note"] = "two levels; sphericity trivially holds"
    else:
        row["p"] = row["p_unc"]
        row["note"] = f"uncorrected: Mauchly's test needs more than {len(levels)} participants (have {n})"
    if "p_corr" not in pw.columns:
        pw["p_corr"] = pw["p_unc"]
    pw = pw[["A", "B", "T", "dof", "p_unc", "p_corr", "hedges"]].reset_index(drop=True)
    return row, pw


def _grouped_tests(df: pd.DataFrame, keys: list[str], dvs: list[str]) -> tuple[pd.DataFrame, pd.DataFrame]:
    tests, pairs = [], []
    for key, g in df.groupby(keys):
        key = key if isinstance(key, tuple) else (key,)
        for dv in dvs:
            row, pw = rm_anova(g, dv)
            tests.append({**dict(zip(keys, key)), **row})
            for _, p in pw.iterrows():
                pairs.append({**dict(zip(keys, key)), "dv": dv, **p.to_dict(), "stars": stars(p["p_corr"]),
                              "omnibus_significant": bool(row["p"] < ALPHA)})
    return pd.DataFrame(tests), pd.DataFrame(pairs)


def objective_stats(trials: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """rANOVA + Bonferroni pairs per (device, scenario, metric)."""
    return _grouped_tests(cell_means(trials), ["device", "scenario"], list(METRIC_NAMES))


def cas_stats(cas: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    wide = cas.pivot_table(index=["participant_id", "device", "method"], columns="item", values="value").reset_index()
    return _grouped_tests(wide, ["device"], [k for k in CAS_KEYS if k in wide.columns])


def sus_stats(sus: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    return _grouped_tests(sus, ["device"], ["sus"])


def tlx_dvs(tlx: pd.DataFrame) -> list[str]:
    """The TLX variables tested: raw TLX, weighted TLX (if any form has weights), each subscale."""
    weighted = ["weighted_tlx"] if tlx["weighted_tlx"].notna().any() else []
    return ["raw_tlx", *weighted, *TLX_KEYS]


def tlx_stats(tlx: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """rANOVA across methods + Bonferroni pairs per device, for every variable of :func:`tlx_dvs`."""
    return _grouped_tests(tlx, ["device"], tlx_dvs(tlx))


# --- figures --------------------------------------------------------------------------------
def _bars(ax, groups: list[str], data: dict, pairs: pd.DataFrame | None, *, pair_key) -> None:
    """Grouped bars (mean ± SE) per group × method with significance brackets."""
    width = 0.8 / len(METHOD_ORDER)
    top = 0.0
    for gi, g in enumerate(groups):
        for mi, m in enumerate(METHOD_ORDER):
            vals = np.asarray(data.get((g, m), []), dtype=float)
            vals = vals[np.isfinite(vals)]
            mean = vals.mean() if vals.size else np.nan
            se = vals.std(ddof=1) / np.sqrt(vals.size) if vals.size > 1 else 0.0
            ax.bar(gi + (mi - 1) * width, mean, width, yerr=se, color=METHOD_COLORS[m], capsize=2,
                   label=m if gi == 0 else None, edgecolor="black", linewidth=0.5)
            if np.isfinite(mean):
                top = max(top, mean + se)
    if pairs is None or pairs.empty:
        return
    step = 0.11 * (top if top > 0 else 1.0)
    for gi, g in enumerate(groups):
        sel = pairs[pair_key(pairs, g) & pairs["omnibus_significant"] & (pairs["p_corr"] < ALPHA)]
        level = top + step
        for _, p in sel.iterrows():
            x1 = gi + (METHOD_ORDER.index(p["A"]) - 1) * width
            x2 = gi + (METHOD_ORDER.index(p["B"]) - 1) * width
            ax.plot([x1, x1, x2, x2], [level, level + step / 3, level + step / 3, level], color="black", lw=0.8)
            ax.text((x1 + x2) / 2, level + step / 3, p["stars"], ha="center", va="bottom", fontsize=8)
            level += step
    ax.set_ylim(top=max(ax.get_ylim()[1], level + step))


def plot_objective(trials: pd.DataFrame, pairs: pd.DataFrame, device: str, path: Path) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cm = cell_means(trials)
    cm = cm[cm["device"] == device]
    scen = sorted(cm["scenario"].unique())
    fig, axes = plt.subplots(1, len(PANEL_ORDER), figsize=(4 * len(PANEL_ORDER), 3.4))
    for ax, metric in zip(axes, PANEL_ORDER):
        data = {(s, m): g[metric].tolist() for (s, m), g in cm.groupby(["scenario", "method"])}
        pp = pairs[(pairs["device"] == device) & (pairs["dv"] == metric)] if not pairs.empty else None
        _bars(ax, scen, data, pp, pair_key=lambda df, g: df["scenario"] == g)
        ax.set_xticks(range(len(scen)), scen)
        ax.set_title(METRIC_LABELS[metric], fontsize=10)
    axes[0].legend(fontsize=8, frameon=False)
    fig.suptitle(f"Objective metrics, {device} controller")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_subjective(cas: pd.DataFrame, sus: pd.DataFrame, cas_pairs: pd.DataFrame,
                    sus_pairs: pd.DataFrame, devices: list[str], path: Path) -> Path:
    """Paper's Fig. "Results of the CAS and SUS": (a)(b) CAS per item, (c)(d) SUS, per device."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(devices), figsize=(7 * len(devices), 6.5), squeeze=False,
                             gridspec_kw={"height_ratios": [1.2, 1]})
    for j, dev in enumerate(devices):
        c = cas[cas["device"] == dev]
        data = {(i, m): g["value"].tolist() for (i, m), g in c.groupby(["item", "method"])}
        cp = cas_pairs[cas_pairs["device"] == dev] if not cas_pairs.empty else None
        _bars(axes[0, j], list(CAS_KEYS), data, cp, pair_key=lambda df, g: df["dv"] == g)
        axes[0, j].set_xticks(range(len(CAS_KEYS)), CAS_KEYS)
        axes[0, j].set_title(f"({'ab'[j % 2]}) CAS, {dev}", fontsize=10)
        s = sus[sus["device"] == dev]
        data = {("SUS", m): g["sus"].tolist() for m, g in s.groupby("method")}
        sp = sus_pairs[sus_pairs["device"] == dev] if not sus_pairs.empty else None
        _bars(axes[1, j], ["SUS"], data, sp, pair_key=lambda df, g: df["dv"] == "sus")
        axes[1, j].set_xticks([0], ["SUS score"])
        axes[1, j].set_title(f"({'cd'[j % 2]}) SUS, {dev}", fontsize=10)
    axes[0, 0].legend(fontsize=8, frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


TLX_SCORE_LABELS = {"raw_tlx": "Raw TLX", "weighted_tlx": "Weighted TLX"}


def plot_tlx(tlx: pd.DataFrame, pairs: pd.DataFrame, devices: list[str], path: Path) -> Path:
    """NASA-TLX laid out like the CAS/SUS figure: per device (columns), the six subscales (top)
    and the overall score(s) (bottom), mean ± SE per method, Bonferroni stars where the omnibus
    test is significant. 0–100, higher = more workload (Performance: 0 = perfect)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scores = [d for d in tlx_dvs(tlx) if d in TLX_SCORE_LABELS]
    fig, axes = plt.subplots(2, len(devices), figsize=(7 * len(devices), 6.5), squeeze=False,
                             gridspec_kw={"height_ratios": [1.2, 1]})
    for j, dev in enumerate(devices):
        t = tlx[tlx["device"] == dev]
        tp = pairs[pairs["device"] == dev] if not pairs.empty else None
        data = {(k, m): g[k].tolist() for m, g in t.groupby("method") for k in TLX_KEYS}
        _bars(axes[0, j], list(TLX_KEYS), data, tp, pair_key=lambda df, g: df["dv"] == g)
        axes[0, j].set_xticks(range(len(TLX_KEYS)), [TLX_NAMES[k].replace(" ", "\n") for k in TLX_KEYS],
                              fontsize=8)
        axes[0, j].set_title(f"({'ab'[j % 2]}) NASA-TLX subscales, {dev}", fontsize=10)
        data = {(d, m): g[d].tolist() for m, g in t.groupby("method") for d in scores}
        _bars(axes[1, j], scores, data, tp, pair_key=lambda df, g: df["dv"] == g)
        axes[1, j].set_xticks(range(len(scores)), [TLX_SCORE_LABELS[d] for d in scores])
        axes[1, j].set_title(f"({'cd'[j % 2]}) NASA-TLX score, {dev}", fontsize=10)
        for ax in axes[:, j]:
            ax.set_ylabel("workload (0–100)", fontsize=8)
    axes[1, 0].legend(fontsize=8, loc="lower right", framealpha=0.9)  # over the bars' low end
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# --- report ---------------------------------------------------------------------------------
def _fmt_table(df: pd.DataFrame) -> str:
    return df.to_html(index=False, float_format=lambda v: f"{v:.4g}", na_rep="–", border=0, classes="t")


def analyze(frames: dict[str, pd.DataFrame], out_dir: str | Path, *,
            extra_figures: tuple[tuple[str, Path], ...] = ()) -> dict[str, Path]:
    """Run every test, write figures, CSV tables and ``report.html``; return the written paths.

    ``extra_figures``: (title, PNG path) pairs shown in the report after the study's own figures.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    trials = trial_table(frames)
    cas, sus = questionnaire_tables(frames)
    obj_t, obj_p = objective_stats(trials) if not trials.empty else (pd.DataFrame(), pd.DataFrame())
    cas_t, cas_p = cas_stats(cas) if not cas.empty else (pd.DataFrame(), pd.DataFrame())
    sus_t, sus_p = sus_stats(sus) if not sus.empty else (pd.DataFrame(), pd.DataFrame())
    tlx = tlx_table(frames)
    tlx_t, tlx_p = tlx_stats(tlx) if not tlx.empty else (pd.DataFrame(), pd.DataFrame())
    written: dict[str, Path] = {}
    if not tlx.empty:  # only studies that gave the optional NASA-TLX
        for name, df in (("tlx_anova", tlx_t), ("tlx_pairwise", tlx_p), ("tlx_scores", tlx)):
            written[name] = out / f"{name}.csv"
            df.to_csv(written[name], index=False)
    for name, df in (("objective_anova", obj_t), ("objective_pairwise", obj_p), ("cas_anova", cas_t),
                     ("cas_pairwise", cas_p), ("sus_anova", sus_t), ("sus_pairwise", sus_p),
                     ("sus_scores", sus), ("trial_metrics", trials.drop(columns=["code"]))):
        written[name] = out / f"{name}.csv"
        df.to_csv(written[name], index=False)
    devices = [d.value for d in Device if d.value in set(trials.get("device", pd.Series(dtype=str)))]
    figs = []
    for dev in devices:
        p = plot_objective(trials, obj_p, dev, out / f"objective_{dev}.png")
        written[f"objective_{dev}"] = p
        figs.append((f"Objective metrics — {dev}", p))
    if not cas.empty or not sus.empty:
        qdev = [d.value for d in Device if d.value in set(cas["device"]) | set(sus["device"])]
        p = plot_subjective(cas, sus, cas_p, sus_p, qdev, out / "subjective.png")
        written["subjective"] = p
        figs.append(("CAS and SUS", p))
    if not tlx.empty:
        tdev = [d.value for d in Device if d.value in set(tlx["device"])]
        p = plot_tlx(tlx, tlx_p, tdev, out / "tlx.png")
        written["tlx"] = p
        figs.append(("NASA-TLX", p))
    n_part = int(trials["participant_id"].nunique()) if not trials.empty else 0
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'><title>IAGF-SA study report</title>",
        "<style>body{font-family:sans-serif;max-width:1400px;margin:auto;padding:1em}"
        "table.t{border-collapse:collapse;font-size:12px}table.t td,table.t th{padding:2px 6px;"
        "border-bottom:1px solid #ddd}img{max-width:100%}</style></head><body>",
        "<h1>IAGF-SA user study — results</h1>",
        f"<p>{n_part} participants, {len(trials)} ended trials "
        f"({int((trials.get('status', pd.Series(dtype=str)) == 'timeout').sum())} timeouts). "
        "One-way repeated-measures ANOVA across methods per device and scenario on participant "
        "cell means; Mauchly's sphericity test, Greenhouse–Geisser correction where violated; "
        "post-hoc paired t-tests, Bonferroni corrected. * p&lt;.05, ** p&lt;.01, *** p&lt;.001.</p>",
    ]
    figs.extend(extra_figures)
    for title, p in figs:
        b64 = base64.b64encode(p.read_bytes()).decode()
        parts.append(f"<h2>{html.escape(title)}</h2><img alt='{html.escape(title)}' src='data:image/png;base64,{b64}'>")
    for title, df in (("Objective metrics: rANOVA", obj_t), ("Objective metrics: pairwise (Bonferroni)", obj_p),
                      ("CAS: rANOVA per item", cas_t), ("CAS: pairwise", cas_p),
                      ("SUS: rANOVA", sus_t), ("SUS: pairwise", sus_p),
                      *((("NASA-TLX: rANOVA (raw TLX, weighted TLX, each subscale)", tlx_t),
                         ("NASA-TLX: pairwise", tlx_p)) if not tlx.empty else ())):
        parts.append(f"<h2>{html.escape(title)}</h2>" + (_fmt_table(df) if not df.empty else "<p>no data</p>"))
    parts.append("<h2>CAS items</h2><ol>" + "".join(f"<li>{html.escape(t)}</li>" for t in CAS_ITEMS) + "</ol>")
    if not tlx.empty:
        parts.append("<h2>NASA-TLX subscales (Hart &amp; Staveland 1988)</h2><p>Each 0–100, higher = more "
                     "workload; raw TLX = their mean, weighted TLX = Σ w·r / 15 from the 15 pairwise "
                     "comparisons.</p><ul>" + "".join(
                         f"<li><b>{html.escape(k)}</b> {html.escape(n)}: {html.escape(q)} "
                         f"(0 = {html.escape(anc[0])}, 100 = {html.escape(anc[1])})</li>"
                         for k, n, q, anc in TLX_SCALES) + "</ul>")
    parts.append("</body></html>")
    written["report"] = out / "report.html"
    written["report"].write_text("\n".join(parts), encoding="utf-8")
    return written


# --- export ---------------------------------------------------------------------------------
_TIMESTAMP_COLUMNS = {"created_at", "consented_at", "tutorial_done_at", "practice_done_at",
                      "declined_at", "started_at", "ended_at", "submitted_at", "at"}


def anonymise(frames: dict[str, pd.DataFrame]) -> dict[str, pd.DataFrame]:
    """Replace participants by fresh random ids; drop codes, token hashes, absolute times, paths.

    The random ids are drawn with :mod:`secrets` (not derived from codes or database ids), so
    the export cannot be linked back to the study database.
    """
    parts = frames["participants"]
    ids = {pid: "anon-" + secrets.token_hex(4) for pid in parts["id"]}
    while len(set(ids.values())) < len(ids):  # vanishingly rare collision
        ids = {pid: "anon-" + secrets.token_hex(4) for pid in parts["id"]}
    out = {}
    for name, df in frames.items():
        df = df.copy()
        if name == "participants":
            df.insert(0, "participant", df["id"].map(ids))
            if "declined_at" in df.columns:  # the decline is kept, its time is not
                df["declined"] = df["declined_at"].notna()
            df = df.drop(columns=["id", "code", "ordinal"], errors="ignore")
        elif "participant_id" in df.columns:
            df.insert(0, "participant", df["participant_id"].map(ids))
            df = df.drop(columns=["participant_id", "id"], errors="ignore")
        df = df.drop(columns=[c for c in df.columns if c in _TIMESTAMP_COLUMNS | {"token_sha256", "mcap_path"}])
        out[name] = df
    return out


def export(frames: dict[str, pd.DataFrame], out_dir: str | Path, *, anonymised: bool = False) -> list[Path]:
    """Write every table as ``<name>.csv`` and ``<name>.parquet``; return the paths.

    A study that gave the NASA-TLX also gets ``tlx_scores`` (one row per participant × device ×
    method: the six ratings, raw and weighted TLX), derived before anonymising so it carries the
    same random participant ids as ``answers``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if "answers" in frames and (frames["answers"]["instrument"] == "TLX").any():
        frames = {**frames, "tlx_scores": tlx_table(frames)}
    frames = anonymise(frames) if anonymised else frames
    paths = []
    for name, df in frames.items():
        df = df.copy()
        for col in df.columns:  # JSON columns (events.data) as text for CSV/Parquet
            if df[col].map(lambda v: isinstance(v, (dict, list))).any():
                df[col] = df[col].map(lambda v: None if v is None or (isinstance(v, float) and np.isnan(v))
                                      else json.dumps(v))
        paths.append(out / f"{name}.csv")
        df.to_csv(paths[-1], index=False)
        paths.append(out / f"{name}.parquet")
        df.to_parquet(paths[-1], index=False)
    return paths
