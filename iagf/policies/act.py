"""ACT policies π_g (Zhao et al. 2023, "Action Chunking with Transformers"), one per goal.

Paper, Sec. "Robot Decision": ``π_g : o_t ↦ a_{g,t}``, trained by imitation on demonstrations.
Each π_g is a small transformer encoder–decoder that, from the observation o_t, predicts a chunk
of the next k actions; at run time the chunks are combined by ACT's temporal ensembling.

Observation (standing in for the paper's RGB camera, see :mod:`iagf.policies.observation`):
for goal g the feature vector ``f = [x, z, gripper, p_g, p_g − x]`` (8 values, [m] and [0, 1]),
normalised by the training set's mean and standard deviation.

Action. The paper's action is the next end-effector position ``a_{t} = x_{t} + τ·v_{t}`` (the
robot-state format; τ = ``IAGFConfig.horizon``). The chunk is predicted relative to the
end-effector position at each future step, ``u_{t+j} = a_{t+j} − x_{t+j}`` [m], j = 0…k−1,
divided by ``action_scale = τ·max_speed``. Anchoring each action at its own step (rather than at
x_t) keeps temporal ensembling meaningful under shared control, where the human may move the arm
off the path π_g predicted: ``a_{g,t} = x_t + Σ_i w_i u_t^{(t−i)} / Σ_i w_i``.

Temporal ensembling (ACT, Sec. IV-B): every step predicts a chunk; the action for step t
averages the predictions for t made at the last k steps with weights ``w_i = exp(−m·i)``,
i = 0 for the oldest prediction (ACT's convention; m = ``ensemble_m``).

Architecture (per goal; the three goals' weights are stacked along a leading axis G so that all
policies run as one batched forward — mathematically they are independent networks):

- encoder tokens: [latent z, proprio ``[x, z, gripper]``, goal ``[p_g, p_g − x]``] + learned
  positions → ``enc_layers`` post-norm transformer encoder layers (width ``d``, ``heads``
  heads, feed-forward ``ff``);
- decoder: k learned queries → ``dec_layers`` post-norm decoder layers (self-attention,
  cross-attention to the encoder memory, feed-forward) → linear head to (k, 2);
- CVAE (training only): a one-layer encoder over [CLS, observation, action chunk] gives
  q(z | o, u) = N(μ, σ²); training minimises ``L1(û, u) + kl_weight · KL(q ‖ N(0, I))``.
  At inference z = 0 (the prior mean), as in ACT.

Inference runs in numpy (:class:`ACTPolicies`), mirroring :class:`ACTNet`'s forward exactly
(tests check both agree), because torch's per-call overhead exceeds the decision step's budget.

3-D mode (``ACTHyper.dims = 3``, weights ``act3``): x is the TCP position (x, y, z)
and p_g the item's 3-D goal (pre-grasp) point, so the features are ``[x(3), gripper, p_g(3),
p_g − x(3)]`` (10 values; the proprio token ``[x, gripper]``, the goal token ``[p_g, p_g − x]``)
and the actions u are 3-D, (k, 3) per chunk. Same architecture and ensembling otherwise.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from iagf.errors import IAGFError, ModelFormatError
from iagf.policies.observation import PolicyObservation
from iagf.policies.store import RETRAIN_HINT, default_weights_dir, load_weights, weights_name

OBS_DIM = 8  # planar: [x(2), z, gripper, p_g(2), p_g - x(2)]
PROPRIO = slice(0, 4)  # planar [x(2), z, gripper]; 3-D [x(3), gripper]
GOAL = slice(4, 8)  # planar
ACTION_DIM = 2  # planar
WEIGHTS_NAME = "act"


def obs_dim(dims: int) -> int:
    """Length of the feature vector: 8 (planar) or 10 (3-D) = 4 + 2·dims."""
    return 4 + 2 * dims


def goal_slice(dims: int) -> slice:
    """The goal token's features ``[p_g, p_g − x]`` in the feature vector."""
    return slice(4, 4 + 2 * dims)


@dataclass(frozen=True)
class ACTHyper:
    """Sizes of one ACT policy (all goals share them)."""

    d: int = 32
    heads: int = 4
    ff: int = 64
    enc_layers: int = 1
    dec_layers: int = 1
    chunk: int = 8
    latent: int = 4
    dims: int = 2  # D of positions and actions: 2 planar, 3 in the 3-D mode (absent in planar metadata: 2)

    def __post_init__(self) -> None:
        for name, v in asdict(self).items():
            if not isinstance(v, int) or v < 1:
                raise IAGFError(f"ACTHyper.{name} must be a positive integer, got {v!r}")
        if self.dims not in (2, 3):
            raise IAGFError(f"ACTHyper.dims must be 2 or 3, got {self.dims!r}")
        if self.d % self.heads:
            raise IAGFError(f"ACTHyper.d={self.d} must be divisible by heads={self.heads}")


def observation_features(obs: PolicyObservation) -> NDArray[np.float64]:
    """Per-goal feature matrix: planar (G, 8) ``[x, z, gripper, p_g, p_g − x]``, 3-D (G, 10)
    ``[x, gripper, p_g, p_g − x]`` (see module doc)."""
    G, D = obs.items.shape
    if D == 2:
        f = np.empty((G, OBS_DIM))
        f[:, 0:2] = obs.x
        f[:, 2] = obs.z
        f[:, 3] = obs.gripper
        f[:, 4:6] = obs.items
        f[:, 6:8] = obs.items - obs.x
        return f
    f = np.empty((G, obs_dim(D)))
    f[:, 0:3] = obs.x
    f[:, 3] = obs.gripper
    f[:, 4:7] = obs.items
    f[:, 7:10] = obs.items - obs.x
    return f


# --------------------------------------------------------------------------------------------
# Shapes of every tensor (shared by the torch model, the numpy runtime and the loader).


def _linear_shapes(prefix: str, G: int, i: int, o: int) -> dict[str, tuple[int, ...]]:
    return {f"{prefix}.weight": (G, i, o), f"{prefix}.bias": (G, 1, o)}


def _norm_shapes(prefix: str, G: int, d: int) -> dict[str, tuple[int, ...]]:
    return {f"{prefix}.weight": (G, 1, d), f"{prefix}.bias": (G, 1, d)}


def _attn_shapes(prefix: str, G: int, d: int) -> dict[str, tuple[int, ...]]:
    s: dict[str, tuple[int, ...]] = {}
    for n in ("q", "k", "v", "o"):
        s |= _linear_shapes(f"{prefix}.{n}", G, d, d)
    return s


def _enc_layer_shapes(prefix: str, G: int, h: ACTHyper) -> dict[str, tuple[int, ...]]:
    return (
        _attn_shapes(f"{prefix}.attn", G, h.d)
        | _norm_shapes(f"{prefix}.norm1", G, h.d)
        | _linear_shapes(f"{prefix}.ff1", G, h.d, h.ff)
        | _linear_shapes(f"{prefix}.ff2", G, h.ff, h.d)
        | _norm_shapes(f"{prefix}.norm2", G, h.d)
    )


def _dec_layer_shapes(prefix: str, G: int, h: ACTHyper) -> dict[str, tuple[int, ...]]:
    return (
        _attn_shapes(f"{prefix}.self_attn", G, h.d)
        | _norm_shapes(f"{prefix}.norm1", G, h.d)
        | _attn_shapes(f"{prefix}.cross_attn", G, h.d)
        | _norm_shapes(f"{prefix}.norm2", G, h.d)
        | _linear_shapes(f"{prefix}.ff1", G, h.d, h.ff)
        | _linear_shapes(f"{prefix}.ff2", G, h.ff, h.d)
        | _norm_shapes(f"{prefix}.norm3", G, h.d)
    )


def inference_shapes(G: int, h: ACTHyper) -> dict[str, tuple[int, ...]]:
    """Shapes of the tensors the policy needs at run time (the CVAE encoder is not shipped)."""
    s: dict[str, tuple[int, ...]] = {}
    s |= _linear_shapes("latent_in", G, h.latent, h.d)
    s |= _linear_shapes("proprio_in", G, 4, h.d)
    s |= _linear_shapes("goal_in", G, 2 * h.dims, h.d)
    s["enc_pos"] = (G, 3, h.d)
    for i in range(h.enc_layers):
        s |= _enc_layer_shapes(f"enc.{i}", G, h)
    s["queries"] = (G, h.chunk, h.d)
    for i in range(h.dec_layers):
        s |= _dec_layer_shapes(f"dec.{i}", G, h)
    s |= _linear_shapes("head", G, h.d, h.dims)
    return s


def cvae_shapes(G: int, h: ACTHyper) -> dict[str, tuple[int, ...]]:
    """Shapes of the training-only CVAE posterior encoder."""
    s: dict[str, tuple[int, ...]] = {"cvae.cls": (G, 1, h.d), "cvae.pos": (G, 2 + h.chunk, h.d)}
    s |= _linear_shapes("cvae.obs_in", G, obs_dim(h.dims), h.d)
    s |= _linear_shapes("cvae.act_in", G, h.dims, h.d)
    s |= _enc_layer_shapes("cvae.layer", G, h)
    s |= _linear_shapes("cvae.out", G, h.d, 2 * h.latent)
    return s


# --------------------------------------------------------------------------------------------
# The torch model (training).


def _torch_modules():  # torch imported lazily: inference does not need it
    import torch
    from torch import nn

    class ACTNet(nn.Module):
        """G stacked ACT networks (see module docstring). Parameters are named as in
        :func:`inference_shapes` / :func:`cvae_shapes`."""

        def __init__(self, G: int, hyper: ACTHyper, seed: int = 0) -> None:
            super().__init__()
            self.G, self.h = G, hyper
            gen = torch.Generator().manual_seed(seed)
            shapes = inference_shapes(G, hyper) | cvae_shapes(G, hyper)
            self.params = nn.ParameterDict()
            for name, shape in shapes.items():
                key = name.replace(".", "__")
                if name.endswith("norm1.weight") or name.endswith("norm2.weight") or name.endswith(
                    "norm3.weight"
                ):
                    t = torch.ones(shape)
                elif name.endswith(".bias"):
                    t = torch.zeros(shape)
                elif name.endswith(".weight"):
                    bound = 1.0 / math.sqrt(shape[1])
                    t = (torch.rand(shape, generator=gen) * 2 - 1) * bound
                else:  # embeddings
                    t = torch.randn(shape, generator=gen) * 0.1
                self.params[key] = nn.Parameter(t)

        def p(self, name: str):
            return self.params[name.replace(".", "__")]

        def lin(self, name: str, x):
            G, B, T, i = x.shape
            y = torch.baddbmm(self.p(f"{name}.bias"), x.reshape(G, B * T, i), self.p(f"{name}.weight"))
            return y.reshape(G, B, T, -1)

        def norm(self, name: str, x):
            mu = x.mean(dim=-1, keepdim=True)
            var = ((x - mu) ** 2).mean(dim=-1, keepdim=True)
            w = self.p(f"{name}.weight")[:, :, None, :]
            b = self.p(f"{name}.bias")[:, :, None, :]
            return (x - mu) / torch.sqrt(var + 1e-5) * w + b

        def attn(self, name: str, q_in, kv_in):
            G, B, Tq, d = q_in.shape
            Tk = kv_in.shape[2]
            H = self.h.heads
            dh = d // H
            q = self.lin(f"{name}.q", q_in).reshape(G, B, Tq, H, dh).transpose(2, 3)
            k = self.lin(f"{name}.k", kv_in).reshape(G, B, Tk, H, dh).transpose(2, 3)
            v = self.lin(f"{name}.v", kv_in).reshape(G, B, Tk, H, dh).transpose(2, 3)
            w = torch.softmax(q @ k.transpose(-1, -2) / math.sqrt(dh), dim=-1)
            o = (w @ v).transpose(2, 3).reshape(G, B, Tq, d)
            return self.lin(f"{name}.o", o)

        def enc_layer(self, name: str, x):
            x = self.norm(f"{name}.norm1", x + self.attn(f"{name}.attn", x, x))
            ff = self.lin(f"{name}.ff2", torch.relu(self.lin(f"{name}.ff1", x)))
            return self.norm(f"{name}.norm2", x + ff)

        def dec_layer(self, name: str, q, mem):
            q = self.norm(f"{name}.norm1", q + self.attn(f"{name}.self_attn", q, q))
            q = self.norm(f"{name}.norm2", q + self.attn(f"{name}.cross_attn", q, mem))
            ff = self.lin(f"{name}.ff2", torch.relu(self.lin(f"{name}.ff1", q)))
            return self.norm(f"{name}.norm3", q + ff)

        def posterior(self, f, u):
            """q(z | o, u): f (G, B, F) normalised features, u (G, B, k, D) → (μ, log σ²)."""
            G, B = f.shape[:2]
            tokens = torch.cat(
                [
                    self.p("cvae.cls")[:, None].expand(G, B, 1, self.h.d),
                    self.lin("cvae.obs_in", f[:, :, None, :]),
                    self.lin("cvae.act_in", u),
                ],
                dim=2,
            ) + self.p("cvae.pos")[:, None]
            out = self.lin("cvae.out", self.enc_layer("cvae.layer", tokens)[:, :, :1])[:, :, 0]
            return out[..., : self.h.latent], out[..., self.h.latent :]

        def forward(self, f, z):
            """f (G, B, F) normalised features, z (G, B, latent) → û (G, B, k, D) normalised
            (F = 8, D = 2 planar; F = 10, D = 3 in 3-D)."""
            G, B = f.shape[:2]
            tokens = torch.cat(
                [
                    self.lin("latent_in", z[:, :, None, :]),
                    self.lin("proprio_in", f[:, :, None, PROPRIO]),
                    self.lin("goal_in", f[:, :, None, goal_slice(self.h.dims)]),
                ],
                dim=2,
            ) + self.p("enc_pos")[:, None]
            mem = tokens
            for i in range(self.h.enc_layers):
                mem = self.enc_layer(f"enc.{i}", mem)
            q = self.p("queries")[:, None].expand(G, B, self.h.chunk, self.h.d)
            for i in range(self.h.dec_layers):
                q = self.dec_layer(f"dec.{i}", q, mem)
            return self.lin("head", q)

        def inference_state(self) -> dict[str, Any]:
            names = inference_shapes(self.G, self.h)
            return {n: self.p(n).detach().clone() for n in names}

    return ACTNet


def make_act_net(G: int, hyper: ACTHyper, seed: int = 0):
    """A fresh torch :class:`ACTNet` for G goals (training)."""
    return _torch_modules()(G, hyper, seed)


# --------------------------------------------------------------------------------------------
# The numpy runtime (inference).


def _softmax(x: NDArray) -> NDArray:
    # the reductions as ufunc.reduce: ndarray.max / .sum add their method overhead on these shapes
    e = np.exp(x - np.maximum.reduce(x, axis=-1, keepdims=True))
    return e / np.add.reduce(e, axis=-1, keepdims=True)


def _narrowed(a: NDArray[np.float64]) -> NDArray:
    """``a`` as float32 where that keeps every value (float32 → float64 is exact, so a kernel
    reading it computes what it computes on ``a``), else ``a``; C-contiguous."""
    a32 = a.astype(np.float32)
    return a32 if np.array_equal(a32.astype(np.float64), a) else a


class _NumpyACT:
    """Batched forward of G ACT networks at z = 0 for one observation each: f (G, F) → (G, k, D)
    (F = 8, D = 2 planar; F = 10, D = 3 in 3-D).

    The forward runs in one compiled call (:func:`iagf.policies.act_kernel.act_forward`) on
    weights staged at load time (mathematically the same network):

    * the first decoder layer's self-attention acts on the constant learned queries only, so its
      output q0 is a constant (computed here with numpy), and so are its cross-attention
      queries q0 W_q + b_q (qc0, by the kernel's own product:
      :func:`iagf.policies.act_kernel.cross_queries`);
    * the proprio and goal tokens come from one product with a block-diagonal weight (the zero
      blocks add exact zeros), their biases and positions summed into one;
    * each self-attention's q, k, v projections are one product with the three weights side by
      side, and the cross-attention's k, v likewise.
    """

    def __init__(self, w: dict[str, NDArray], hyper: ACTHyper) -> None:
        self.w = {k: v.astype(np.float64) for k, v in w.items()}
        self.h = hyper
        w = self.w
        G = w["queries"].shape[0]
        self.G = G
        d, H = hyper.d, hyper.heads
        self.dh = d // H
        self.scale = 1.0 / math.sqrt(self.dh)
        # Constant latent token (z = 0 → bias only) plus its position.
        self.latent_tok = w["latent_in.bias"] + w["enc_pos"][:, 0:1]
        self.F = obs_dim(hyper.dims)
        W_in = np.zeros((G, self.F, 2 * d))
        W_in[:, PROPRIO, :d] = w["proprio_in.weight"]
        W_in[:, goal_slice(hyper.dims), d:] = w["goal_in.weight"]
        self.W_in = W_in
        self.b_in = np.concatenate([w["proprio_in.bias"] + w["enc_pos"][:, 1:2],
                                    w["goal_in.bias"] + w["enc_pos"][:, 2:3]], axis=2)
        self.fused: dict[str, tuple[NDArray, NDArray]] = {}
        attn = [(f"enc.{i}.attn", "qkv") for i in range(hyper.enc_layers)]
        attn += [(f"dec.{i}.self_attn", "qkv") for i in range(hyper.dec_layers)]
        attn += [(f"dec.{i}.cross_attn", "kv") for i in range(hyper.dec_layers)]
        for name, parts in attn:
            self.fused[name] = (np.concatenate([w[f"{name}.{c}.weight"] for c in parts], axis=2),
                                np.concatenate([w[f"{name}.{c}.bias"] for c in parts], axis=2))
        q = w["queries"]
        self.q0 = self._norm("dec.0.norm1", q + self._self_attn("dec.0.self_attn", q))
        self._args = self._stage()
        # read-only: one network may serve every trial of a process (:func:`_cached_net`)
        for a in (*w.values(), self.latent_tok, self.W_in, self.b_in, self.q0,
                  *(m for pair in self.fused.values() for m in pair), *self._args):
            a.flags.writeable = False
        from iagf.policies.act_kernel import act_forward

        self._forward = act_forward
        self(np.zeros((G, self.F)))  # compiled (or loaded from the cache) now, not in a decision

    def _stage(self) -> tuple[NDArray, ...]:
        """The arguments of :func:`iagf.policies.act_kernel.act_forward` before ``heads``:
        C-contiguous, each layer's weights stacked (L, G, …); float32 where every value is a
        float32 (the shipped weights' own matrices: the kernel reads them into float64, the same
        products, half the bytes to fetch per decision step), else float64 (the staged sums,
        q0 and qc0)."""
        w, h, fused = self.w, self.h, self.fused

        def stack(arrays: list[NDArray]) -> NDArray:
            return np.ascontiguousarray(np.stack(arrays)) if arrays else np.zeros((0, self.G, 1, 1))

        def params(layers: list[str], parts: tuple[str, ...]) -> list[NDArray]:
            return [stack([w[f"{n}.{part}"] for n in layers]) for part in parts]

        def projections(layers: list[str]) -> list[NDArray]:  # the fused (W, b) of each layer
            return [stack([fused[n][i] for n in layers]) for i in (0, 1)]

        enc = [f"enc.{i}" for i in range(h.enc_layers)]
        dec = [f"dec.{i}" for i in range(h.dec_layers)]
        e = projections([f"{n}.attn" for n in enc]) + params(enc, (
            "attn.o.weight", "attn.o.bias", "norm1.weight", "norm1.bias", "ff1.weight", "ff1.bias",
            "ff2.weight", "ff2.bias", "norm2.weight", "norm2.bias"))
        d = projections([f"{n}.self_attn" for n in dec]) + params(dec, (
            "self_attn.o.weight", "self_attn.o.bias", "norm1.weight", "norm1.bias",
            "cross_attn.q.weight", "cross_attn.q.bias"))
        d += projections([f"{n}.cross_attn" for n in dec]) + params(dec, (
            "cross_attn.o.weight", "cross_attn.o.bias", "norm2.weight", "norm2.bias",
            "ff1.weight", "ff1.bias", "ff2.weight", "ff2.bias", "norm3.weight", "norm3.bias"))
        c = np.ascontiguousarray
        from iagf.policies.act_kernel import cross_queries

        q0 = c(self.q0)
        c_Wq, c_bq = params(dec, ("cross_attn.q.weight", "cross_attn.q.bias"))  # as in d
        qc0 = np.empty(q0.shape)
        cross_queries(q0, c_Wq, c_bq, qc0)
        return tuple(_narrowed(a) for a in (c(self.W_in), c(self.b_in), c(self.latent_tok), q0, qc0, *e, *d,
                                            c(w["head.weight"]), c(w["head.bias"])))

    def _lin(self, name: str, x: NDArray) -> NDArray:
        return x @ self.w[f"{name}.weight"] + self.w[f"{name}.bias"]

    def _norm(self, name: str, x: NDArray) -> NDArray:
        # LayerNorm; the means as ndarray.mean computes them (a sum, then / n), in fewer calls
        c = x - np.add.reduce(x, axis=-1, keepdims=True) / x.shape[-1]
        var = np.add.reduce(c * c, axis=-1, keepdims=True) / x.shape[-1]
        return c / np.sqrt(var + 1e-5) * self.w[f"{name}.weight"] + self.w[f"{name}.bias"]

    def _mix(self, name: str, q: NDArray, k: NDArray, v: NDArray) -> NDArray:
        """Scaled dot-product attention of heads q (G, H, Tq, dh), kᵀ (G, H, dh, Tk), v, then
        the output projection: (G, Tq, d)."""
        G, _, Tq, _ = q.shape
        a = _softmax((q @ k) * self.scale)
        return self._lin(f"{name}.o", (a @ v).transpose(0, 2, 1, 3).reshape(G, Tq, self.h.d))

    def _self_attn(self, name: str, x: NDArray) -> NDArray:
        G, T, _ = x.shape
        W, b = self.fused[name]
        qkv = (x @ W + b).reshape(G, T, 3, self.h.heads, self.dh)
        return self._mix(name, qkv[:, :, 0].transpose(0, 2, 1, 3), qkv[:, :, 1].transpose(0, 2, 3, 1),
                         qkv[:, :, 2].transpose(0, 2, 1, 3))

    def __call__(self, f: NDArray) -> NDArray:
        """û (G, k, D) normalised actions for the normalised features f (G, F)."""
        if f.shape != (self.G, self.F):
            raise IAGFError(f"features must have shape ({self.G}, {self.F}), got {f.shape}")
        out = np.empty((self.G, self.h.chunk, self.h.dims))
        self._forward(np.ascontiguousarray(f, dtype=np.float64), *self._args, self.h.heads, out)
        return out


class TemporalEnsembler:
    """ACT's temporal ensembling over the last k chunks, for G goals at once.

    ``push(chunk)`` with chunk (G, k, 2) returns the ensembled action for the current step:
    ``Σ_i w_i c^{(i)} / Σ_i w_i`` over the predictions c^{(i)} for this step made by the n ≤ k
    most recent chunks, ``w_i = exp(−m·i)`` with i = 0 the oldest.
    """

    def __init__(self, chunk: int, *, m: float = 0.01) -> None:
        if chunk < 1:
            raise IAGFError(f"chunk must be >= 1, got {chunk!r}")
        if not math.isfinite(m):
            raise IAGFError(f"ensemble m must be finite, got {m!r}")
        self.k = chunk
        self.m = float(m)
        # the last k chunks in a ring (allocated at the first push, for its shape); its head and
        # the count n of chunks in it as one int64 array (``state``: what the compiled decision
        # step advances, :func:`iagf.decision_kernel.act_decide`); for n chunks present, the
        # ages of their predictions for this step (oldest first) and the weights: row n the n
        # normalised weights of n chunks, zero-padded to k
        self._ring: NDArray | None = None
        self._state = np.array([-1, 0], dtype=np.int64)  # head, n
        self._ages = [np.arange(n - 1, -1, -1) for n in range(chunk + 1)]
        self._weight_rows = np.zeros((chunk + 1, chunk))
        for n in range(1, chunk + 1):
            w = np.exp(-self.m * np.arange(n))
            self._weight_rows[n, :n] = w / w.sum()
        # for each ring head and count n: the ring slots of the n predictions for this step
        # (oldest first) and their positions in their chunks
        self._index = [[((h - self._ages[n]) % chunk, self._ages[n]) for n in range(chunk + 1)]
                       for h in range(chunk)]

    def reset(self) -> None:
        self._state[0], self._state[1] = -1, 0

    def push(self, chunk: NDArray) -> NDArray:
        if chunk.ndim != 3 or chunk.shape[1] != self.k:
            raise IAGFError(f"chunk must have shape (G, {self.k}, D), got {chunk.shape}")
        slot, slots, ages = self.advance(chunk.shape)
        self._ring[slot] = chunk
        return self.combine(self._ring[slots, :, ages])

    def advance(self, shape: tuple[int, ...]) -> tuple[int, NDArray[np.int64], NDArray[np.int64]]:
        """Make room for the next chunk of ``shape`` (G, k, D): (the ring slot to write it to,
        then for the n chunks present after it the ring slots and positions of their
        predictions for this step, oldest first). The newest chunk predicts this step at
        position 0; the chunk pushed a steps earlier (ring slot head − a) at position a."""
        self.prepare(shape)
        st = self._state
        head = st[0] = (int(st[0]) + 1) % self.k
        n = st[1] = min(int(st[1]) + 1, self.k)
        slots, ages = self._index[head][n]
        return head, slots, ages

    def prepare(self, shape: tuple[int, ...]) -> NDArray[np.float64]:
        """The ring (k, G, k, D) for chunks of ``shape`` (G, k, D), allocated (and the ensembling
        restarted) where it holds another shape or none yet."""
        if self._ring is None or self._ring.shape[1:] != tuple(shape):
            self._ring = np.empty((self.k, *shape))
            self._state[0], self._state[1] = -1, 0
        return self._ring

    @property
    def ring(self) -> NDArray[np.float64]:
        """The last k chunks (k, G, k, D), written through :meth:`advance`'s slot."""
        return self._ring

    @property
    def state(self) -> NDArray[np.int64]:
        """(ring head, chunks present n) as an int64 array, advanced in place by :meth:`advance`
        (or the compiled decision step); (−1, 0) after :meth:`reset`."""
        return self._state

    @property
    def weight_rows(self) -> NDArray[np.float64]:
        """(k + 1, k): row n holds the n normalised weights w_i of n predictions (oldest first),
        zero-padded; the floats :meth:`combine` uses."""
        return self._weight_rows

    def combine(self, preds: NDArray) -> NDArray:
        """Σ_i w_i·preds_i over the n predictions (n, G, D) for this step, oldest first, as one
        (1, n)·(n, G·D) product (what np.tensordot(w, preds, 1) computes): (G, D)."""
        n = preds.shape[0]
        w = self._weight_rows[n, :n].reshape(1, n)
        return np.dot(w, preds.reshape(n, -1)).reshape(preds.shape[1], preds.shape[2])


def _act_expected_shapes(meta: dict[str, Any]) -> dict[str, tuple[int, ...]]:
    """The run-time tensors' shapes for the metadata's goals and hyper-parameters."""
    hyper = ACTHyper(**meta["hyper"])
    return inference_shapes(len(meta["goals"]), hyper)


class ACTPolicies:
    """The learned policy library (numpy runtime of the shipped ACT weights).

    ``act(obs)`` → a_g (G, D) [m] for every goal: one batched forward, then temporal ensembling.
    ``dims`` = D (2 planar weights ``act``, 3 the 3-D weights ``act3``).
    """

    def __init__(
        self,
        weights: dict[str, NDArray] | None,
        meta: dict[str, Any],
        *,
        ensemble_m: float | None = None,
        net: "_NumpyACT | None" = None,
    ) -> None:
        self.meta = meta
        self.hyper = ACTHyper(**meta["hyper"])
        self.dims = self.hyper.dims
        self.goals = tuple(meta["goals"])
        norm = meta["normalisation"]
        self.obs_mean = np.asarray(norm["obs_mean"], dtype=np.float64)
        self.obs_std = np.asarray(norm["obs_std"], dtype=np.float64)
        self.action_scale = float(norm["action_scale"])
        F = obs_dim(self.dims)
        if self.obs_mean.shape != (F,) or self.obs_std.shape != (F,) or not self.action_scale > 0:
            raise ModelFormatError(f"ACT normalisation has wrong shapes or scale; {RETRAIN_HINT}")
        if not (np.all(np.isfinite(self.obs_mean)) and np.all(self.obs_std > 0) and np.all(np.isfinite(self.obs_std))
                and math.isfinite(self.action_scale)):
            raise ModelFormatError(f"ACT normalisation must be finite with obs_std > 0, got obs_mean "
                                   f"{self.obs_mean.tolist()}, obs_std {self.obs_std.tolist()}, action_scale "
                                   f"{self.action_scale!r}; {RETRAIN_HINT}")
        if net is None and weights is None:
            raise IAGFError("ACTPolicies needs weights or a built network")
        self.net = _NumpyACT(weights, self.hyper) if net is None else net
        m = float(meta.get("ensemble_m", 0.01)) if ensemble_m is None else float(ensemble_m)
        self.ensembler = TemporalEnsembler(self.hyper.chunk, m=m)
        from iagf.policies.act_kernel import act_step

        self._step = act_step
        self._features = np.empty((len(self.goals), F))  # act_step's work array
        k = self.hyper.chunk  # act_decide's gather: ring slots and ages, the n predictions
        self._slots = np.empty(k, dtype=np.int64)
        self._ages = np.empty(k, dtype=np.int64)
        self._preds = np.empty((k, len(self.goals), self.dims))
        D = self.dims  # compiled (or loaded from the cache) now, not in a decision
        self.act(PolicyObservation(x=np.zeros(D), z=0.0, gripper=0.0, items=np.zeros((len(self.goals), D))))
        self.reset()

    @classmethod
    def load(cls, directory: Path | None = None, *, dims: int = 2, **kwargs: Any) -> "ACTPolicies":
        """Load ``act.npz``/``act.json`` (dims 2) or ``act3.*`` (dims 3) from ``directory``
        (default: the packaged weights).

        The checked, read-only network and its metadata are built once per process and file
        content (:func:`_cached_net`) and shared by the instances (treat ``meta`` as read-only);
        each instance has its own ensembling state.
        """
        if dims not in (2, 3):
            raise IAGFError(f"dims must be 2 (planar) or 3 (3-D mode), got {dims!r}")
        name = weights_name(WEIGHTS_NAME, dims)
        directory = default_weights_dir() if directory is None else Path(directory)
        try:
            digest = _files_digest(directory / f"{name}.json", directory / f"{name}.npz")
        except OSError:  # missing or unreadable: load_weights says what is wrong
            w, meta = load_weights(directory, name, kind="act", expected_shapes=_act_expected_shapes)
            net = None
        else:
            net, meta = _cached_net(str(directory.resolve()), digest, name)
            w = None
        got = ACTHyper(**meta["hyper"]).dims
        if got != dims:
            raise ModelFormatError(f"{name}.json holds ACT policies of dims {got}, expected {dims}; {RETRAIN_HINT}")
        return cls(w, meta, net=net, **kwargs)

    def reset(self) -> None:
        self.ensembler.reset()

    def chunk(self, obs: PolicyObservation) -> NDArray[np.float64]:
        """The raw predicted chunk u_{t+j} (G, k, D) [m] (no ensembling, no state change)."""
        self._check(obs)
        f = (observation_features(obs) - self.obs_mean) / self.obs_std
        return self.net(f) * self.action_scale

    def _check(self, obs: PolicyObservation) -> None:
        if obs.items.shape[0] != len(self.goals):
            raise IAGFError(
                f"observation has {obs.items.shape[0]} items, policies have {len(self.goals)} goals {self.goals}"
            )
        if obs.x.shape[0] != self.dims:
            raise IAGFError(f"observation has dimension {obs.x.shape[0]}, the ACT policies dims={self.dims}")

    def kernel_args(self) -> tuple:
        """The arguments of :func:`iagf.decision_kernel.act_decide` that are the policies' own,
        after the observation's: normalisation, feature work array, the network's weights and
        heads, the ensembling ring (allocated for (G, k, dims) chunks), its state and weights,
        and the gather's work arrays — the compiled form of :meth:`act` on a planar library."""
        G, k = len(self.goals), self.hyper.chunk
        e = self.ensembler
        ring = e.prepare((G, k, self.dims))
        net = self.net
        return (self.obs_mean, self.obs_std, self.action_scale, self._features, net._args, net.h.heads,
                ring, e.state, e.weight_rows, self._slots, self._ages, self._preds)

    def act(self, obs: PolicyObservation) -> NDArray[np.float64]:
        """a_g = x + the ensembled chunk prediction for this step (G, D) [m]: :meth:`chunk` and
        ``ensembler.push`` with the features, the forward and the ring's gather in one compiled
        call (:func:`iagf.policies.act_kernel.act_step`, the same arithmetic)."""
        self._check(obs)
        G, D = obs.items.shape
        e = self.ensembler
        slot, slots, ages = e.advance((G, self.hyper.chunk, D))
        preds = np.empty((slots.shape[0], G, D))
        net = self.net
        self._step(obs.x, obs.z, obs.gripper, obs.items, self.obs_mean, self.obs_std, self.action_scale,
                   self._features, net._args, net.h.heads, e.ring, slot, slots, ages, preds)
        return obs.x[None, :] + e.combine(preds)


def _files_digest(*paths: Path) -> str:
    """BLAKE2b of the files' bytes: rewritten weights, even of
    the same size within one file-time tick, get a new digest."""
    import hashlib

    h = hashlib.blake2b(digest_size=16)
    for p in paths:
        h.update(p.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


@lru_cache(maxsize=4)
def _cached_net(directory: str, digest: str, name: str = WEIGHTS_NAME) -> tuple[_NumpyACT, dict[str, Any]]:
    """The checked network and metadata of ``directory``'s ACT weights ``name`` with content ``digest``.

    The network is read-only, so one per process serves every trial (the 52 tensors are loaded
    and checked once).
    """
    w, meta = load_weights(Path(directory), name, kind="act", expected_shapes=_act_expected_shapes)
    return _NumpyACT(w, ACTHyper(**meta["hyper"])), meta
