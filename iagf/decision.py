"""The robot's decision step at the policy rate: policies, goal inference and action blending.

Paper, Sec. "Implementation Details". Once per decision period (1/``policy_rate`` s), with the
end-effector at x [m] and the human command velocity v_h [m/s]:

    a_h    = x + τ·v_h                                          human action (next position)
    a_g    = π_g(o_t)                     for every goal g      robot actions (next positions)
    sim_dir(g) = cos(v_h, a_g − x)
    sim_enc(g) = cos(E(v_h,t−5:t), E((a_g − x)/τ |_{t−5:t}))    (:mod:`iagf.policies.encoder`)
    P_t(g) ∝ exp(γ·sim_enc(g) + (1 − γ)·sim_dir(g)) · P_{t−1}(g) (:func:`iagf.inference.update_posterior`)
    g*, C  = argmax P_t,  P_t(g*) − P_t(second)                   (:func:`iagf.inference.confidence`)
    a_r    = Σ_g P_t(g)·a_g
    β      = β(C)                                                 (:func:`iagf.blending.beta_from_confidence`)
    a_SA   = (1 − β)·a_h + β·a_r = x_d,   ẋ_d = (a_SA − x)/τ
    v_r,I  = (a_{g*} − x)/‖a_{g*} − x‖                          the robot's intended direction (IntGF)

When ‖v_h‖ < ``min_speed`` the command carries no direction: the posterior is kept and the
6-step windows do not advance (they hold the most recent *informative* commands, human and robot
aligned step for step). Until ``window`` commands exist, the windows repeat their oldest entry.

Pure: no clocks; the caller calls :meth:`DecisionLoop.step` once per decision period.
"""

from __future__ import annotations

import math
import enum
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from iagf.blending import beta_from_confidence, blend, robot_action
from iagf.config import IAGFConfig
from iagf.control import as_vector
from iagf.errors import IAGFError
from iagf.inference import confidence, update_posterior
from iagf.policies.encoder import CommandEncoder, sim_dir
from iagf.policies.observation import GoalPolicies, PolicyObservation


class PolicyKind(enum.Enum):
    """Which policy library produces a_g."""

    ACT = "act"  # learned ACT policies (the paper's method), default
    ANALYTIC = "analytic"  # straight line, minimum-jerk speed (ablations, quick tests)

    @classmethod
    def parse(cls, value: "PolicyKind | str") -> "PolicyKind":
        if isinstance(value, cls):
            return value
        try:
            return cls(value)
        except ValueError:
            raise IAGFError(f"unknown policy {value!r}; valid: {[k.value for k in cls]}") from None


@dataclass(frozen=True)
class DecisionOutput:
    """Everything one decision step decided (positions [m], velocities [m/s]).

    posterior: P_t(g) (G,); g_star: index of the most probable goal; C: confidence;
    beta: arbitration β(C); a_h, a_r, a_SA: human, robot and blended next positions (2,);
    a_g: every goal's policy action (G, 2); v_r_I: unit intended direction of π_{g*} (2,),
    zero when π_{g*} commands no motion; sim_enc, sim_dir: the similarities (G,), zero when the
    update was skipped; updated: whether the posterior was updated (‖v_h‖ ≥ min_speed).
    """

    posterior: NDArray[np.float64]
    g_star: int
    C: float
    beta: float
    a_h: NDArray[np.float64]
    a_r: NDArray[np.float64]
    a_SA: NDArray[np.float64]
    a_g: NDArray[np.float64]
    v_r_I: NDArray[np.float64]
    sim_enc: NDArray[np.float64]
    sim_dir: NDArray[np.float64]
    updated: bool


class DecisionLoop:
    """Goal inference and blending over a policy library (see module docstring)."""

    def __init__(
        self,
        policies: GoalPolicies,
        encoder: CommandEncoder,
        *,
        config: IAGFConfig = IAGFConfig(),
    ) -> None:
        if encoder.window != config.window:
            raise IAGFError(f"encoder window {encoder.window} != config.window {config.window}")
        self.policies = policies
        self.encoder = encoder
        self.config = config
        self.goals = tuple(policies.goals)
        self.reset()

    def reset(self) -> None:
        """Uniform prior, empty windows, policies reset (start of a trial)."""
        G = len(self.goals)
        self.posterior = np.full(G, 1.0 / G)
        self._human: deque[NDArray] = deque(maxlen=int(self.config.window))
        self._robot: deque[NDArray] = deque(maxlen=int(self.config.window))
        self.policies.reset()

    def _windows(self) -> tuple[NDArray, NDArray]:
        n = int(self.config.window)
        h = list(self._human)
        r = list(self._robot)
        h = [h[0]] * (n - len(h)) + h
        r = [r[0]] * (n - len(r)) + r
        return np.stack(h), np.stack(r, axis=1)  # (n, 2), (G, n, 2)

    def step(self, obs: PolicyObservation, v_h: ArrayLike) -> DecisionOutput:
        """One decision step at the current observation and human command velocity v_h (2,) [m/s]."""
        cfg = self.config
        v = as_vector("v_h", v_h, 2)
        if obs.items.shape[0] != len(self.goals):
            raise IAGFError(f"observation has {obs.items.shape[0]} items, the loop has goals {self.goals}")
        tau = cfg.horizon
        x = obs.x
        a_g = self.policies.act(obs)
        u_g = (a_g - x) / tau  # robot command velocities [m/s]
        a_h = x + tau * v
        G = len(self.goals)
        s_enc = np.zeros(G)
        s_dir = np.zeros(G)
        updated = bool(math.sqrt(float(v @ v)) >= cfg.min_speed)  # ‖v‖, as np.linalg.norm
        if updated:
            self._human.append(v)
            self._robot.append(u_g)
            w_h, w_r = self._windows()
            s_enc = np.clip(self.encoder.sim_enc(w_h, w_r), -1.0, 1.0)
            s_dir = np.clip(sim_dir(v, u_g), -1.0, 1.0)
            self.posterior = update_posterior(
                self.posterior, s_enc, s_dir, gamma=cfg.gamma, switch_prob=cfg.switch_prob, eta=cfg.eta
            )
        g_star, C = confidence(self.posterior)
        a_r = robot_action(self.posterior, a_g)
        beta = beta_from_confidence(C, beta_max=cfg.beta_max, C0=cfg.beta_C0)
        a_SA = blend(a_h, a_r, beta=beta)
        d = a_g[g_star] - x
        n = math.sqrt(float(d @ d))
        v_r_I = d / n if n > 1e-9 else np.zeros(2)
        return DecisionOutput(
            posterior=self.posterior.copy(),
            g_star=g_star,
            C=C,
            beta=beta,
            a_h=a_h,
            a_r=a_r,
            a_SA=a_SA,
            a_g=a_g,
            v_r_I=v_r_I,
            sim_enc=s_enc,
            sim_dir=s_dir,
            updated=updated,
        )

    def xd_dot(self, out: DecisionOutput, x: ArrayLike) -> NDArray[np.float64]:
        """ẋ_d = (a_SA − x)/τ [m/s] for the step's end-effector position x."""
        return (out.a_SA - as_vector("x", x, 2)) / self.config.horizon


def make_policies(kind: PolicyKind | str = PolicyKind.ACT, *, config: IAGFConfig = IAGFConfig(),
                  weights_dir: Path | None = None) -> GoalPolicies:
    """The policy library of ``kind`` (ACT loads the packaged weights unless ``weights_dir``)."""
    k = PolicyKind.parse(kind)
    if k is PolicyKind.ACT:
        from iagf.policies.act import ACTPolicies

        return ACTPolicies.load(weights_dir)
    from iagf.policies.analytic import AnalyticPolicies

    return AnalyticPolicies(horizon=config.horizon, v_peak=0.8 * config.max_speed)


def make_decision(kind: PolicyKind | str = PolicyKind.ACT, *, config: IAGFConfig = IAGFConfig(),
                  weights_dir: Path | None = None) -> DecisionLoop:
    """A :class:`DecisionLoop` with the ``kind`` policies and the trained command encoder."""
    policies = make_policies(kind, config=config, weights_dir=weights_dir)
    return DecisionLoop(policies, CommandEncoder.load(weights_dir), config=config)
