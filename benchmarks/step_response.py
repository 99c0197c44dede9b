"""Step responses of Eq. 1 along one axis with and without the guidance field.

Run: ``python -m benchmarks.step_response [--out benchmarks/figures/step_response.png]``.

M·ẍ = K·(x_d − x) + D·(0 − ẋ) + f_c for a 1 cm step of x_d at t = 0 (ẋ_d = 0), with the config's
M, K, D (critically damped alone) and

* no field: f_c = 0;
* the passive field at d_h = d1 and d1 + d2 (d2 = d1, full confidence): f_c = −K_d·d_h·ẋ;
* the active field at d_h = d1 − d2, d1, d1 + d2: f_c = K_p·d_h·(x_d − x) + D_a·(0 − ẋ), once with
  the paper's term alone (D_a = 0) and once with the matched damping of
  :func:`iagf.field.active_damping` (``IAGFConfig.field_damping_ratio`` = 1).

Prints overshoot [%] and 2 % settling time [s] for each and saves the figure. Exact for the
linear model (semi-implicit Euler at 0.1 ms); the same on every machine.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from iagf.config import IAGFConfig
from iagf.field import active_damping

STEP = 0.01  # [m]
DT = 1e-4  # [s]
T_END = 2.5  # [s]


def response(M: float, K_tot: float, D_tot: float) -> tuple[np.ndarray, np.ndarray]:
    n = int(T_END / DT)
    t = np.arange(n) * DT
    x = np.zeros(n)
    xi = v = 0.0
    for i in range(n):
        a = (K_tot * (STEP - xi) - D_tot * v) / M
        v += DT * a
        xi += DT * v
        x[i] = xi
    return t, x


def figures(t: np.ndarray, x: np.ndarray) -> tuple[float, float]:
    """(overshoot [%], 2 % settling time [s])."""
    over = max(0.0, (float(x.max()) - STEP) / STEP * 100.0)
    outside = np.nonzero(np.abs(x - STEP) > 0.02 * STEP)[0]
    settle = float(t[outside[-1] + 1]) if outside.size and outside[-1] + 1 < t.size else math.nan
    return over, settle


def cases(cfg: IAGFConfig) -> list[tuple[str, float, float]]:
    d1 = cfg.d1
    d2 = d1  # full confidence, C = 1
    out = [("no field", cfg.K, cfg.D)]
    for d_h, name in ((d1, "d1"), (d1 + d2, "d1+d2")):
        out.append((f"passive d_h={name}", cfg.K, cfg.D + cfg.K_d * d_h))
    for d_h, name in ((d1 - d2, "d1-d2"), (d1, "d1"), (d1 + d2, "d1+d2")):
        K_a = cfg.K_p * d_h
        out.append((f"active d_h={name}, paper", cfg.K + K_a, cfg.D))
        D_a = active_damping(K_a, K=cfg.K, M=cfg.M, zeta=1.0)
        out.append((f"active d_h={name}, matched", cfg.K + K_a, cfg.D + D_a))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("benchmarks/figures/step_response.png"))
    a = ap.parse_args()
    cfg = IAGFConfig()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    print(f"{'case':32s} {'K+K_a':>7s} {'D+D_a':>7s} {'zeta':>5s} {'overshoot':>9s} {'settle 2%':>9s}")
    for name, K_tot, D_tot in cases(cfg):
        t, x = response(cfg.M, K_tot, D_tot)
        over, settle = figures(t, x)
        zeta = D_tot / (2.0 * math.sqrt(K_tot * cfg.M))
        print(f"{name:32s} {K_tot:7.1f} {D_tot:7.1f} {zeta:5.2f} {over:8.1f}% {settle:8.3f}s")
        style = "-" if "matched" in name or "active" not in name else "--"
        ax = ax1 if "active" in name and "d1-d2" not in name else ax0
        ax.plot(t, x * 100, style, label=f"{name} (ζ={zeta:.2f}, {over:.0f}% over)")
    for ax, title in ((ax0, "no field, passive field, active at d_h = d1 − d2"),
                      (ax1, "active field: paper's f_c (dashed) and with matched damping")):
        ax.axhline(STEP * 100, color="k", lw=0.6)
        ax.set_xlabel("t [s]")
        ax.set_title(title, fontsize=9)
        ax.legend(fontsize=7, loc="lower right")
        ax.grid(alpha=0.3)
    ax0.set_ylabel("x [cm] (1 cm step of x_d)")
    fig.suptitle(f"Eq. 1 step responses: M={cfg.M} kg, K={cfg.K} N/m, D={cfg.D} N·s/m, "
                 f"K_p={cfg.K_p} N/m, K_d={cfg.K_d} N·s/m, d1={cfg.d1}", fontsize=10)
    fig.tight_layout()
    a.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(a.out, dpi=110)
    print(f"figure: {a.out}")


if __name__ == "__main__":
    main()
