"""The ACT forward pass at inference (z = 0), compiled (numba): one call per decision step.

:class:`iagf.policies.act._NumpyACT` stages the shipped weights once (per layer stacks, fused
projections, the constant decoder queries q0) and calls :func:`act_forward`, which runs, for
each goal g, exactly the network of :func:`iagf.policies.act.make_act_net` in eval mode::

    mem = [latent token, proprio token, goal token]            (3, d), positions added
    encoder layer:  mem = LN₁(mem + MHA(mem, mem));  mem = LN₂(mem + FF(mem))
    q = q0 (the first decoder layer's self-attention on the constant learned queries; its
            cross-attention queries q0 W_q + b_q are constant too, staged as qc0)
    decoder layer l:  (l > 0) q = LN₁(q + MHA(q, q));
                      q = LN₂(q + MHA(q, mem));  q = LN₃(q + FF(q))
    û = q W_head + b_head                                        (k, 2) normalised actions

with MHA the multi-head scaled dot-product attention (``heads`` heads of d/heads) followed by
its output projection, FF = W₂ ReLU(W₁ x + b₁) + b₂ and LN the layer norm (ε = 1e-5), in one
compiled call instead of ~50 small array operations (its cost: ``benchmarks.decision``). It
agrees with torch to 1e-5 (tests/test_policies_models.py) and is deterministic.
:func:`act_step` is what ``ACTPolicies.act`` calls once per decision step: the features, the
forward and the ensembling ring's gather, in one call (the planar decision loop runs it inside
its own one call, :func:`iagf.decision_kernel.act_decide`).

Arrays are float64 and C-contiguous; layer stacks have shape (L, G, …).
"""

from __future__ import annotations

import math

import numpy as np

from iagf.jit import compiled

LN_EPS = 1e-5


@compiled()
def _linear(x, W, b, out):
    """out (T, n) = x (T, m) @ W (m, n) + b (1, n): for each element b_j, then + x_ti·W_ij for
    i = 0, 1, … in turn (each product rounded, then the sum). Four rows of W per pass over the
    output row, and two rows of x per pass where T allows (each W row loaded once for both):
    the same additions in the same order, with a quarter of the output's loads and stores and
    half of W's."""
    T, m = x.shape
    n = W.shape[1]
    m4 = m - m % 4
    T2 = T - T % 2
    for t in range(0, T2, 2):  # rows t and t + 1 of x and out
        o = out[t]
        p = out[t + 1]
        for j in range(n):
            o[j] = b[0, j]
            p[j] = b[0, j]
        for i in range(0, m4, 4):
            x0, x1, x2, x3 = x[t, i], x[t, i + 1], x[t, i + 2], x[t, i + 3]
            y0, y1, y2, y3 = x[t + 1, i], x[t + 1, i + 1], x[t + 1, i + 2], x[t + 1, i + 3]
            w0, w1, w2, w3 = W[i], W[i + 1], W[i + 2], W[i + 3]
            for j in range(n):
                a0, a1, a2, a3 = w0[j], w1[j], w2[j], w3[j]
                o[j] = (((o[j] + x0 * a0) + x1 * a1) + x2 * a2) + x3 * a3
                p[j] = (((p[j] + y0 * a0) + y1 * a1) + y2 * a2) + y3 * a3
        for i in range(m4, m):
            xi, yi = x[t, i], x[t + 1, i]
            wi = W[i]
            for j in range(n):
                o[j] += xi * wi[j]
                p[j] += yi * wi[j]
    for t in range(T2, T):  # the last row of an odd T
        o = out[t]
        for j in range(n):
            o[j] = b[0, j]
        for i in range(0, m4, 4):
            x0, x1, x2, x3 = x[t, i], x[t, i + 1], x[t, i + 2], x[t, i + 3]
            w0, w1, w2, w3 = W[i], W[i + 1], W[i + 2], W[i + 3]
            for j in range(n):
                o[j] = (((o[j] + x0 * w0[j]) + x1 * w1[j]) + x2 * w2[j]) + x3 * w3[j]
        for i in range(m4, m):
            xi = x[t, i]
            wi = W[i]
            for j in range(n):
                o[j] += xi * wi[j]


@compiled()
def _add_layernorm(x, y, w, b):
    """x ← LN(x + y) · w + b, row-wise (w, b: (1, d))."""
    T, d = x.shape
    for t in range(T):
        s = 0.0
        for j in range(d):
            x[t, j] += y[t, j]
            s += x[t, j]
        mean = s / d
        v = 0.0
        for j in range(d):
            c = x[t, j] - mean
            v += c * c
        inv = 1.0 / math.sqrt(v / d + LN_EPS)
        for j in range(d):
            x[t, j] = (x[t, j] - mean) * inv * w[0, j] + b[0, j]


@compiled()
def _attention(q, qo, k, ko, v, vo, heads, dh, out):
    """out (Tq, heads·dh): per head h, softmax(q_h k_hᵀ / √dh) v_h, with q_h the columns
    qo + h·dh … of q (Tq, ·), k_h and v_h likewise of k, v (Tk, ·)."""
    Tq = q.shape[0]
    Tk = k.shape[0]
    scale = 1.0 / math.sqrt(dh)
    s = np.empty(Tk)
    for h in range(heads):
        c = h * dh
        for t in range(Tq):
            mx = -np.inf
            for u in range(Tk):
                a = 0.0
                for j in range(dh):
                    a += q[t, qo + c + j] * k[u, ko + c + j]
                a *= scale
                s[u] = a
                if a > mx:
                    mx = a
            tot = 0.0
            for u in range(Tk):
                s[u] = math.exp(s[u] - mx)
                tot += s[u]
            for j in range(dh):
                a = 0.0
                for u in range(Tk):
                    a += s[u] * v[u, vo + c + j]
                out[t, c + j] = a / tot


@compiled()
def _feed_forward(x, W1, b1, W2, b2, hid, out):
    _linear(x, W1, b1, hid)
    for t in range(hid.shape[0]):
        for j in range(hid.shape[1]):
            if hid[t, j] < 0.0:
                hid[t, j] = 0.0
    _linear(hid, W2, b2, out)


@compiled()
def cross_queries(q0, c_Wq, c_bq, qc0):
    """qc0[g] (k, d) = q0[g] c_Wq[0, g] + c_bq[0, g]: the first decoder layer's cross-attention
    queries, constant because its input is the constant q0 (the products :func:`act_forward`
    would compute, by the same :func:`_linear`); zeros without a decoder layer."""
    if c_Wq.shape[0] == 0:
        qc0[:] = 0.0
        return
    for g in range(q0.shape[0]):
        _linear(q0[g], c_Wq[0, g], c_bq[0, g], qc0[g])


@compiled()
def act_forward(f, W_in, b_in, latent_tok, q0, qc0,
                 e_Wqkv, e_bqkv, e_Wo, e_bo, e_n1w, e_n1b, e_W1, e_b1, e_W2, e_b2, e_n2w, e_n2b,
                 s_Wqkv, s_bqkv, s_Wo, s_bo, d_n1w, d_n1b,
                 c_Wq, c_bq, c_Wkv, c_bkv, c_Wo, c_bo, d_n2w, d_n2b,
                 d_W1, d_b1, d_W2, d_b2, d_n3w, d_n3b,
                 head_W, head_b, heads, out):
    """û (G, k, 2) into ``out`` for normalised features f (G, 8) (module docstring); qc0 (G,
    k, d): the first decoder layer's cross-attention queries of the constant q0
    (:func:`cross_queries`)."""
    G = f.shape[0]
    k, d = q0.shape[1], q0.shape[2]
    dh = d // heads
    Le, Ld = e_Wqkv.shape[0], c_Wq.shape[0]
    ff = e_W1.shape[3] if Le > 0 else d_W1.shape[3]
    T = 3
    mem = np.empty((T, d))
    tok = np.empty((1, 2 * d))
    qkv_m = np.empty((T, 3 * d))
    att_m = np.empty((T, d))
    o_m = np.empty((T, d))
    hid_m = np.empty((T, ff))
    q = np.empty((k, d))
    qkv_q = np.empty((k, 3 * d))
    qc = np.empty((k, d))
    kv = np.empty((T, 2 * d))
    att_q = np.empty((k, d))
    o_q = np.empty((k, d))
    hid_q = np.empty((k, ff))
    for g in range(G):
        # tokens: the latent (z = 0: its bias), then proprio and goal from one product
        _linear(f[g:g + 1], W_in[g], b_in[g], tok)
        for j in range(d):
            mem[0, j] = latent_tok[g, 0, j]
            mem[1, j] = tok[0, j]
            mem[2, j] = tok[0, d + j]
        for l in range(Le):
            _linear(mem, e_Wqkv[l, g], e_bqkv[l, g], qkv_m)
            _attention(qkv_m, 0, qkv_m, d, qkv_m, 2 * d, heads, dh, att_m)
            _linear(att_m, e_Wo[l, g], e_bo[l, g], o_m)
            _add_layernorm(mem, o_m, e_n1w[l, g], e_n1b[l, g])
            _feed_forward(mem, e_W1[l, g], e_b1[l, g], e_W2[l, g], e_b2[l, g], hid_m, o_m)
            _add_layernorm(mem, o_m, e_n2w[l, g], e_n2b[l, g])
        for t in range(k):
            for j in range(d):
                q[t, j] = q0[g, t, j]
        for l in range(Ld):
            if l > 0:
                _linear(q, s_Wqkv[l, g], s_bqkv[l, g], qkv_q)
                _attention(qkv_q, 0, qkv_q, d, qkv_q, 2 * d, heads, dh, att_q)
                _linear(att_q, s_Wo[l, g], s_bo[l, g], o_q)
                _add_layernorm(q, o_q, d_n1w[l, g], d_n1b[l, g])
            _linear(mem, c_Wkv[l, g], c_bkv[l, g], kv)
            if l > 0:
                _linear(q, c_Wq[l, g], c_bq[l, g], qc)
                _attention(qc, 0, kv, 0, kv, d, heads, dh, att_q)
            else:  # q is still q0: its queries are constant
                _attention(qc0[g], 0, kv, 0, kv, d, heads, dh, att_q)
            _linear(att_q, c_Wo[l, g], c_bo[l, g], o_q)
            _add_layernorm(q, o_q, d_n2w[l, g], d_n2b[l, g])
            _feed_forward(q, d_W1[l, g], d_b1[l, g], d_W2[l, g], d_b2[l, g], hid_q, o_q)
            _add_layernorm(q, o_q, d_n3w[l, g], d_n3b[l, g])
        _linear(q, head_W[g], head_b[g], out[g])


@compiled()
def act_step(x, z, gripper, items, obs_mean, obs_std, action_scale, f, net, heads, ring, slot,
             slots, ages, preds):
    """One decision step of the policy library up to its ensembling, in one call: the
    normalised features f (G, F) of the observation (x (D,) [m], z [m], gripper, items (G, D)
    [m]; :func:`iagf.policies.act.observation_features`, then (f − mean)/std), the forward
    :func:`act_forward` (``net``: its weight arguments, ``heads``) into the ring slot ``slot``
    (ring (k, G, k, D)) scaled by ``action_scale`` [m] — the chunk u_{t+j} — and, for the n =
    len(slots) chunks present, each one's prediction for this step, preds[i] = ring[slots[i], :,
    ages[i]] (oldest first, preds (≥ n, G, D)). The same arithmetic, element for element, as
    ``ACTPolicies.chunk`` and ``TemporalEnsembler.push`` before their weighted sum."""
    G, D = items.shape
    F = f.shape[1]
    for g in range(G):  # observation_features' layout: [x, z (planar only), gripper, p_g, p_g − x]
        for j in range(D):
            f[g, j] = x[j]
        if D == 2:
            f[g, 2] = z
        f[g, 3] = gripper
        for j in range(D):
            f[g, 4 + j] = items[g, j]
            f[g, 4 + D + j] = items[g, j] - x[j]
        for j in range(F):
            f[g, j] = (f[g, j] - obs_mean[j]) / obs_std[j]
    chunk = ring[slot]
    act_forward(f, *net, heads, chunk)
    for g in range(G):
        for t in range(chunk.shape[1]):
            for j in range(D):
                chunk[g, t, j] *= action_scale
    for i in range(slots.shape[0]):
        for g in range(G):
            for j in range(D):
                preds[i, g, j] = ring[slots[i], g, ages[i], j]
