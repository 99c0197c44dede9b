"""On-disk format of the shipped weights: ``<name>.npz`` (float32 arrays named as in the torch
state dict, read with numpy alone, so running the product never imports torch) + ``<name>.json``.

The JSON metadata holds::

    {"format_version": 2, "kind": "act" | "encoder", "goals": [...], "hyper": {...},
     "shapes": {tensor name: [dims]}, "normalisation": {...}, "training": {...}}

:func:`load_weights` checks the format version, the kind, that every tensor the model needs is
present with the shape the metadata and the architecture require, and raises
:class:`iagf.errors.ModelFormatError` otherwise, telling the user to run ``iagf-sa train``.
These are the only functions of :mod:`iagf.policies` that touch files.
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

