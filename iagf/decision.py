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

Pure: no clocks; the caller calls :meth:`DecisionLoop.step` once per decision period. After the
policies, the step runs in one compiled call (:mod:`iagf.decision_kernel`), equal to the
functions cited above on the loop's (valid by construction) state.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from iagf import decision_kernel
from iagf.config import IAGFConfig
from iagf.control import all_finite, as_vector
from iagf.decision_kernel import O_SIM_ENC
from iagf.errors import IAGFError
from iagf.policies.encoder import CommandEncoder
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
        c = np.ascontiguousarray
        self._enc = tuple(c(a, dtype=np.float64) for pair in zip(encoder.W, encoder.b) for a in pair)
        self._P = decision_kernel.pack_params(
            horizon=config.horizon, min_speed=config.min_speed, gamma=config.gamma,
            switch_prob=config.switch_prob, eta=config.eta, beta_max=config.beta_max,
            beta_C0=config.beta_C0, encoder_max_speed=encoder.max_speed)
        self._infer = decision_kernel.infer_and_blend
        self.reset()

    def reset(self) -> None:
        """Uniform prior, empty windows, policies reset (start of a trial)."""
        G = len(self.goals)
        self.posterior = np.full(G, 1.0 / G)
        # the human's window, then each goal's: the last ``window`` informative commands [m/s],
        # oldest first (decision_kernel); _count of them are real, the oldest fills the front
        self._win = np.zeros((1 + G, int(self.config.window), 2))
        self._count = 0
        self.policies.reset()

    def step(self, obs: PolicyObservation, v_h: ArrayLike) -> DecisionOutput:
        """One decision step at the current observation and human command velocity v_h (2,) [m/s].

        The policies give a_g; the rest of the module docstring's step runs in one compiled
        call, :func:`iagf.decision_kernel.infer_and_blend`.
        """
        v = as_vector("v_h", v_h, 2)
        G = len(self.goals)
        if obs.items.shape[0] != G:
            raise IAGFError(f"observation has {obs.items.shape[0]} items, the loop has goals {self.goals}")
        a_g = np.ascontiguousarray(self.policies.act(obs), dtype=np.float64)
        if a_g.shape != (G, 2) or not all_finite(a_g):  # what robot_action would refuse
            raise IAGFError(f"the policies' actions must be finite, shape ({G}, 2), got {a_g.tolist()}")
        x = np.ascontiguousarray(obs.x, dtype=np.float64)
        out = np.empty(O_SIM_ENC + 2 * G)
        self._count = self._infer(self._win, self._count, *self._enc, self._P, v, a_g, x, self.posterior, out)
        g_star, C, beta, h0, h1, r0, r1, s0, s1, i0, i1, updated = out[:O_SIM_ENC].tolist()
        return DecisionOutput(
            posterior=self.posterior.copy(),
            g_star=int(g_star),
            C=C,
            beta=beta,
            a_h=np.array((h0, h1)),
            a_r=np.array((r0, r1)),
            a_SA=np.array((s0, s1)),
            a_g=a_g,
            v_r_I=np.array((i0, i1)),
            sim_enc=out[O_SIM_ENC:O_SIM_ENC + G].copy(),
            sim_dir=out[O_SIM_ENC + G:].copy(),
            updated=updated == 1.0,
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
