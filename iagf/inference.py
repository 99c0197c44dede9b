"""Recursive Bayesian goal inference (paper, Sec. "Goal Inference"; Jain & Argall 2018).

    P_t(g) ∝ P(a_h,t | s_t, g) · P_{t−1}(g)
    P(a_h,t | s_t, g) ∝ exp( γ·sim_enc(g) + (1 − γ)·sim_dir(g) )

sim_enc(g) is the cosine similarity of the encoder embeddings of the last 6 human commands and
of goal g's robot actions; sim_dir(g) the cosine of the instantaneous directions. The predicted
goal g* maximises the posterior and the confidence is C = P(g*) − P(second most probable).

Beyond the paper, a Boltzmann rationality η scales the exponent, exp(η·(γ·sim_enc + (1 − γ)·sim_dir))
— the time scale of the inference: the evidence one decision step adds (η = 1 is the paper); and an
optional switch probability ε mixes the prior with the uniform
distribution before each update, (1 − ε)·P + ε/|G|, so that a change of intent is never locked
out by an overconfident posterior; ε = 0 is the paper exactly.

The update sees only the similarities, so it is the same in the planar protocol and the 3-D
mode, where the commands and actions behind sim_enc and sim_dir are 3-vectors.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from iagf.control import all_finite
from iagf.errors import IAGFError

SUM_TOL = 1e-6
"""Largest accepted |Σ P − 1| of a distribution passed in."""

COS_TOL = 1e-9
"""Slack on the [−1, 1] range of a cosine similarity (rounding)."""


def as_distribution(name: str, p: ArrayLike) -> NDArray[np.float64]:
    """``p`` as a 1-D probability vector; :class:`IAGFError` names what is wrong otherwise."""
    try:
        a = np.asarray(p, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise IAGFError(f"{name} must be a numeric vector, got {p!r}") from exc
    if a.ndim != 1 or a.size == 0:
        raise IAGFError(f"{name} must be a non-empty 1-D vector, got shape {a.shape}")
    if not all_finite(a):
        raise IAGFError(f"{name} must be finite, got {a.tolist()}")
    if np.any(a < 0):
        raise IAGFError(f"{name} must be non-negative, got {a.tolist()}")
    s = float(a.sum())
    if abs(s - 1.0) > SUM_TOL:
        raise IAGFError(f"{name} must sum to 1 (a distribution over goals), got sum {s:.9g}")
    return a


def _similarities(name: str, s: ArrayLike, n: int) -> NDArray[np.float64]:
    try:
        a = np.asarray(s, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise IAGFError(f"{name} must be a numeric vector, got {s!r}") from exc
    if a.shape != (n,):
        raise IAGFError(f"{name} must have shape ({n},) like the prior, got {a.shape}")
    if not all_finite(a):
        raise IAGFError(f"{name} must be finite, got {a.tolist()}")
    if np.any(np.abs(a) > 1.0 + COS_TOL):
        raise IAGFError(f"{name} holds cosine similarities and must lie in [-1, 1], got {a.tolist()}")
    return np.clip(a, -1.0, 1.0)


def update_posterior(
    prior: ArrayLike,
    sim_enc: ArrayLike,
    sim_dir: ArrayLike,
    *,
    gamma: float,
    switch_prob: float = 0.0,
    eta: float = 1.0,
) -> NDArray[np.float64]:
    """One recursive Bayesian update; returns P_t(g), shape (|G|,), summing to 1.

    Args:
        prior: P_{t−1}(g), a distribution over the goals.
        sim_enc: encoder cosine similarity per goal, in [−1, 1].
        sim_dir: direction cosine similarity per goal, in [−1, 1].
        gamma: γ ∈ [0, 1], weight of ``sim_enc`` against ``sim_dir``.
        switch_prob: ε ∈ [0, 1); the prior is first mixed as (1 − ε)·P + ε/|G|.
        eta: η > 0, Boltzmann rationality of the likelihood, exp(η·(γ·sim_enc + (1 − γ)·sim_dir));
            η = 1 is the paper's likelihood exactly, smaller η weighs each update's evidence less.
    """
    p = as_distribution("prior", prior)
    n = p.shape[0]
    enc = _similarities("sim_enc", sim_enc, n)
    dirs = _similarities("sim_dir", sim_dir, n)
    try:
        g = float(gamma)
        eps = float(switch_prob)
        e = float(eta)
    except (TypeError, ValueError) as exc:
        raise IAGFError(f"gamma, switch_prob and eta must be numbers, got {gamma!r}, {switch_prob!r}, {eta!r}") from exc
    if not (math.isfinite(e) and e > 0.0):
        raise IAGFError(f"eta must be a finite number > 0, got {eta!r}")
    if not (math.isfinite(g) and 0.0 <= g <= 1.0):
        raise IAGFError(f"gamma must lie in [0, 1], got {gamma!r}")
    if not (math.isfinite(eps) and 0.0 <= eps < 1.0):
        raise IAGFError(f"switch_prob must lie in [0, 1), got {switch_prob!r}")
    if eps > 0.0:
        p = (1.0 - eps) * p + eps / n
    log_lik = e * (g * enc + (1.0 - g) * dirs)
    with np.errstate(divide="ignore"):
        log_post = np.log(p) + log_lik
    log_post -= np.max(log_post)
    post = np.exp(log_post)
    return post / post.sum()


def confidence(posterior: ArrayLike) -> tuple[int, float]:
    """(g*, C): the most probable goal (lowest index on ties) and C = P(g*) − P(second).

    With a single goal C = P(g*) = 1. C lies in [0, 1].
    """
    p = as_distribution("posterior", posterior)
    g_star = int(np.argmax(p))
    if p.shape[0] == 1:
        return g_star, float(p[0])
    top2 = np.partition(p, -2)[-2:]
    return g_star, float(max(0.0, top2[1] - top2[0]))
