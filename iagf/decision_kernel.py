"""Goal inference and action blending of one decision step, compiled (numba): one call.

:class:`iagf.decision.DecisionLoop` calls :func:`infer_and_blend` once per decision step, after
the policies have given every goal's action a_g. It computes, in one compiled call, exactly
what these functions compute on their validated inputs (the loop's own state is valid by
construction, so the checks they repeat on every call are left out here)::

    a_h = x + τ·v_h,   u_g = (a_g − x)/τ
    if ‖v_h‖ ≥ min_speed:                                          (else the posterior is kept)
        windows ← the newest (v_h, u_g) appended        DecisionLoop's 6-step windows
        sim_enc(g) = cos(E(w_h), E(w_g)),  sim_dir(g) = cos(v_h, u_g), both clipped to [−1, 1]
                                                         iagf.policies.encoder.CommandEncoder
        P_t = update_posterior(P_{t−1}, sim_enc, sim_dir; γ, ε, η)      iagf.inference
    g*, C = confidence(P_t);   a_r = Σ_g P_t(g)·a_g;   β = β(C)      iagf.inference, iagf.blending
    a_SA = (1 − β)·a_h + β·a_r;   v_r,I = (a_{g*} − x)/‖a_{g*} − x‖ (0 when ‖·‖ ≤ 1e-9)

E is the command encoder's MLP ``relu(relu(h W₀ + b₀) W₁ + b₁) W₂ + b₂`` on the window
flattened and divided by the encoder's max_speed. The window buffer holds the human window
first, then the G robot windows, oldest command first; until ``window`` informative steps have
come, the oldest entry fills the front (as the deques of the reference did).

:func:`act_decide` is the planar ACT decision step whole: the ACT policies' one call
(:func:`iagf.policies.act_kernel.act_step`), their temporal ensembling and then
:func:`infer_and_blend`, in one call (what ``DecisionLoop.step`` runs with ACT policies).

Sums run in a fixed order; results agree with the numpy formulation to ~1e-15 (BLAS and
numpy's pairwise sums add in another order; tests/test_perf_decision.py holds them to 1e-12).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from iagf.jit import compiled
from iagf.policies.act_kernel import _linear, act_step

# layout of the constant parameter vector P
P_TAU, P_MIN_SPEED, P_GAMMA, P_SWITCH, P_ETA, P_BETA_MAX, P_BETA_C0, P_ENC_SPEED = range(8)
P_SIZE = 8
# layout of the output vector: then sim_enc (G), sim_dir (G)
O_G_STAR, O_C, O_BETA, O_A_H, O_A_R, O_A_SA, O_V_R_I, O_UPDATED, O_SIM_ENC = 0, 1, 2, 3, 5, 7, 9, 11, 12
#: cosine similarity: vectors shorter than this count as zero (iagf.policies.encoder.cosine)
COS_EPS = 1e-9

_F8_1D = numba.float64[::1]
_F8_2D = numba.float64[:, ::1]
_F8_3D = numba.float64[:, :, ::1]
_SIGNATURE = numba.int64(
    _F8_3D, numba.int64, _F8_2D, _F8_1D, _F8_2D, _F8_1D, _F8_2D, _F8_1D,
    _F8_1D, _F8_1D, _F8_2D, _F8_1D, _F8_1D, _F8_1D,
)


def pack_params(*, horizon, min_speed, gamma, switch_prob, eta, beta_max, beta_C0, encoder_max_speed) -> np.ndarray:
    """The constant parameter vector P of :func:`infer_and_blend` (SI units, ``P_*`` layout)."""
    P = np.zeros(P_SIZE)
    P[P_TAU], P[P_MIN_SPEED] = horizon, min_speed
    P[P_GAMMA], P[P_SWITCH], P[P_ETA] = gamma, switch_prob, eta
    P[P_BETA_MAX], P[P_BETA_C0] = beta_max, beta_C0
    P[P_ENC_SPEED] = encoder_max_speed
    return P


@compiled()
def _cos(a0, a1, na, b0, b1):
    """cos between (a0, a1) of norm na and (b0, b1); 0 where either is ~0 (COS_EPS)."""
    nb = math.sqrt(b0 * b0 + b1 * b1)
    if not (na > COS_EPS and nb > COS_EPS):
        return 0.0
    return (a0 * b0 + a1 * b1) / max(na * nb, COS_EPS * COS_EPS)


@compiled(_SIGNATURE)
def infer_and_blend(win, count, W0, b0, W1, b1, W2, b2, P, v, a_g, x, post, out):
    """One decision step's inference and blending (module docstring); returns the new count.

    win (1+G, n, 2): the command windows [m/s] (human, then each goal's), updated in place;
    count: informative steps so far (how much of the windows is real); W0 (2n, H), b0 (H,),
    W1 (H, H), b1, W2 (H, E), b2: the encoder's layers (input-major); P: :func:`pack_params`;
    v (2,) the human command velocity [m/s]; a_g (G, 2) the goals' actions [m]; x (2,) the
    end-effector position [m]; post (G,) P_{t−1}(g), overwritten with P_t(g); out receives
    g*, C, β, a_h, a_r, a_SA, v_r,I, updated (0/1), sim_enc (G), sim_dir (G) (``O_*``).
    """
    G = a_g.shape[0]
    n = win.shape[1]
    tau = P[P_TAU]
    x0, x1 = x[0], x[1]
    v0, v1 = v[0], v[1]
    out[O_A_H], out[O_A_H + 1] = x0 + tau * v0, x1 + tau * v1
    for g in range(G):
        out[O_SIM_ENC + g] = 0.0
        out[O_SIM_ENC + G + g] = 0.0
    vn = math.sqrt(v0 * v0 + v1 * v1)
    updated = vn >= P[P_MIN_SPEED]
    out[O_UPDATED] = 1.0 if updated else 0.0
    if updated:
        # the windows: shift by one and append (the first informative step fills them)
        for r in range(1 + G):
            if r == 0:
                c0, c1 = v0, v1
            else:
                c0, c1 = (a_g[r - 1, 0] - x0) / tau, (a_g[r - 1, 1] - x1) / tau
            if count == 0:
                for i in range(n):
                    win[r, i, 0], win[r, i, 1] = c0, c1
            else:
                for i in range(n - 1):
                    win[r, i, 0], win[r, i, 1] = win[r, i + 1, 0], win[r, i + 1, 1]
                win[r, n - 1, 0], win[r, n - 1, 1] = c0, c1
        count += 1
        # E on every window (the ACT forward's product: b_j, then + x_i·W_ij in turn), then
        # sim_enc against the human's embedding (row 0)
        H, Ed = W0.shape[1], W2.shape[1]
        h0 = np.empty((1, 2 * n))
        h1 = np.empty((1, H))
        h2 = np.empty((1, H))
        e = np.empty((1 + G, Ed))
        b0_row, b1_row, b2_row = b0.reshape(1, H), b1.reshape(1, H), b2.reshape(1, Ed)
        s_in = P[P_ENC_SPEED]
        for r in range(1 + G):
            for i in range(n):
                for c in range(2):
                    h0[0, 2 * i + c] = win[r, i, c] / s_in
            _linear(h0, W0, b0_row, h1)
            for j in range(H):
                h1[0, j] = max(h1[0, j], 0.0)
            _linear(h1, W1, b1_row, h2)
            for j in range(H):
                h2[0, j] = max(h2[0, j], 0.0)
            _linear(h2, W2, b2_row, e[r:r + 1])
        na = 0.0
        for j in range(Ed):
            na += e[0, j] * e[0, j]
        na = math.sqrt(na)
        for g in range(G):
            nb = 0.0
            ab = 0.0
            for j in range(Ed):
                nb += e[1 + g, j] * e[1 + g, j]
                ab += e[0, j] * e[1 + g, j]
            nb = math.sqrt(nb)
            s = ab / max(na * nb, COS_EPS * COS_EPS) if (na > COS_EPS and nb > COS_EPS) else 0.0
            out[O_SIM_ENC + g] = min(1.0, max(-1.0, s))
            u0, u1 = win[1 + g, n - 1, 0], win[1 + g, n - 1, 1]
            out[O_SIM_ENC + G + g] = min(1.0, max(-1.0, _cos(v0, v1, vn, u0, u1)))
        # the recursive Bayesian update (iagf.inference.update_posterior)
        eps, gam, eta = P[P_SWITCH], P[P_GAMMA], P[P_ETA]
        mx = -np.inf
        for g in range(G):
            p = post[g]
            if eps > 0.0:
                p = (1.0 - eps) * p + eps / G
            lp = (math.log(p) if p > 0.0 else -np.inf) + eta * (
                gam * out[O_SIM_ENC + g] + (1.0 - gam) * out[O_SIM_ENC + G + g])
            post[g] = lp
            if lp > mx:
                mx = lp
        tot = 0.0
        for g in range(G):
            post[g] = math.exp(post[g] - mx)
            tot += post[g]
        for g in range(G):
            post[g] /= tot
    # g*, C = P(g*) − P(second), a_r, β, a_SA, v_r,I
    g_star = 0
    for g in range(1, G):
        if post[g] > post[g_star]:
            g_star = g
    if G == 1:
        C = post[0]
    else:
        second = -np.inf
        for g in range(G):
            if g != g_star and post[g] > second:
                second = post[g]
        C = max(0.0, post[g_star] - second)
    r0 = 0.0
    r1 = 0.0
    for g in range(G):
        r0 += post[g] * a_g[g, 0]
        r1 += post[g] * a_g[g, 1]
    C0 = P[P_BETA_C0]
    beta = P[P_BETA_MAX] * min(1.0, max(0.0, (C - C0) / (1.0 - C0)))
    out[O_G_STAR], out[O_C], out[O_BETA] = g_star, C, beta
    out[O_A_R], out[O_A_R + 1] = r0, r1
    out[O_A_SA] = (1.0 - beta) * out[O_A_H] + beta * r0
    out[O_A_SA + 1] = (1.0 - beta) * out[O_A_H + 1] + beta * r1
    d0, d1 = a_g[g_star, 0] - x0, a_g[g_star, 1] - x1
    dn = math.sqrt(d0 * d0 + d1 * d1)
    if dn > 1e-9:
        out[O_V_R_I], out[O_V_R_I + 1] = d0 / dn, d1 / dn
    else:
        out[O_V_R_I], out[O_V_R_I + 1] = 0.0, 0.0
    return count


@compiled()
def act_decide(x, z, gripper, items, obs_mean, obs_std, action_scale, f, net, heads, ring, ens,
               weight_rows, slots, ages, preds, a_g,
               win, count, W0, b0, W1, b1, W2, b2, P, v, post, out):
    """One planar decision step with the ACT policies, policies to blending, in one call.

    What ``ACTPolicies.act`` then :func:`infer_and_blend` compute, in that order and with the
    same arithmetic: the ensembling ring advances (``ens`` = (head, n) of
    ``TemporalEnsembler.state``, updated in place: head ← (head + 1) mod k, n ← min(n + 1, k)),
    :func:`iagf.policies.act_kernel.act_step` writes this step's chunk into ring slot head and
    gathers the n predictions for this step (the ring slots (head − age) mod k of ages
    n − 1 … 0, oldest first, into ``slots``, ``ages`` and ``preds``), their weighted sum with
    ``weight_rows[n, :n]`` (``TemporalEnsembler.combine``'s (1, n)·(n, G·D) product, as a BLAS
    product too: scipy's, where combine runs numpy's; the same bits where the two libraries pick
    the same kernel, else equal to rounding) gives a_g = x + Σ_i w_i·preds_i (G, 2) [m] into
    ``a_g``, and then, if every a_g is finite, :func:`infer_and_blend` on it. Observation:
    x (2,) [m], z [m], gripper, items (G, 2) [m]; the ACT arguments as :func:`act_step`'s; the
    rest as :func:`infer_and_blend`'s. Returns the new count, or −1 where a_g is not finite (the
    ring advanced, as ``ACTPolicies.act`` leaves it; windows, count and posterior unchanged).
    """
    k = ring.shape[0]
    head = (ens[0] + 1) % k
    n = min(ens[1] + 1, k)
    ens[0], ens[1] = head, n
    for i in range(n):
        ages[i] = n - 1 - i
        slots[i] = (head - ages[i]) % k
    act_step(x, z, gripper, items, obs_mean, obs_std, action_scale, f, net, heads, ring, head,
             slots[:n], ages[:n], preds)
    G, D = a_g.shape
    c = np.dot(weight_rows[n, :n], preds[:n].reshape(n, G * D))
    finite = True
    for g in range(G):
        for j in range(D):
            a_g[g, j] = x[j] + c[g * D + j]
            finite = finite and math.isfinite(a_g[g, j])
    if not finite:
        return -1
    return infer_and_blend(win, count, W0, b0, W1, b1, W2, b2, P, v, a_g, x, post, out)
