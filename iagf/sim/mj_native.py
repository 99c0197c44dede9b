"""MuJoCo's C functions as compiled code calls them: the addresses and the call intrinsics.

The 1 kHz tick's kernel (:func:`iagf.sim.osc_kernel.osc_step`) runs ``mj_step1``, the TCP
Jacobian (``mj_jacSite``), X = J M⁻¹ (``mj_solveM``), the torque law and ``mj_step2`` in one
compiled call, instead of four Python calls into the bindings and the Python around them; the
decision step's read (:func:`iagf.sim.arm.read_for_decision`) brings the kinematics up to date
(``mj_kinematics``, ``mj_comPos``) and takes the Jacobian the same way. It
calls the same functions of the same ``libmujoco`` the Python bindings use (the library the
``mujoco`` package has already loaded; :func:`functions` refuses to load a second copy), on the
``mjModel*`` / ``mjData*`` of the bindings' objects (``model._address``, ``data._address``).

The function addresses reach the kernel as integer arguments, never as constants compiled into
it: numba's on-disk cache stays valid from one process to the next (the library's load address
differs per process).

Invariant: a fatal MuJoCo error (``mju_error``; not a warning — warnings are counted in
``mjData.warning`` as with the bindings) inside such a call cannot become a Python exception;
the bindings' error handler would unwind through compiled frames. MuJoCo raises those only for
a broken model or an exhausted arena, neither of which a validated command can cause; the
command checks run before ``mj_step2`` in the kernel as in Python.
"""

from __future__ import annotations

import ctypes
import glob
import os
from functools import lru_cache

import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

#: the indices of :func:`functions`' address vector
F_STEP1, F_STEP2, F_JAC_SITE, F_SOLVE_M, F_KINEMATICS, F_COM_POS = 0, 1, 2, 3, 4, 5
_NAMES = ("mj_step1", "mj_step2", "mj_jacSite", "mj_solveM", "mj_kinematics", "mj_comPos")


@lru_cache(maxsize=1)
def functions() -> np.ndarray:
    """The addresses (int64, (6,)) of ``mj_step1``, ``mj_step2``, ``mj_jacSite``, ``mj_solveM``,
    ``mj_kinematics``, ``mj_comPos`` in the ``libmujoco`` that the ``mujoco`` package loaded
    (indices ``F_*``)."""
    import mujoco

    here = os.path.dirname(mujoco.__file__)
    paths = sorted(glob.glob(os.path.join(here, "libmujoco.so*"))) or sorted(
        glob.glob(os.path.join(here, "libmujoco*.dylib")))
    if not paths:
        raise RuntimeError(f"no libmujoco shared library beside {mujoco.__file__}")
    mode = getattr(os, "RTLD_NOLOAD", 0) | getattr(os, "RTLD_NOW", 0)
    try:  # RTLD_NOLOAD: the handle of the copy already loaded, or an error — never a second copy
        lib = ctypes.CDLL(paths[0], mode=mode)
    except OSError as exc:
        raise RuntimeError(f"{paths[0]} is not the libmujoco the mujoco package loaded: {exc}") from exc
    return np.array([ctypes.cast(getattr(lib, n), ctypes.c_void_p).value for n in _NAMES], dtype=np.int64)


def addresses(model, data) -> tuple[int, int]:
    """(mjModel*, mjData*) of the bindings' ``model`` and ``data`` as integers."""
    return int(model._address), int(data._address)


_I8P = ir.IntType(8).as_pointer()


@intrinsic
def address_of(typingctx, arr):
    """The address (int64) of a contiguous array's first element."""
    if not isinstance(arr, types.Array):
        return None

    def codegen(context, builder, signature, args):
        ary = cgutils.create_struct_proxy(arr)(context, builder, value=args[0])
        return builder.ptrtoint(ary.data, ir.IntType(64))

    return types.int64(arr), codegen


@intrinsic
def call_model_data(typingctx, fn, m, d):
    """``fn(m, d)``: a ``void (const mjModel*, mjData*)`` (``mj_step1``, ``mj_step2``,
    ``mj_kinematics``, ``mj_comPos``) at
    address ``fn``, on the model and data at ``m``, ``d`` (int64 each)."""

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.VoidType(), [_I8P, _I8P])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(f, [builder.inttoptr(args[1], _I8P), builder.inttoptr(args[2], _I8P)])
        return context.get_dummy_value()

    return types.void(types.int64, types.int64, types.int64), codegen


@intrinsic
def call_two_arrays(typingctx, fn, m, d, a, b, k):
    """``fn(m, d, a, b, k)``: a ``void (const mjModel*, mjData*, mjtNum*, mjtNum*, int)`` at
    address ``fn`` — ``mj_jacSite(m, d, jacp, jacr, site)``, ``mj_solveM(m, d, x, y, n)`` — with
    a, b the addresses of float64 arrays (:func:`address_of`) and k the int argument."""

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.VoidType(), [_I8P, _I8P, _I8P, _I8P, ir.IntType(32)])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        ptrs = [builder.inttoptr(v, _I8P) for v in args[1:5]]
        builder.call(f, [*ptrs, builder.trunc(args[5], ir.IntType(32))])
        return context.get_dummy_value()

    return types.void(types.int64, types.int64, types.int64, types.int64, types.int64, types.int64), codegen
