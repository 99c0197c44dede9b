"""The confidence's time course in single trials: C(t) against C_th, the field's mode and d_h.

One panel per trial (for example one S1, S2 and S3 trial of the simulated evaluation), so a
reader sees what a participant felt: the damping field while the robot is unsure, the stiffness
field once it is sure, and the hand-over after each switch prompt.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from iagf.field import FieldMode
from iagf.trial import Trial

#: Colours of the field modes (by :class:`iagf.field.FieldMode` value), as the browser's overlay draws them.
MODE_COLOURS = {FieldMode.PASSIVE.value: "#2f6fdf", FieldMode.ACTIVE.value: "#f08a24"}


def plot_confidence_course(trials: list[tuple[str, Trial, float]], path: str | Path) -> Path:
    """Save one panel per (title, finished trial, operator's switch reaction [s]) to ``path``.

    Each panel: C(t) (black) and C_th (dashed), the fused field's mode as a band (blue passive,
    orange active, none blank), d_h on the right axis, switch prompts (grey) and the operator's
    turn (prompt + switch reaction, dotted).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    fig, axes = plt.subplots(len(trials), 1, figsize=(10, 2.4 * len(trials)), squeeze=False)
    for ax, (title, trial, reaction) in zip(axes[:, 0], trials):
        s = trial.samples
        t = np.array([k.t for k in s])
        C = np.array([k.C for k in s])
        d_h = np.array([np.nan if k.d_h is None else k.d_h for k in s])
        dt = trial.config.policy_period
        for k in s:
            if k.field_mode in MODE_COLOURS:
                ax.axvspan(k.t, k.t + dt, color=MODE_COLOURS[k.field_mode], alpha=0.18, lw=0)
        ax.plot(t, C, "k-", lw=1.2, label="C")
        ax.axhline(trial.config.C_th, color="k", ls="--", lw=0.8, label="C_th")
        for tp in trial.prompts:
            ax.axvline(tp, color="0.5", lw=1.0)
            ax.axvline(tp + reaction, color="0.3", ls=":", lw=1.0)
        ax.set_ylim(0, 1.02)
        ax.set_ylabel("C")
        ax2 = ax.twinx()
        ax2.plot(t, d_h, color="#7a3fb0", lw=0.9, label="d_h")
        ax2.set_ylim(0, 2 * trial.config.d1 * 1.05)
        ax2.set_ylabel("d_h", color="#7a3fb0")
        ax.set_title(f"{title} — outcome {trial.outcome}, {trial.t:.1f} s "
                     "(band: blue damping / orange stiffness field; grey: prompt; dotted: operator turns)",
                     fontsize=8)
    axes[-1, 0].set_xlabel("t [s]")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
