"""Training of the ACT policies and the command encoder (``iagf-sa train``).

1. ACT (:mod:`iagf.policies.act`): for every decision step t of every demonstration of goal g,
   the input is the normalised feature vector of o_t for goal g and the target the next k
   actions ``u_{t+j} = a_{t+j} − x_{t+j} = τ·v_{t+j}`` (zeros past the episode's end: the
   demonstrator has stopped), divided by ``τ·max_speed``. Loss: L1 + ``kl_weight``·KL of the
   CVAE latent (ACT). The three goals' networks train together as one stacked model (separate
   weights, summed loss). Adam, fixed seed; episodes are split into train / validation.
2. The encoder (:mod:`iagf.policies.encoder`): the trained ACT policies are rolled out (numpy
   runtime, temporal ensembling, as at run time) along every demonstration's observations to
   give each goal's robot command window; the human window is the demonstrator's. InfoNCE with
   temperature ``temperature`` over all robot windows of the batch (B·G candidates; the
   positive is the true goal's window at the same state). Human windows are scaled by
   U(0.6, 1.4) so the embedding ignores the operator's speed.

Weights land in ``iagf/policies/weights/`` (``act.npz/json``, ``encoder.npz/json``) with
``MODEL_CARD.md``. Reads and writes files: call it from the CLI, never from run-time code.

3-D mode (``iagf-sa train --dims 3``, on demonstrations collected with ``--dims 3``): the same
procedure and hyper-parameters on 3-D features and actions (:mod:`iagf.policies.act`) and 3-D
command windows; the weights are ``act3.*`` and ``encoder3.*`` (``MODEL_CARD_3D.md``). One
difference, :data:`FEATURE_STD_FLOOR_3D`.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from iagf.config import IAGFConfig
from iagf.demos import GOALS, iter_episodes, manifest_dims, read_manifest
from iagf.errors import IAGFError
from iagf.policies.act import ACTHyper, ACTPolicies, OBS_DIM, make_act_net, obs_dim
from iagf.policies.encoder import EncoderHyper, make_encoder_net
from iagf.policies.observation import PolicyObservation
from iagf.policies.store import default_weights_dir, save_weights, weights_name

FEATURE_STD_FLOOR_3D = 0.01
"""[m] 3-D training: the normalisation's standard deviation of every position feature is at
least this. Criterion: a feature nearly constant in the data (the goal points' heights of the
items standing on the desk vary by millimetres) would otherwise be divided by ~1e-3 and a
centimetre's difference at run time would become an input of ~10 standard deviations; 1 cm is
the smallest height difference a 3-D goal is meant to be told apart by. Planar training has no
floor (its features vary by decimetres)."""


@dataclass(frozen=True)
class TrainOptions:
    """Training hyper-parameters (fixed seed)."""

    seed: int = 0
    act_steps: int = 1500
    enc_steps: int = 800
    batch: int = 256
    lr: float = 1e-3
    kl_weight: float = 0.1
    temperature: float = 0.1
    val_fraction: float = 0.15
    ensemble_m: float = 0.01
    threads: int = 2


def _features(x, z, grip, items_g):
    D = x.shape[1]
    if D == 2:
        f = np.empty((x.shape[0], OBS_DIM))
        f[:, 0:2], f[:, 2], f[:, 3], f[:, 4:6], f[:, 6:8] = x, z, grip, items_g, items_g - x
        return f
    f = np.empty((x.shape[0], obs_dim(D)))  # [x(3), gripper, p_g(3), p_g - x(3)]
    f[:, 0:3], f[:, 3], f[:, 4:7], f[:, 7:10] = x, grip, items_g, items_g - x
    return f


def act_dataset(episodes, hyper: ACTHyper, config: IAGFConfig):
    """Per goal: features F (N, F), targets U (N, k, D) [m], episode index (N,) (F = 8, D = 2
    planar; F = 10, D = 3 in 3-D)."""
    k = hyper.chunk
    D = hyper.dims
    out = {g: ([], [], []) for g in range(len(GOALS))}
    for i, (_, ep) in enumerate(episodes):
        g = int(ep["goal"])
        T = ep["x"].shape[0]
        F = _features(ep["x"], ep["z"], ep["gripper"], ep["items"][:, g])
        if ep["x"].shape[1] != D:
            raise IAGFError(f"episode {i} has {ep['x'].shape[1]}-D positions, the ACT policies are {D}-D")
        u = np.zeros((T + k, D))
        u[:T] = ep["a"] - ep["x"]
        U = np.stack([u[t : t + k] for t in range(T)])
        out[g][0].append(F)
        out[g][1].append(U)
        out[g][2].append(np.full(T, i))
    return {g: tuple(np.concatenate(a) for a in v) for g, v in out.items()}


def train_act(data, hyper: ACTHyper, opts: TrainOptions, config: IAGFConfig, val_eps: set[int], progress: bool):
    import torch
    from tqdm import trange

    G = len(GOALS)
    scale = config.horizon * config.max_speed
    allF = np.concatenate([data[g][0] for g in range(G)])
    mean, std = allF.mean(0), allF.std(0) + 1e-6
    std[3] = max(std[3], 0.5)  # gripper: keep 0/1 on a unit scale
    if hyper.dims == 3:  # positions: every feature but the gripper (index 3)
        pos = np.arange(std.shape[0]) != 3
        std[pos] = np.maximum(std[pos], FEATURE_STD_FLOOR_3D)
    tr, va = {}, {}
    for g in range(G):
        F, U, e = data[g]
        Fn = ((F - mean) / std).astype(np.float32)
        Un = (U / scale).astype(np.float32)
        m = np.array([ei in val_eps for ei in e])
        tr[g] = (torch.tensor(Fn[~m]), torch.tensor(Un[~m]))
        va[g] = (torch.tensor(Fn[m]), torch.tensor(Un[m]))
    net = make_act_net(G, hyper, seed=opts.seed)
    optim = torch.optim.AdamW(net.parameters(), lr=opts.lr, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(optim, opts.act_steps)
    gen = torch.Generator().manual_seed(opts.seed)
    B = opts.batch
    hist = []
    bar = trange(opts.act_steps, desc="train ACT", disable=not progress)
    for step in bar:
        idx = [torch.randint(0, tr[g][0].shape[0], (B,), generator=gen) for g in range(G)]
        f = torch.stack([tr[g][0][idx[g]] for g in range(G)])
        u = torch.stack([tr[g][1][idx[g]] for g in range(G)])
        mu, logvar = net.posterior(f, u)
        z = mu + torch.exp(0.5 * logvar) * torch.randn(mu.shape, generator=gen)
        l1 = (net(f, z) - u).abs().mean()
        kl = (-0.5 * (1 + logvar - mu**2 - logvar.exp()).sum(-1)).mean()
        loss = l1 + opts.kl_weight * kl
        optim.zero_grad()
        loss.backward()
        optim.step()
        sched.step()
        if step % 100 == 0 or step == opts.act_steps - 1:
            hist.append((step, float(l1), float(kl)))
            bar.set_postfix(l1=f"{float(l1):.3f}", kl=f"{float(kl):.3f}")
    with torch.no_grad():
        val = []
        for g in range(G):
            f, u = va[g]
            if f.shape[0] == 0:  # no held-out episode of this goal (tiny data sets)
                val.append(float("nan"))
                continue
            # One goal at a time through the stacked net: the other slots get zeros.
            fs = torch.zeros(G, f.shape[0], obs_dim(hyper.dims))
            fs[g] = f
            pred = net(fs, torch.zeros(G, f.shape[0], hyper.latent))[g]
            val.append(float((pred - u).abs().mean()))
    return net, {"obs_mean": mean.tolist(), "obs_std": std.tolist(), "action_scale": scale}, hist, val


def robot_windows(policies: ACTPolicies, ep, config: IAGFConfig) -> np.ndarray:
    """π_g's command velocities (T, G, D) [m/s] rolled out along a demonstration."""
    policies.reset()
    T, D = ep["x"].shape
    out = np.empty((T, len(GOALS), D))
    for t in range(T):
        obs = PolicyObservation(x=ep["x"][t], z=float(ep["z"][t]), gripper=float(ep["gripper"][t]), items=ep["items"][t])
        out[t] = (policies.act(obs) - ep["x"][t]) / config.horizon
    return out


def encoder_dataset(episodes, policies: ACTPolicies, config: IAGFConfig, window: int):
    """Human windows (N, w, D), robot windows (N, G, w, D), goal labels (N,), episode index (N,)."""
    H, R, Y, E = [], [], [], []
    for i, (_, ep) in enumerate(episodes):
        u = robot_windows(policies, ep, config)
        v = ep["v"]
        moving = np.linalg.norm(v, axis=1) >= config.min_speed
        v, u = v[moving], u[moving]
        if v.shape[0] == 0:
            continue
        pad = window - 1
        vp = np.concatenate([np.repeat(v[:1], pad, 0), v])
        up = np.concatenate([np.repeat(u[:1], pad, 0), u])
        for t in range(v.shape[0]):
            H.append(vp[t : t + window])
            R.append(up[t : t + window].transpose(1, 0, 2))
            Y.append(int(ep["goal"]))
            E.append(i)
    return np.array(H), np.array(R), np.array(Y), np.array(E)


def train_encoder(ds, hyper: EncoderHyper, opts: TrainOptions, config: IAGFConfig, val_eps: set[int], progress: bool):
    import torch
    import torch.nn.functional as Fn
    from tqdm import trange

    H, R, Y, E = ds
    m = np.array([e in val_eps for e in E])
    s = config.max_speed
    Ht = torch.tensor(H.reshape(len(H), -1) / s, dtype=torch.float32)
    Rt = torch.tensor(R.reshape(len(R), R.shape[1], -1) / s, dtype=torch.float32)
    Yt = torch.tensor(Y)
    tr = torch.tensor(np.nonzero(~m)[0])
    net = make_encoder_net(hyper, seed=opts.seed)
    optim = torch.optim.AdamW(net.parameters(), lr=opts.lr, weight_decay=1e-4)
    gen = torch.Generator().manual_seed(opts.seed + 1)
    G = R.shape[1]
    hist = []
    bar = trange(opts.enc_steps, desc="train encoder", disable=not progress)
    for step in bar:
        b = tr[torch.randint(0, tr.shape[0], (opts.batch,), generator=gen)]
        scale = 0.6 + 0.8 * torch.rand(len(b), 1, generator=gen)
        eh = Fn.normalize(net(Ht[b] * scale), dim=-1)
        er = Fn.normalize(net(Rt[b].reshape(-1, Rt.shape[-1])), dim=-1)  # (B·G, E)
        logits = eh @ er.T / opts.temperature
        target = torch.arange(len(b)) * G + Yt[b]
        loss = Fn.cross_entropy(logits, target)
        optim.zero_grad()
        loss.backward()
        optim.step()
        if step % 100 == 0 or step == opts.enc_steps - 1:
            hist.append((step, float(loss)))
            bar.set_postfix(infonce=f"{float(loss):.3f}")
    with torch.no_grad():
        vb = torch.tensor(np.nonzero(m)[0])
        if len(vb) == 0:  # no held-out window (tiny data sets)
            return net, hist, float("nan")
        eh = Fn.normalize(net(Ht[vb]), dim=-1)
        er = Fn.normalize(net(Rt[vb].reshape(-1, Rt.shape[-1])), dim=-1).reshape(len(vb), G, -1)
        sims = (eh[:, None] * er).sum(-1)
        acc = float((sims.argmax(1) == Yt[vb]).float().mean())
    return net, hist, acc


def train_all(demo_dir: Path, out_dir: Path | None = None, *, options: TrainOptions = TrainOptions(),
              config: IAGFConfig = IAGFConfig(), act_hyper: ACTHyper | None = None,
              enc_hyper: EncoderHyper | None = None, progress: bool = True,
              dims: int | None = None) -> dict[str, Any]:
    """Train ACT and the encoder on the demonstrations in ``demo_dir``; write the weights.

    ``dims``: that of the demonstrations (their manifest's; given, it must match). The default
    hyper-parameters are ``ACTHyper(dims=dims)``, ``EncoderHyper(dims=dims)``; weights land as
    ``act``/``encoder`` (2) or ``act3``/``encoder3`` (3).
    """
    import torch

    manifest = read_manifest(demo_dir)
    got = manifest_dims(manifest)
    if dims is not None and dims != got:
        raise IAGFError(f"the demonstrations in {demo_dir} are {got}-D, training asked for dims={dims}; "
                        f"collect with `iagf-sa collect --dims {dims}`")
    dims = got
    act_hyper = ACTHyper(dims=dims) if act_hyper is None else act_hyper
    enc_hyper = EncoderHyper(dims=dims) if enc_hyper is None else enc_hyper
    if act_hyper.dims != dims or enc_hyper.dims != dims:
        raise IAGFError(f"hyper-parameters of dims {act_hyper.dims}/{enc_hyper.dims} for {dims}-D demonstrations")
    if enc_hyper.window != config.window:
        raise IAGFError(f"encoder window {enc_hyper.window} != config.window {config.window}")
    torch.set_num_threads(options.threads)
    torch.manual_seed(options.seed)
    t0 = time.perf_counter()
    out_dir = default_weights_dir() if out_dir is None else Path(out_dir)
    episodes = list(iter_episodes(demo_dir))
    rng = np.random.default_rng(options.seed)
    n = len(episodes)
    val_eps = set(rng.choice(n, size=max(1, int(round(options.val_fraction * n))), replace=False).tolist())
    data = act_dataset(episodes, act_hyper, config)
    net, norm, act_hist, act_val = train_act(data, act_hyper, options, config, val_eps, progress)
    act_meta = {
        "kind": "act",
        "goals": list(GOALS),
        "hyper": asdict(act_hyper),
        "normalisation": norm,
        "ensemble_m": options.ensemble_m,
        "observation": ("[x(2), z, gripper, p_g(2), p_g - x(2)]" if dims == 2 else
                        "[x(3), gripper, p_g(3) (goal point), p_g - x(3)]") + " per goal, normalised (obs - mean)/std",
        "action": "chunk of u_{t+j} = a_{t+j} - x_{t+j} [m], j=0..k-1, divided by action_scale",
        "training": {"steps": options.act_steps, "final_l1": act_hist[-1][1], "final_kl": act_hist[-1][2],
                     "val_l1_per_goal": act_val, "samples_per_goal": [int(data[g][0].shape[0]) for g in data]},
    }
    save_weights(out_dir, weights_name("act", dims), net.inference_state(), act_meta)
    policies = ACTPolicies.load(out_dir, dims=dims)
    ds = encoder_dataset(episodes, policies, config, enc_hyper.window)
    enc, enc_hist, enc_acc = train_encoder(ds, enc_hyper, options, config, val_eps, progress)
    enc_meta = {
        "kind": "encoder",
        "hyper": asdict(enc_hyper),
        "normalisation": {"max_speed": config.max_speed},
        "input": "window of command velocities [m/s] (oldest first) / max_speed, flattened",
        "training": {"steps": options.enc_steps, "final_infonce": enc_hist[-1][1],
                     "val_goal_accuracy_sim_enc_only": enc_acc, "windows": int(len(ds[0]))},
    }
    save_weights(out_dir, weights_name("encoder", dims), enc.state_dict(), enc_meta)
    return {
        "dims": dims,
        "manifest": {k: manifest[k] for k in ("counts", "seed", "reps", "styles")} | {
            "layouts": manifest.get("layouts", ["default", "mirrored"])},
        "options": asdict(options),
        "act": act_meta,
        "encoder": enc_meta,
        "act_history": act_hist,
        "encoder_history": enc_hist,
        "seconds": time.perf_counter() - t0,
        "n_params": {"act": int(sum(v.numel() for v in net.inference_state().values())),
                     "encoder": int(sum(v.numel() for v in enc.state_dict().values()))},
    }
