"""On-disk format of the shipped weights: ``<name>.npz`` (float32 arrays named as in the torch
state dict, read with numpy alone, so running the product never imports torch) + ``<name>.json``.

The JSON metadata holds::

    {"format_version": 2, "kind": "act" | "encoder", "goals": [...], "hyper": {...},
     "shapes": {tensor name: [dims]}, "normalisation": {...}, "training": {...}}

:func:`load_weights` checks the format version, the kind, that every tensor the model needs is
present with the shape the metadata and the architecture require, and raises
:class:`iagf.errors.ModelFormatError` otherwise, telling the user to run ``iagf-sa train``.
These are the only functions of :mod:`iagf.policies` that touch files.

The 3-D mode has its own weights, ``act3`` and ``encoder3`` (:func:`weights_name`),
next to the planar ``act`` and ``encoder``; their metadata's ``hyper`` carries ``"dims": 3``.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from iagf.errors import ModelFormatError

FORMAT_VERSION = 2  # 1: torch .pt containers; 2: numpy .npz
ShapeFn = Callable[[dict[str, Any]], dict[str, tuple[int, ...]]]
RETRAIN_HINT = "run `iagf-sa train` (python -m app.cli train) to regenerate the weights"


def weights_name(kind: str, dims: int = 2) -> str:
    """The file stem of the ``kind`` ("act" | "encoder") weights for ``dims``: "act" / "act3"."""
    if kind not in ("act", "encoder"):
        raise ValueError(f"kind must be 'act' or 'encoder', got {kind!r}")
    if dims not in (2, 3):
        raise ValueError(f"dims must be 2 or 3, got {dims!r}")
    return kind if dims == 2 else f"{kind}{dims}"


def weights_available(dims: int = 2, weights_dir: Path | None = None) -> bool:
    """Whether ``weights_dir`` (default: the packaged folder) holds the ACT and encoder weights
    for ``dims`` in this code's format (files present, metadata of this format version, kind and
    dims); the tensors themselves are checked when loaded."""
    if dims not in (2, 3):
        from iagf.errors import IAGFError

        raise IAGFError(f"dims must be 2 (planar) or 3 (3-D mode), got {dims!r}")
    d = default_weights_dir() if weights_dir is None else Path(weights_dir)
    for kind in ("act", "encoder"):
        name = weights_name(kind, dims)
        if not (d / f"{name}.npz").is_file():
            return False
        try:
            meta = json.loads((d / f"{name}.json").read_text())
        except (OSError, json.JSONDecodeError):
            return False
        if not isinstance(meta, dict) or meta.get("format_version") != FORMAT_VERSION or meta.get("kind") != kind:
            return False
        hyper = meta.get("hyper")
        if not isinstance(hyper, dict) or hyper.get("dims", 2) != dims:
            return False
    return True


def default_weights_dir() -> Path:
    """The packaged weights folder ``iagf/policies/weights``."""
    return Path(str(resources.files("iagf.policies") / "weights"))


def _as_float32(v: Any) -> np.ndarray:
    if hasattr(v, "detach"):  # a torch tensor
        v = v.detach().cpu().numpy()
    return np.ascontiguousarray(np.asarray(v, dtype=np.float32))


def save_weights(directory: Path, name: str, state: dict[str, Any], meta: dict[str, Any]) -> None:
    """Write ``name.npz`` (float32 arrays of a state dict) and ``name.json`` (``meta`` + format
    version + shapes). ``state`` may hold torch tensors or numpy arrays."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    arrays = {k: _as_float32(v) for k, v in state.items()}
    full = dict(meta)
    full["format_version"] = FORMAT_VERSION
    full["shapes"] = {k: list(v.shape) for k, v in arrays.items()}
    np.savez(directory / f"{name}.npz", **arrays)
    (directory / f"{name}.json").write_text(json.dumps(full, indent=1, sort_keys=True) + "\n")


def load_weights(
    directory: Path | None, name: str, *, kind: str, expected_shapes: ShapeFn
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read and check ``name.npz``/``name.json``; returns (float32 arrays, metadata).

    ``expected_shapes(meta)`` gives, from the metadata's hyper-parameters, the shape every tensor
    must have; any missing, extra or mis-shaped tensor raises :class:`ModelFormatError`.
    """
    directory = default_weights_dir() if directory is None else Path(directory)
    meta_path, pt_path = directory / f"{name}.json", directory / f"{name}.npz"
    if not meta_path.is_file() or not pt_path.is_file():
        raise ModelFormatError(f"weights {name!r} not found in {directory} ({name}.json/.npz); {RETRAIN_HINT}")
    try:
        meta = json.loads(meta_path.read_text())
    except json.JSONDecodeError as exc:
        raise ModelFormatError(f"{meta_path} is not valid JSON ({exc}); {RETRAIN_HINT}") from exc
    version = meta.get("format_version") if isinstance(meta, dict) else None
    if version != FORMAT_VERSION:
        raise ModelFormatError(
            f"{meta_path}: format_version {version!r}, this code reads {FORMAT_VERSION}; {RETRAIN_HINT}"
        )
    if meta.get("kind") != kind:
        raise ModelFormatError(f"{meta_path}: kind {meta.get('kind')!r}, expected {kind!r}; {RETRAIN_HINT}")
    try:
        expected = {k: tuple(v) for k, v in expected_shapes(meta).items()}
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFormatError(f"{meta_path}: bad hyper-parameters ({exc!r}); {RETRAIN_HINT}") from exc
    try:
        with np.load(pt_path, allow_pickle=False) as z:
            raw = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError) as exc:  # not a zip, truncated, pickled objects
        raise ModelFormatError(f"{pt_path} cannot be read ({exc}); {RETRAIN_HINT}") from exc
    missing = sorted(set(expected) - set(raw))
    extra = sorted(set(raw) - set(expected))
    if missing or extra:
        raise ModelFormatError(f"{pt_path}: missing tensors {missing}, unexpected {extra}; {RETRAIN_HINT}")
    arrays: dict[str, np.ndarray] = {}
    for key, shape in expected.items():
        got = tuple(raw[key].shape)
        if got != shape or tuple(meta.get("shapes", {}).get(key, ())) != shape:
            raise ModelFormatError(
                f"{pt_path}: tensor {key!r} has shape {got} (metadata "
                f"{meta.get('shapes', {}).get(key)}), the model needs {shape}; {RETRAIN_HINT}"
            )
        arrays[key] = np.asarray(raw[key], dtype=np.float32)
    return arrays, meta

