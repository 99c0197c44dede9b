"""On-disk format of the shipped weights: ``<name>.pt`` (a torch state dict) + ``<name>.json``.

The JSON metadata holds::

    {"format_version": 1, "kind": "act" | "encoder", "goals": [...], "hyper": {...},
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

FORMAT_VERSION = 1
ShapeFn = Callable[[dict[str, Any]], dict[str, tuple[int, ...]]]
RETRAIN_HINT = "run `iagf-sa train` (python -m app.cli train) to regenerate the weights"


def default_weights_dir() -> Path:
    """The packaged weights folder ``iagf/policies/weights``."""
    return Path(str(resources.files("iagf.policies") / "weights"))


def save_weights(directory: Path, name: str, state: dict[str, Any], meta: dict[str, Any]) -> None:
    """Write ``name.pt`` (tensors) and ``name.json`` (``meta`` + format version + shapes)."""
    import torch

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    tensors = {k: torch.as_tensor(v).detach().cpu().float().contiguous() for k, v in state.items()}
    full = dict(meta)
    full["format_version"] = FORMAT_VERSION
    full["shapes"] = {k: list(v.shape) for k, v in tensors.items()}
    torch.save(tensors, directory / f"{name}.pt")
    (directory / f"{name}.json").write_text(json.dumps(full, indent=1, sort_keys=True) + "\n")


def load_weights(
    directory: Path | None, name: str, *, kind: str, expected_shapes: ShapeFn
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read and check ``name.pt``/``name.json``; returns (float32 arrays, metadata).

    ``expected_shapes(meta)`` gives, from the metadata's hyper-parameters, the shape every tensor
    must have; any missing, extra or mis-shaped tensor raises :class:`ModelFormatError`.
    """
    import torch

    directory = default_weights_dir() if directory is None else Path(directory)
    meta_path, pt_path = directory / f"{name}.json", directory / f"{name}.pt"
    if not meta_path.is_file() or not pt_path.is_file():
        raise ModelFormatError(f"weights {name!r} not found in {directory} ({name}.json/.pt); {RETRAIN_HINT}")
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
        raw = torch.load(pt_path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for corrupt files
        raise ModelFormatError(f"{pt_path} cannot be read ({exc}); {RETRAIN_HINT}") from exc
    if not isinstance(raw, dict):
        raise ModelFormatError(f"{pt_path} does not hold a state dict; {RETRAIN_HINT}")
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
        arrays[key] = raw[key].detach().cpu().numpy().astype(np.float32)
    return arrays, meta

