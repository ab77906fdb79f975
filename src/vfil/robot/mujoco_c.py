"""MuJoCo's C functions called from compiled kernels: their addresses, and numba intrinsics
that call an address.

Why: the gravity model's three MuJoCo calls (``mj_kinematics``, ``mj_comPos``, ``mj_rne``)
cost ≈ 0.5 µs each of Python binding beyond their work, plus the two kernels around them
(docs/performance.md §9). A kernel that calls them itself is one Python call for all five.

How: the shared library the ``mujoco`` package ships is opened with :mod:`ctypes`; the dynamic
loader hands back the copy the bindings already loaded (the same file), so the addresses are
the bindings' own functions. Kernels take the addresses as ``int64`` *arguments* (in an array
with the ``mjModel*`` / ``mjData*`` of ``MjModel._address`` / ``MjData._address``), never as
constants, so numba can still cache them on disk across processes.

What it does not do: the bindings turn a MuJoCo error (``mju_error``) into a Python exception;
a call from a kernel does not pass through them. Only calls that cannot raise one on a valid
model go through here (forward kinematics and RNE touch no stack beyond what ``MjData``
holds); ``mj_step``, which can (an arena too small for its contacts), stays on the bindings.

:data:`ADDRESSES` is ``None`` where the library or numba is missing: callers then keep the
bindings. Imports nothing of ours.
"""

from __future__ import annotations

import ctypes
import glob
import os
from typing import Any

import mujoco

__all__ = ["ADDRESSES", "call_model_data", "call_rne"]

_FUNCTIONS = ("mj_kinematics", "mj_comPos", "mj_rne")


def _library_path() -> str | None:
    """The MuJoCo shared library inside the ``mujoco`` package (Linux, macOS, Windows names)."""
    folder = os.path.dirname(mujoco.__file__)
    for pattern in ("libmujoco.so*", "libmujoco*.dylib", "mujoco.dll"):
        found = sorted(glob.glob(os.path.join(folder, pattern)))
        if found:
            return found[0]
    return None


def _addresses() -> dict[str, int] | None:
    path = _library_path()
    if path is None:
        return None
    try:
        library = ctypes.CDLL(path)
        return {
            name: int(ctypes.cast(getattr(library, name), ctypes.c_void_p).value or 0)
            for name in _FUNCTIONS
        }
    except (OSError, AttributeError):  # pragma: no cover - a library without these symbols
        return None


try:
    from llvmlite import ir
    from numba.core import types
    from numba.extending import intrinsic
except ImportError:  # pragma: no cover - numba is a dependency
    ADDRESSES: dict[str, int] | None = None

    def call_model_data(function: int, model: int, data: int) -> None:
        """Unavailable without numba (callers check :data:`ADDRESSES` first)."""
        raise RuntimeError("calling MuJoCo from a kernel needs numba")

    def call_rne(function: int, model: int, data: int, result: int) -> None:
        """Unavailable without numba (callers check :data:`ADDRESSES` first)."""
        raise RuntimeError("calling MuJoCo from a kernel needs numba")
else:
    ADDRESSES = _addresses()
    """Addresses (int) of ``mj_kinematics``, ``mj_comPos``, ``mj_rne``; ``None``: unavailable."""

    _BYTE_POINTER = ir.IntType(8).as_pointer()
    _DOUBLE_POINTER = ir.DoubleType().as_pointer()

    @intrinsic
    def call_model_data(typingctx: Any, function: Any, model: Any, data: Any) -> Any:
        """Calls ``void f(const mjModel*, mjData*)`` at address ``function`` (all int64)."""
        signature = types.void(types.int64, types.int64, types.int64)

        def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
            kind = ir.FunctionType(ir.VoidType(), [_BYTE_POINTER, _BYTE_POINTER])
            target = builder.inttoptr(args[0], kind.as_pointer())
            pointers = [builder.inttoptr(a, _BYTE_POINTER) for a in args[1:]]
            builder.call(target, pointers)
            return context.get_dummy_value()

        return signature, codegen

    @intrinsic
    def call_rne(typingctx: Any, function: Any, model: Any, data: Any, result: Any) -> Any:
        """Calls ``void mj_rne(const mjModel*, mjData*, int flg_acc = 0, mjtNum* result)`` at
        address ``function``; ``result`` is the address of ``nv`` doubles (all int64)."""
        signature = types.void(types.int64, types.int64, types.int64, types.int64)

        def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
            kind = ir.FunctionType(
                ir.VoidType(), [_BYTE_POINTER, _BYTE_POINTER, ir.IntType(32), _DOUBLE_POINTER]
            )
            target = builder.inttoptr(args[0], kind.as_pointer())
            builder.call(
                target,
                [
                    builder.inttoptr(args[1], _BYTE_POINTER),
                    builder.inttoptr(args[2], _BYTE_POINTER),
                    ir.Constant(ir.IntType(32), 0),
                    builder.inttoptr(args[3], _DOUBLE_POINTER),
                ],
            )
            return context.get_dummy_value()

        return signature, codegen
