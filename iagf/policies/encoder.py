"""The command encoder of goal inference and the two similarities of the likelihood.

Paper, Sec. "Goal Inference": ``P(a_h,t | s_t, g) ∝ exp(γ·sim_enc(g) + (1 − γ)·sim_dir(g))`` with

- ``sim_enc(g) = cos(E(w_h), E(w_g))``: the cosine between the embeddings, by a 3-layer MLP E,
  of the most recent ``window`` = 6 human commands w_h and of goal g's robot actions
  ``a_{g,t−5:t}`` (w_g);
- ``sim_dir(g) = cos(v_h,t, a_{g,t} − x_t)``: the instantaneous directional cosine.

Commands are plane displacement rates: a window is the sequence of the ``window`` most recent
command velocities [m/s], oldest first — for the human ``v_h = (a_h − x)/τ``, for goal g
``(a_g − x)/τ`` — divided by ``max_speed`` and flattened to ``2·window`` inputs. The same
encoder embeds both (a Siamese encoder), so human and robot commands share one space.

In the 3-D mode (``EncoderHyper.dims = 3``, weights ``encoder3``) the commands are 3-D velocities
and the input has ``3·window`` values (each step's x, y, z, oldest step first).

Training (:mod:`iagf.policies.train`) is contrastive (InfoNCE, van den Oord et al. 2018): for a
human window recorded while heading to goal g, the positive is π_g's action window over the same
states; the negatives are the other goals' windows at the same states (the decision the filter
must make) and the other samples of the batch.

Inference runs in numpy (:class:`CommandEncoder`); :func:`make_encoder_net` is the torch twin.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from iagf.errors import IAGFError, ModelFormatError
from iagf.policies.store import RETRAIN_HINT, load_weights, weights_name

WEIGHTS_NAME = "encoder"


@dataclass(frozen=True)
class EncoderHyper:
    """Sizes of the 3-layer MLP: ``dims·window → hidden → hidden → embed`` (dims: 2 planar, 3 in
    the 3-D mode; planar metadata written before the 3-D mode has no ``dims``: 2)."""

    window: int = 6
    hidden: int = 64
    embed: int = 16
    dims: int = 2

    def __post_init__(self) -> None:
        for name, v in asdict(self).items():
            if not isinstance(v, int) or v < 1:
                raise IAGFError(f"EncoderHyper.{name} must be a positive integer, got {v!r}")
        if self.dims not in (2, 3):
            raise IAGFError(f"EncoderHyper.dims must be 2 or 3, got {self.dims!r}")


def encoder_shapes(h: EncoderHyper) -> dict[str, tuple[int, ...]]:
    """Tensor shapes (torch ``nn.Linear`` layout: weight (out, in))."""
    dims = [h.dims * h.window, h.hidden, h.hidden, h.embed]
    s: dict[str, tuple[int, ...]] = {}
    for i in range(3):
        s[f"layers.{2 * i}.weight"] = (dims[i + 1], dims[i])
        s[f"layers.{2 * i}.bias"] = (dims[i + 1],)
    return s


def make_encoder_net(h: EncoderHyper, seed: int = 0):
    """The torch MLP ``Linear–ReLU–Linear–ReLU–Linear`` (parameter names as in :func:`encoder_shapes`)."""
    import torch
    from torch import nn

    torch.manual_seed(seed)

    class EncoderNet(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            d = [h.dims * h.window, h.hidden, h.hidden, h.embed]
            self.layers = nn.Sequential(
                nn.Linear(d[0], d[1]), nn.ReLU(), nn.Linear(d[1], d[2]), nn.ReLU(), nn.Linear(d[2], d[3])
            )

        def forward(self, x):
            return self.layers(x)

    return EncoderNet()


def cosine(a: NDArray, b: NDArray, eps: float = 1e-9) -> NDArray:
    """Row-wise cosine similarity of the last axis; 0 where either vector is ~0."""
    na = np.sqrt(np.add.reduce(a * a, axis=-1))  # = np.linalg.norm(a, axis=-1), fewer calls
    nb = np.sqrt(np.add.reduce(b * b, axis=-1))
    ok = (na > eps) & (nb > eps)
    return np.where(ok, (a * b).sum(axis=-1) / np.maximum(na * nb, eps * eps), 0.0)


def _expected(meta: dict[str, Any]) -> dict[str, tuple[int, ...]]:
    return encoder_shapes(EncoderHyper(**meta["hyper"]))


class CommandEncoder:
    """Numpy runtime of the trained encoder E and the similarity ``sim_enc``."""

    def __init__(self, weights: dict[str, NDArray], meta: dict[str, Any]) -> None:
        self.meta = meta
        self.hyper = EncoderHyper(**meta["hyper"])
        self.max_speed = float(meta["normalisation"]["max_speed"])
        if not self.max_speed > 0:
            raise ModelFormatError(f"encoder normalisation max_speed must be > 0; {RETRAIN_HINT}")
        self.W = [weights[f"layers.{2 * i}.weight"].astype(np.float64).T.copy() for i in range(3)]
        self.b = [weights[f"layers.{2 * i}.bias"].astype(np.float64) for i in range(3)]

    @classmethod
    def load(cls, directory: Path | None = None, *, dims: int = 2) -> "CommandEncoder":
        """Load ``encoder.npz``/``encoder.json`` (dims 2) or ``encoder3.*`` (dims 3) from
        ``directory`` (default: the packaged weights)."""
        if dims not in (2, 3):
            raise IAGFError(f"dims must be 2 (planar) or 3 (3-D mode), got {dims!r}")
        name = weights_name(WEIGHTS_NAME, dims)
        w, meta = load_weights(directory, name, kind="encoder", expected_shapes=_expected)
        got = EncoderHyper(**meta["hyper"]).dims
        if got != dims:
            raise ModelFormatError(f"{name}.json holds an encoder of dims {got}, expected {dims}; {RETRAIN_HINT}")
        return cls(w, meta)

    @property
    def window(self) -> int:
        return self.hyper.window

    @property
    def dims(self) -> int:
        """D of the command velocities the encoder embeds (2 or 3)."""
        return self.hyper.dims

    def embed(self, windows: NDArray) -> NDArray[np.float64]:
        """Embeddings (N, embed) of N command windows (N, window, D) [m/s], oldest first."""
        w = np.asarray(windows, dtype=np.float64)
        if w.ndim != 3 or w.shape[1:] != (self.window, self.dims):
            raise IAGFError(f"windows must have shape (N, {self.window}, {self.dims}), got {w.shape}")
        h = w.reshape(w.shape[0], -1) / self.max_speed
        h = np.maximum(h @ self.W[0] + self.b[0], 0.0)
        h = np.maximum(h @ self.W[1] + self.b[1], 0.0)
        return h @ self.W[2] + self.b[2]

    def sim_enc(self, human: NDArray, robot: NDArray) -> NDArray[np.float64]:
        """sim_enc(g) for every goal: human window (window, D), robot windows (G, window, D)."""
        e = self.embed(np.concatenate([np.asarray(human)[None], np.asarray(robot)], axis=0))
        return cosine(e[:1], e[1:])


def sim_dir(v_h: NDArray, u_g: NDArray) -> NDArray[np.float64]:
    """sim_dir(g) = cos(v_h, a_g − x) for every goal: v_h (D,), u_g = a_g − x (G, D)."""
    return cosine(np.asarray(v_h)[None, :], np.asarray(u_g))
