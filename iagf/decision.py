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
functions cited above on the loop's (valid by construction) state; with the planar ACT policies
the policies' forward and ensembling are in that call too
(:func:`iagf.decision_kernel.act_decide`: the same floats as ``ACTPolicies.act`` then
:func:`~iagf.decision_kernel.infer_and_blend`, tests/test_perf_decision.py).

3-D mode (beyond the paper): with policies and encoder of ``dims`` = 3 every vector
above (x, v_h, a_h, a_g, a_r, a_SA, v_r,I and the command windows) is a 3-vector in world axes;
the posterior, C and β are unchanged in kind. That step runs the same equations in numpy
(:func:`infer_and_blend_numpy`, built from the functions cited above); the compiled kernel stays
the planar path (tests hold the two to 1e-12 on the same planar inputs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from iagf import decision_kernel
from iagf.config import IAGFConfig
from iagf.control import all_finite, as_vector
from iagf.decision_kernel import O_A_H, O_A_R, O_A_SA, O_SIM_ENC, O_UPDATED, O_V_R_I
from iagf.errors import IAGFError
from iagf.policies.kind import PolicyKind
from iagf.policies.encoder import CommandEncoder, sim_dir as _sim_dir
from iagf.policies.observation import GoalPolicies, PolicyObservation, check_dims
from iagf.records import record


@dataclass(frozen=True)
class DecisionOutput:
    """Everything one decision step decided (positions [m], velocities [m/s]).

    posterior: P_t(g) (G,); g_star: index of the most probable goal; C: confidence;
    beta: arbitration β(C); a_h, a_r, a_SA: human, robot and blended next positions (D,);
    a_g: every goal's policy action (G, D); v_r_I: unit intended direction of π_{g*} (D,),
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


def infer_and_blend_numpy(win: NDArray[np.float64], count: int, encoder: CommandEncoder,
                          config: IAGFConfig, v: NDArray[np.float64], a_g: NDArray[np.float64],
                          x: NDArray[np.float64], post: NDArray[np.float64]) -> tuple[int, dict]:
    """One step's inference and blending in numpy, for any dimension D (the 3-D path).

    The equations of :func:`iagf.decision_kernel.infer_and_blend` through the public functions:
    :meth:`CommandEncoder.sim_enc`, :func:`iagf.policies.encoder.sim_dir`,
    :func:`iagf.inference.update_posterior`, :func:`iagf.inference.confidence`,
    :func:`iagf.blending.robot_action`, :func:`iagf.blending.beta_from_confidence` and
    :func:`iagf.blending.blend`. win (1+G, n, D) the command windows [m/s] (human, then each
    goal's; updated in place), count the informative steps so far, v (D,) [m/s], a_g (G, D) [m],
    x (D,) [m], post (G,) P_{t−1}(g), overwritten with P_t(g). Returns the new count and the
    step's values (keys of :class:`DecisionOutput` but ``posterior`` and ``a_g``).
    """
    from iagf.blending import beta_from_confidence, blend, robot_action
    from iagf.inference import confidence, update_posterior

    G = a_g.shape[0]
    tau = config.horizon
    a_h = x + tau * v
    s_enc = np.zeros(G)
    s_dir = np.zeros(G)
    updated = math.sqrt(float(v @ v)) >= config.min_speed
    if updated:
        cmds = np.concatenate([v[None, :], (a_g - x[None, :]) / tau])  # (1+G, D)
        if count == 0:
            win[:] = cmds[:, None, :]
        else:
            win[:, :-1] = win[:, 1:].copy()
            win[:, -1] = cmds
        count += 1
        s_enc = np.clip(encoder.sim_enc(win[0], win[1:]), -1.0, 1.0)
        s_dir = np.clip(_sim_dir(v, win[1:, -1]), -1.0, 1.0)
        post[:] = update_posterior(post, s_enc, s_dir, gamma=config.gamma,
                                   switch_prob=config.switch_prob, eta=config.eta)
    g_star, C = confidence(post)
    a_r = robot_action(post, a_g)
    beta = beta_from_confidence(C, beta_max=config.beta_max, C0=config.beta_C0)
    a_SA = blend(a_h, a_r, beta=beta)
    d = a_g[g_star] - x
    n = math.sqrt(float(d @ d))
    v_r_I = d / n if n > 1e-9 else np.zeros(x.shape[0])
    return count, dict(g_star=g_star, C=C, beta=beta, a_h=a_h, a_r=a_r, a_SA=a_SA, v_r_I=v_r_I,
                       sim_enc=s_enc, sim_dir=s_dir, updated=bool(updated))


class DecisionLoop:
    """Goal inference and blending over a policy library (see module docstring).

    ``dims`` (2 or 3) comes from the policies (a library without ``dims`` is planar) and must be
    the encoder's. ``numpy_path`` (default: only for dims 3) runs the step through
    :func:`infer_and_blend_numpy` instead of the compiled planar kernel; planar callers leave it.
    """

    def __init__(
        self,
        policies: GoalPolicies,
        encoder: CommandEncoder,
        *,
        config: IAGFConfig = IAGFConfig(),
        numpy_path: bool | None = None,
    ) -> None:
        if encoder.window != config.window:
            raise IAGFError(f"encoder window {encoder.window} != config.window {config.window}")
        self.dims = check_dims(getattr(policies, "dims", 2))
        enc_dims = getattr(encoder, "dims", 2)
        if enc_dims != self.dims:
            raise IAGFError(f"the encoder embeds {enc_dims}-D commands, the policies are {self.dims}-D")
        self.numpy_path = self.dims != 2 if numpy_path is None else bool(numpy_path)
        if self.dims != 2 and not self.numpy_path:
            raise IAGFError("the compiled decision kernel is planar: a 3-D loop runs the numpy path")
        self.policies = policies
        self.encoder = encoder
        self.config = config
        self.goals = tuple(policies.goals)
        if self.numpy_path:  # the instance's step is the numpy one; the planar class method is untouched
            self.step = self._step_numpy
        c = np.ascontiguousarray
        self._enc = tuple(c(a, dtype=np.float64) for pair in zip(encoder.W, encoder.b) for a in pair)
        self._P = decision_kernel.pack_params(
            horizon=config.horizon, min_speed=config.min_speed, gamma=config.gamma,
            switch_prob=config.switch_prob, eta=config.eta, beta_max=config.beta_max,
            beta_C0=config.beta_C0, encoder_max_speed=encoder.max_speed)
        self._infer = decision_kernel.infer_and_blend
        # planar ACT policies: the whole step, policies to blending, in one compiled call
        # (decision_kernel.act_decide), compiled (or loaded from its cache) now, not in a trial
        self._act = None
        self.reset()
        if not self.numpy_path and callable(getattr(policies, "kernel_args", None)):
            self._act = decision_kernel.act_decide
            self.step(PolicyObservation(np.zeros(2), 0.0, 0.0, np.zeros((len(self.goals), 2))), np.zeros(2))
            self.reset()

    def reset(self) -> None:
        """Uniform prior, empty windows, policies reset (start of a trial)."""
        G = len(self.goals)
        self.posterior = np.full(G, 1.0 / G)
        # the human's window, then each goal's: the last ``window`` informative commands [m/s],
        # oldest first (decision_kernel); _count of them are real, the oldest fills the front
        self._win = np.zeros((1 + G, int(self.config.window), self.dims))
        self._count = 0
        self.policies.reset()

    def step(self, obs: PolicyObservation, v_h: ArrayLike) -> DecisionOutput:
        """One decision step at the current observation and human command velocity v_h (2,) [m/s].

        The policies give a_g; the rest of the module docstring's step runs in one compiled
        call, :func:`iagf.decision_kernel.infer_and_blend` — with policies that offer
        ``kernel_args`` (the planar ACT library) the policies too,
        :func:`iagf.decision_kernel.act_decide`.
        """
        v = as_vector("v_h", v_h, 2)
        G = len(self.goals)
        if obs.items.shape[0] != G:
            raise IAGFError(f"observation has {obs.items.shape[0]} items, the loop has goals {self.goals}")
        x = np.ascontiguousarray(obs.x, dtype=np.float64)
        if self._act is not None:  # ACT: policies, ensembling, inference and blending in one call
            self.policies._check(obs)
            out, a_g = self._buffers()
            count = self._act(x, float(obs.z), float(obs.gripper), np.ascontiguousarray(obs.items, dtype=np.float64),
                              *self._act_arguments(v, a_g, out))
            return self._act_output(count, a_g, out)
        out = np.empty(O_SIM_ENC + 2 * G)
        a_g = np.ascontiguousarray(self.policies.act(obs), dtype=np.float64)
        if a_g.shape != (G, 2) or not all_finite(a_g):  # what robot_action would refuse
            raise IAGFError(f"the policies' actions must be finite, shape ({G}, 2), got {a_g.tolist()}")
        self._count = self._infer(self._win, self._count, *self._enc, self._P, v, a_g, x, self.posterior, out)
        return self._output(a_g, out)

    # -- the compiled ACT step's pieces, shared with a caller that runs it inside a call of its own
    # (the planar trial's read and decision step, iagf.trial.decide_kernel)

    @property
    def act_compiled(self) -> bool:
        """Whether :meth:`step` runs the policies too in its compiled call
        (:func:`iagf.decision_kernel.act_decide`: planar ACT policies)."""
        return self._act is not None

    def _buffers(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """A step's fresh output buffer (the kernel's ``out``) and a_g (G, 2)."""
        G = len(self.goals)
        return np.empty(O_SIM_ENC + 2 * G), np.empty((G, 2))

    def _act_arguments(self, v: NDArray[np.float64], a_g: NDArray[np.float64], out: NDArray[np.float64]) -> tuple:
        """:func:`iagf.decision_kernel.act_decide`'s arguments after the observation's, for one
        step with the human command v (2,) [m/s] (finite) into the buffers of :meth:`_buffers`."""
        return (*self.policies.kernel_args(), a_g, self._win, self._count, *self._enc, self._P, v, self.posterior,
                out)

    def _act_output(self, count: int, a_g: NDArray[np.float64], out: NDArray[np.float64]) -> DecisionOutput:
        """The :class:`DecisionOutput` of a compiled ACT step that returned ``count`` (its
        refusal, −1, raised here: nothing of the loop's state changed but the policies' ring)."""
        if count < 0:
            raise IAGFError(f"the policies' actions must be finite, shape ({len(self.goals)}, 2), got {a_g.tolist()}")
        self._count = count
        return self._output(a_g, out)

    def _output(self, a_g: NDArray[np.float64], out: NDArray[np.float64]) -> DecisionOutput:
        G = len(self.goals)
        g_star, C, beta = out[:O_A_H].tolist()
        # the vectors as views of this step's own output buffer (each a slice of its own)
        return record(
            DecisionOutput,
            posterior=self.posterior.copy(),
            g_star=int(g_star),
            C=C,
            beta=beta,
            a_h=out[O_A_H:O_A_R],
            a_r=out[O_A_R:O_A_SA],
            a_SA=out[O_A_SA:O_V_R_I],
            a_g=a_g,
            v_r_I=out[O_V_R_I:O_UPDATED],
            sim_enc=out[O_SIM_ENC:O_SIM_ENC + G],
            sim_dir=out[O_SIM_ENC + G:],
            updated=out[O_UPDATED].item() == 1.0,
        )

    def _step_numpy(self, obs: PolicyObservation, v_h: ArrayLike) -> DecisionOutput:
        """:meth:`step` through :func:`infer_and_blend_numpy` (the 3-D path), v_h (D,) [m/s]."""
        D = self.dims
        v = as_vector("v_h", v_h, D)
        G = len(self.goals)
        if obs.items.shape[0] != G:
            raise IAGFError(f"observation has {obs.items.shape[0]} items, the loop has goals {self.goals}")
        if obs.x.shape[0] != D:
            raise IAGFError(f"observation has dimension {obs.x.shape[0]}, the loop dims={D}")
        a_g = np.ascontiguousarray(self.policies.act(obs), dtype=np.float64)
        if a_g.shape != (G, D) or not all_finite(a_g):
            raise IAGFError(f"the policies' actions must be finite, shape ({G}, {D}), got {a_g.tolist()}")
        x = np.array(obs.x, dtype=np.float64)
        win, post = self._win.copy(), self.posterior.copy()  # committed only if the step succeeds
        count, r = infer_and_blend_numpy(win, self._count, self.encoder, self.config, v, a_g, x, post)
        self._win, self._count = win, count
        self.posterior[:] = post
        return DecisionOutput(posterior=post.copy(), a_g=a_g, **r)

    def xd_dot(self, out: DecisionOutput, x: ArrayLike) -> NDArray[np.float64]:
        """ẋ_d = (a_SA − x)/τ [m/s] for the step's end-effector position x (D,)."""
        return (out.a_SA - as_vector("x", x, self.dims)) / self.config.horizon


def make_policies(kind: PolicyKind | str = PolicyKind.ACT, *, config: IAGFConfig = IAGFConfig(),
                  weights_dir: Path | None = None, dims: int = 2) -> GoalPolicies:
    """The policy library of ``kind`` for ``dims`` (ACT loads the packaged weights, ``act`` or
    ``act3``, unless ``weights_dir``)."""
    k = PolicyKind.parse(kind)
    d = check_dims(dims)
    if k is PolicyKind.ACT:
        from iagf.policies.act import ACTPolicies

        return ACTPolicies.load(weights_dir, dims=d)
    from iagf.policies.analytic import AnalyticPolicies

    return AnalyticPolicies(horizon=config.horizon, v_peak=0.8 * config.max_speed, dims=d)


def make_decision(kind: PolicyKind | str = PolicyKind.ACT, *, config: IAGFConfig = IAGFConfig(),
                  weights_dir: Path | None = None, dims: int = 2) -> DecisionLoop:
    """A :class:`DecisionLoop` with the ``kind`` policies and the trained command encoder of
    ``dims`` (2: ``encoder``, 3: ``encoder3``)."""
    policies = make_policies(kind, config=config, weights_dir=weights_dir, dims=dims)
    return DecisionLoop(policies, CommandEncoder.load(weights_dir, dims=check_dims(dims)), config=config)
