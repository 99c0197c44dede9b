"""The planar ACT trial's decision step from the arm's state, compiled (numba): one call.

:meth:`iagf.trial.Trial._decide` reads the arm (:func:`iagf.sim.arm.read_for_decision`: the
kinematics brought up to date, x, ẋ, z, m(q) and the items' plane positions) and hands that
observation to the decision loop (:func:`iagf.decision_kernel.act_decide`: the ACT policies,
their ensembling, inference and blending). :func:`read_and_decide` is the two in one call, on
the read's own output array: the same floats as ``SimArm.decision_read`` then
``DecisionLoop.step`` (tests/test_perf_decision.py), one dispatch and no Python between them.
:func:`decide_and_guide`, what the trial calls, goes on in the same call with what the step
makes of the loop's output (:func:`iagf.trial.guide_kernel.guide`: ẋ_d, the reference, the
fields and the gains).
"""

from __future__ import annotations

from iagf.decision_kernel import act_decide
from iagf.jit import compiled
from iagf.sim.arm import read_for_decision
from iagf.trial.guide_kernel import guide


@compiled()
def read_and_decide(fns, m, d, site, jac, qvel, site_pos, xpos, rows, read, sync, gripper,
                    obs_mean, obs_std, action_scale, f, net, heads, ring, ens, weight_rows, slots, ages, preds,
                    a_g, win, count, W0, b0, W1, b1, W2, b2, P, v, post, out):
    """:func:`read_for_decision` (its arguments, up to ``sync``, into ``read`` (6 + 2·G,)), then
    :func:`act_decide` on what it read — x = read[3:5] [m], z = read[5] [m], the gripper opening
    ``gripper`` and the G items' plane positions read[6:] as (G, 2) [m] — with the rest of the
    arguments (``DecisionLoop._act_arguments``). Returns act_decide's count (−1: a_g not finite)."""
    read_for_decision(fns, m, d, site, jac, qvel, site_pos, xpos, rows, read, sync)
    G = rows.shape[0]
    return act_decide(read[3:5], read[5], gripper, read[6:6 + 2 * G].reshape((G, 2)), obs_mean, obs_std,
                      action_scale, f, net, heads, ring, ens, weight_rows, slots, ages, preds, a_g,
                      win, count, W0, b0, W1, b1, W2, b2, P, v, post, out)


@compiled()
def decide_and_guide(fns, m, d, site, jac, qvel, site_pos, xpos, rows, read, sync, gripper,
                     obs_mean, obs_std, action_scale, f, net, heads, ring, ens, weight_rows, slots, ages, preds,
                     a_g, win, count, W0, b0, W1, b1, W2, b2, P, v, post, out,
                     guide_params, grasping, m_prev, xp0, xp1, guided):
    """:func:`read_and_decide` (its arguments, up to ``out``), then, where the loop's step
    succeeded, :func:`iagf.trial.guide_kernel.guide` on what it read (x = read[3:5] [m],
    m(q) = read[0]) and gave (``out``), with the command v [m/s], ``grasping`` (a grasp
    running), the previous decision step's m(q) and x = (xp0, xp1) [m] and the parameter
    vector ``guide_params``, into ``guided``. Returns read_and_decide's count (−1: a_g not
    finite, ``guided`` not written)."""
    count = read_and_decide(fns, m, d, site, jac, qvel, site_pos, xpos, rows, read, sync, gripper,
                            obs_mean, obs_std, action_scale, f, net, heads, ring, ens, weight_rows, slots,
                            ages, preds, a_g, win, count, W0, b0, W1, b1, W2, b2, P, v, post, out)
    if count >= 0:
        guide(guide_params, read[3], read[4], read[0], v[0], v[1], grasping, out, m_prev, xp0, xp1, guided)
    return count
