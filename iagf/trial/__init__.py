"""One trial, headless: the single pipeline that the browser, the evaluation, the demonstrations
and the study all drive — small pure pieces and a thin stepping shell.

Per 1 ms tick (:meth:`Trial.tick`, :mod:`iagf.trial.shell`)::

    every 1/policy_rate s (decision step):
        a_h = x + τ·v_h;  a_g = π_g(o_t);  P_t(g), g*, C, β;  a_r = Σ P(g)·a_g
        NA:             ẋ_d = v_h                      (raw human input)
        SA, IAGF-SA:    ẋ_d = (a_SA − x)/τ,  a_SA = (1 − β)·a_h + β·a_r
        field (always evaluated, applied in IAGF-SA only):
            IntGF(v_h, v_r,I; C)  ⊕  SinGF(v_h, v_r,S; m(q))  →  mode, d_h
    every tick:
        x_d = a_SA of the last decision step, held (``IAGFConfig.reference``)
        f_c = −K_d·d_h·ẋ (passive) or K_p·d_h·(x_d − x) + D_a·(ẋ_d − ẋ) (active);  0 in NA and SA
        Eq. 1 → operational-space torques → mj_step  (:class:`iagf.sim.arm.SimArm`)

The pieces, each a pure function or frozen record testable in closed form:

* :mod:`~iagf.trial.spec` — :class:`TrialSpec`, what a trial is;
* :mod:`~iagf.trial.reference` — ẋ_d of a decision step and the tick's x_d, ẋ_d;
  :mod:`~iagf.trial.workspace` — the workspace clamp (plane, 3-D volume and reach ball);
* :mod:`~iagf.trial.guidance` — the fields along v_h and THE guidance force f_c of every tick;
* :mod:`~iagf.trial.prompter` — when the participant is asked to switch goal;
* :mod:`~iagf.trial.grasp_judge` — success, wrong item or a miss from a finished grasp;
* :mod:`~iagf.trial.sample` — :class:`TrialSample` (the decision step's record) and :class:`TrialState`;
* :mod:`~iagf.trial.policies` — :func:`load_decision`, the decision loop over the packaged policies;
* :mod:`~iagf.trial.shell` — :class:`Trial`, the shell; :mod:`~iagf.trial.shell_3d` — :class:`Trial3D`.

Choices the paper leaves open, documented here:

* The robot only assists while the human commands: with ‖v_h‖ < ``min_speed`` the reference
  stops (ẋ_d = 0, x_d = x) and the arm holds — in every method. This is also what the input
  lease relies on: a stale or missing input holds the arm.
* x_d is the paper's a_SA, the blended next position x_k + τ·ẋ_d of decision step k, held
  until step k + 1 (``IAGFConfig.reference``, :class:`iagf.config.Reference`: the paper's text
  and the Franka controllers' practice), and ẋ_d the blended velocity; NA holds x_k + τ·v_h. With
  decision period T, Eq. 1 then settles near ẋ ≈ (K·τ + D)/(K·T/2 + D)·ẋ_d in every method; the
  stiffness field adds K_p·d_h to K — agile where the human agrees with the robot — with its
  matched damping D_a (``IAGFConfig.field_damping_ratio``, no overshoot), and the damping field
  adds K_d·d_h to D — sluggish where they disagree — under the controller's speed cap.
* With no human direction (‖v_h‖ < min_speed) no field is defined (d_h needs v_h), f_c = 0.
* v_r,I is the direction of π_{g*}'s action; v_r,S is the paper's sign(Δm)·Δx over consecutive
  decision steps, and, where that is undefined (the arm did not move), the direction of the
  manipulability gradient ∇_x m in the plane.
* Switch prompts: see :mod:`iagf.trial.prompter`.
* Items are where MuJoCo has them now: the policies' observations, the switching lines' goals,
  :attr:`Trial.goal_positions` (the simulated operator's view) and the metrics' final goal (its
  position when the grasp began) follow an item that was nudged — as the paper's camera does.

The 3-D mode beyond the paper (``TrialSpec(dims=3)``) is :class:`Trial3D`: ``Trial(spec)``
builds it, the same shell on 3-vectors (:mod:`iagf.trial.shell_3d`).
"""

from iagf.trial.policies import load_decision
from iagf.trial.sample import TrialSample, TrialState
from iagf.trial.shell import Trial
from iagf.trial.shell_3d import Trial3D
from iagf.trial.spec import TrialSpec

__all__ = ["Trial", "Trial3D", "TrialSample", "TrialSpec", "TrialState", "load_decision"]
