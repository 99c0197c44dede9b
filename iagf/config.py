"""The paper's parameters as one frozen configuration.

Values the paper states are named defaults with the paper cited; values it leaves open carry
the reason for the chosen default. Units are SI: [m], [s], [kg], [N].
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, fields

from iagf.errors import IAGFError, parse_member


class Reference(enum.Enum):
    """How the decision step's blended action a_SA becomes Eq. 1's reference x_d between steps.

    With ẋ_d the blended velocity (a_SA − x_k)/τ fixed at the decision step k (time t_k, end-effector
    at x_k), per 1 kHz tick at time t and position x:

    * ``REANCHORED``: x_d = x + τ·ẋ_d, re-anchored at the current x on every tick. Eq. 1's spring
      then pulls with K·τ·ẋ_d, a gain on the command: steady speed (1 + K·τ/D)·ẋ_d.
    * ``HELD``: x_d = a_SA = x_k + τ·ẋ_d, held until the next decision step (a zero-order hold of
      the paper's x_d = a_SA). Steady speed ≈ (K·τ + D)/(K·T/2 + D)·ẋ_d with T the decision period.
    * ``PATH``: x_d = x_k + (t − t_k)·ẋ_d, the point moving from x_k toward a_SA at ẋ_d, re-drawn
      at each decision step. Steady speed = ẋ_d; K and the field act on the tracking error only.
    """

    REANCHORED = "reanchored"
    HELD = "held"
    PATH = "path"

    @classmethod
    def parse(cls, value: "Reference | str") -> "Reference":
        return parse_member(cls, value, "reference")


@dataclass(frozen=True)
class IAGFConfig:
    """All tunable parameters of IAGF-SA.

    Guidance field (paper, Sec. "Unified Representation" and "User Study"):
        K_p: stiffness gain mapping the radial length to stiffness, active mode [N/m].
            Paper: ``K_p = 80 N/m``.
        K_d: damping gain mapping the radial length to damping, passive mode [N·s/m].
            Paper: ``K_d = 10 N·s/m``.
        d1: base radial length of every field (dimensionless). Paper: ``d_1 = 2``.
        alpha: exponent of the homogeneous hybrid ``d_h = (d_I^α + d_S^α)^(1/α)``.
            Paper: ``α = 4`` (Fig. "Representations of the IAGF" (c), (d)).

    Intent-aware field (IntGF), values the paper leaves open:
        C_th: confidence threshold between IntGF-D (passive) and IntGF-S (active).
            C = P(g*) − P(second) lies in [0, 1]; with three goals a posterior of
            (0.6, 0.2, 0.2) gives C = 0.4. We take C_th = 0.4: the robot only pulls once one
            goal is at least three times as likely as each other, and damps below that.

    Singularity-aware field (SinGF), values the paper leaves open (6-D Yoshikawa measure of the
    Panda TCP Jacobian, see :mod:`iagf.robot.kinematics`):
        m_th: warning threshold. The ready pose has m ≈ 0.08 and the comfortable band of the
            desk m ≈ 0.09–0.10; m falls to ≈ 0.03 near the base column and below 0.02 at the
            edge of reach. m_th = 0.05 turns SinGF-D on once the arm has lost ~40% of its
            ready-pose manipulability.
        m_crit: critical threshold (m_crit < m_th). m_crit = 0.025 sits where the arm is
            visibly folded or stretched and IK starts losing rank; SinGF-S pushes away below it.

    Goal inference (paper, Sec. "Goal Inference"):
        gamma: weight γ of the encoder similarity against the direction similarity. The paper
            gives no value; 0.5 weighs multi-step stability and instantaneous responsiveness
            equally.
        eta: Boltzmann rationality η of the likelihood exp(η·(γ·sim_enc + (1 − γ)·sim_dir)), the
            inference's time scale (evidence per decision step; η = 1 is the paper's likelihood).
        switch_prob: ε of the prior mixing ``(1−ε)·P + ε/|G|`` before each update, so a change
            of intent is never locked out (ε = 0 is the paper exactly).
            η and ε are fitted together (``python -m benchmarks.calibration --fit``) on simulated
            NA trials of every task and both devices, from participants disjoint from the
            evaluation's: the pair with the best mean log-probability of the goal the operator
            is pursuing (a proper scoring rule, so calibrated probabilities) among the pairs
            whose hand-over fits a person's perception — after the operator turns to a new
            goal, C < C_th within 0.2 s, the new goal confident 0.3–1.0 s after the turn, C <
            C_th for at least half of that, g* right at half the path in ≥ 90 % of S1 trials
            (medians). The fit never sees a method's performance; NA's posterior does not act on
            the arm, so the replay under each pair is exact. Result: η = 0.5, ε = 0.12; the
            unconstrained optimum (η = 1.4) confirms the new goal within 0.2 s of a turn, too
            soon for the damping field to be felt.
        window: number of recent commands the encoder sees. Paper: 6 steps.
        min_speed: human command speeds below this [m/s] carry no direction, so the posterior
            is not updated (a resting stick says nothing about the goal).

    Action blending (paper cites Jain & Argall 2018 for β modulated by C):
        beta_max: arbitration at full confidence; 0.7 leaves the human in final authority.
        beta_C0: confidence below which the robot does not blend at all (β = 0); between
            beta_C0 and 1, β rises linearly to beta_max — the linear arbitration of Dragan &
            Srinivasa (2013) driven by the confidence of Jain & Argall (2018).

    Cartesian impedance, Eq. 1 (values the paper does not give for the desk plane):
        M: virtual mass per axis [kg]; 1.5 kg is the order of the Panda's apparent end-effector
            inertia in the desk plane.
        K: stiffness per axis [N/m].
        D: damping per axis [N·s/m]; 2·sqrt(K·M) = 30 makes the plain impedance critically
            damped, so every added damping or stiffness from the field is felt as a change.
        horizon: look-ahead τ [s] turning a commanded velocity into the next desired position
            ``x_d = x + τ·v``, the robot-state action format of the paper's policies.
        policy_rate: rate [Hz] of goal inference, policies and blending (the paper's policies
            run below the 1 kHz impedance loop).
        max_speed: Cartesian speed cap of commands [m/s], well under the Panda's 1.7 m/s.
        reference: how a_SA becomes x_d between decision steps (:class:`Reference`). HELD, by
            two criteria stated before measuring: the paper's text (Eq. 1: x_d,t = a_SA, the
            decision step's blended next position; ẋ_d from the same blend) and the Franka
            controllers' practice (the Cartesian impedance controller holds the equilibrium
            pose it was last sent until the next command arrives). REANCHORED (re-evaluating
            x + τ·ẋ_d at every 1 kHz tick) is neither: it turns Eq. 1's spring and the active
            field into gains on the human's command. PATH is kept for ablation.
            ``benchmarks/reference.py`` prints what each does; NA, SA and IAGF-SA share it.
        field_damping_ratio: ζ of the damping D_a that the active field's added stiffness
            K_p·d_h brings with it (:func:`iagf.field.active_damping`): 1 keeps Eq. 1 critically
            damped whatever d_h (libfranka's Cartesian impedance example pairs stiffness K with
            damping 2·√K); 0 is the paper's f_c alone, whose d_h = d1 + d2 lowers the damping
            ratio to 0.56 (12 % overshoot, ``benchmarks/step_response.py``).
    """

    # Guidance field — paper values.
    K_p: float = 80.0
    K_d: float = 10.0
    d1: float = 2.0
    alpha: float = 4.0
    # IntGF.
    C_th: float = 0.4
    # SinGF.
    m_th: float = 0.05
    m_crit: float = 0.025
    # Goal inference.
    gamma: float = 0.5
    eta: float = 0.5
    switch_prob: float = 0.12
    window: int = 6
    min_speed: float = 0.01
    # Blending.
    beta_max: float = 0.7
    beta_C0: float = 0.0
    # Impedance, Eq. 1.
    M: float = 1.5
    K: float = 150.0
    D: float = 30.0
    horizon: float = 0.1
    policy_rate: float = 20.0
    max_speed: float = 0.25
    reference: Reference = Reference.HELD
    field_damping_ratio: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "reference", Reference.parse(self.reference))
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, enum.Enum):
                continue
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                raise IAGFError(f"IAGFConfig.{f.name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise IAGFError(f"IAGFConfig.{f.name} must be finite, got {value!r}")
        positive = ("K_p", "K_d", "d1", "alpha", "eta", "M", "K", "horizon", "policy_rate", "max_speed")
        for name in positive:
            if getattr(self, name) <= 0:
                raise IAGFError(f"IAGFConfig.{name} must be > 0, got {getattr(self, name)!r}")
        if self.field_damping_ratio < 0:
            raise IAGFError(f"IAGFConfig.field_damping_ratio must be >= 0, got {self.field_damping_ratio!r}")
        if self.D < 0:
            raise IAGFError(f"IAGFConfig.D must be >= 0, got {self.D!r}")
        if not 0.0 < self.C_th < 1.0:
            raise IAGFError(f"IAGFConfig.C_th must lie in (0, 1), got {self.C_th!r}")
        if not 0.0 < self.m_crit < self.m_th:
            raise IAGFError(
                f"IAGFConfig needs 0 < m_crit < m_th, got m_crit={self.m_crit!r}, m_th={self.m_th!r}"
            )
        if not 0.0 <= self.gamma <= 1.0:
            raise IAGFError(f"IAGFConfig.gamma must lie in [0, 1], got {self.gamma!r}")
        if not 0.0 <= self.switch_prob < 1.0:
            raise IAGFError(f"IAGFConfig.switch_prob must lie in [0, 1), got {self.switch_prob!r}")
        if not 0.0 <= self.beta_max <= 1.0:
            raise IAGFError(f"IAGFConfig.beta_max must lie in [0, 1], got {self.beta_max!r}")
        if not 0.0 <= self.beta_C0 < 1.0:
            raise IAGFError(f"IAGFConfig.beta_C0 must lie in [0, 1), got {self.beta_C0!r}")
        if int(self.window) != self.window or self.window < 1:
            raise IAGFError(f"IAGFConfig.window must be a positive integer, got {self.window!r}")
        if self.min_speed < 0:
            raise IAGFError(f"IAGFConfig.min_speed must be >= 0, got {self.min_speed!r}")

    @property
    def policy_period(self) -> float:
        """Period of the decision step [s]."""
        return 1.0 / self.policy_rate
