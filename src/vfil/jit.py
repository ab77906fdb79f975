"""The one switch of the compiled 500 Hz path: numba's ``njit`` (or a no-op), and whether to use it.

The controller's and the simulator's kernels (:mod:`vfil.control.kernels`,
:mod:`vfil.robot.kernels`) are compiled by numba on first use and cached beside their source
(``__pycache__``); every caller keeps its NumPy path, with bit-identical results, for when they
are off. :data:`ENABLED` is read at every call, so a running process can switch (the benchmarks
time both paths in one run; the tests compare them). ``VFIL_NO_JIT=1`` in the environment, or
numba missing, starts with the NumPy path. Imports nothing of ours.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

__all__ = ["AVAILABLE", "ENABLED", "njit"]

try:
    from numba import njit as _numba_njit

    AVAILABLE = True
except ImportError:  # pragma: no cover - numba is a dependency
    _numba_njit = None
    AVAILABLE = False

ENABLED: bool = AVAILABLE and os.environ.get("VFIL_NO_JIT", "") in ("", "0")
"""Whether the 500 Hz path runs the compiled kernels (False: the NumPy expressions)."""


def njit(**options: Any) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """numba's ``njit(**options)`` where numba is installed, else the function unchanged."""
    if _numba_njit is None:  # pragma: no cover
        return lambda function: function
    return _numba_njit(**options)
