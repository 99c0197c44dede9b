"""Locating and loading the Panda description shipped by ``example-robot-data``.

The package (PyPI ``example-robot-data``, a cmeel package) installs the Franka Panda under
``<site-packages>/cmeel.prefix/share/example-robot-data/robots/panda_description/``: the URDF
(``urdf/panda.urdf``), collision meshes (``meshes/collision/*.stl``) and visual meshes
(``meshes/visual/*.dae``). These functions find it from the installed package at run time —
never from an absolute path — and load it in pinocchio.
"""

from __future__ import annotations

import sysconfig
from pathlib import Path

from iagf.errors import IAGFError

_RELATIVE = Path("cmeel.prefix", "share", "example-robot-data", "robots", "panda_description")

#: The seven arm joints, in kinematic order (MuJoCo joint names equal these URDF names).
ARM_JOINTS: tuple[str, ...] = tuple(f"panda_joint{i}" for i in range(1, 8))
#: The two prismatic finger joints [m], each 0 (closed) … 0.04 (open).
FINGER_JOINTS: tuple[str, ...] = ("panda_finger_joint1", "panda_finger_joint2")
#: The tool centre point frame of the URDF, 0.1034 m below the hand flange.
TCP_FRAME = "panda_hand_tcp"


def _candidate_roots() -> list[Path]:
    roots = []
    for key in ("purelib", "platlib"):
        p = sysconfig.get_paths().get(key)
        if p:
            roots.append(Path(p))
    try:  # the cmeel prefix sits beside the pinocchio package, whatever the scheme
        import pinocchio

        roots.append(Path(pinocchio.__file__).resolve().parents[1])
        roots.extend(Path(pinocchio.__file__).resolve().parents[i] for i in (2, 3, 4, 5))
    except ImportError:  # pragma: no cover - pinocchio is a hard dependency
        pass
    return roots


def panda_description_dir() -> Path:
    """The installed ``panda_description`` folder of example-robot-data.

    Raises :class:`IAGFError` naming the folders searched if the package is not installed.
    """
    searched = []
    for root in _candidate_roots():
        for d in (root / _RELATIVE, root / "site-packages" / _RELATIVE):
            if (d / "urdf" / "panda.urdf").is_file():
                return d
            searched.append(str(d))
    raise IAGFError(
        "the Panda description of example-robot-data was not found; install it with "
        f"`pip install example-robot-data` (searched: {', '.join(dict.fromkeys(searched))})"
    )


def panda_urdf_path() -> Path:
    """``urdf/panda.urdf`` of the installed description."""
    return panda_description_dir() / "urdf" / "panda.urdf"


def collision_mesh_path(name: str) -> Path:
    """The collision STL ``meshes/collision/<name>.stl`` (``link0`` … ``link7``, ``hand``)."""
    p = panda_description_dir() / "meshes" / "collision" / f"{name}.stl"
    if not p.is_file():
        raise IAGFError(f"no collision mesh {name!r} in the Panda description ({p})")
    return p


def visual_mesh_path(name: str) -> Path:
    """The visual COLLADA mesh ``meshes/visual/<name>.dae`` (for renderers, not MuJoCo)."""
    p = panda_description_dir() / "meshes" / "visual" / f"{name}.dae"
    if not p.is_file():
        raise IAGFError(f"no visual mesh {name!r} in the Panda description ({p})")
    return p


def load_pinocchio_model():
    """The Panda URDF as a ``pinocchio.Model`` (7 arm + 2 finger joints, nq = 9).

    Reads the URDF file once; the caller owns the returned model.
    """
    import pinocchio as pin

    return pin.buildModelFromUrdf(str(panda_urdf_path()))
