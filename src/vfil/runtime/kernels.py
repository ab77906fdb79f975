"""Compiled kernel of the runtime's 500 Hz path: the offset guard (:mod:`vfil.runtime.leaders`).

One call instead of five NumPy calls of ≈ 0.3–0.5 µs each on (7,) arrays; the same IEEE-754
operations in the same order as the NumPy path (:func:`offset_guard_numpy`), so both give the
same bits. Whether it runs is :data:`vfil.jit.ENABLED`, read at every call.
"""

from __future__ import annotations

import numpy as np

from vfil import jit
from vfil.jit import njit

__all__ = ["offset_guard", "offset_guard_numpy"]


@njit(cache=True, nogil=True)
def _offset_guard(
    command: np.ndarray, follower: np.ndarray, limit: np.ndarray, out: np.ndarray
) -> bool:
    clamped = False
    for j in range(command.shape[0]):
        d = command[j] - follower[j]
        c = min(d, limit[j])
        c = max(c, -limit[j])
        if c != d:
            clamped = True
        out[j] = c + follower[j]
    return clamped


def offset_guard_numpy(
    command: np.ndarray, follower: np.ndarray, limit: np.ndarray, out: np.ndarray
) -> bool:
    """out = follower + clip(command − follower, −limit, limit) (rad); whether any was clipped."""
    d = command - follower
    c = np.maximum(np.minimum(d, limit), -limit)
    np.add(c, follower, out=out)
    return bool((c != d).any())


def offset_guard(
    command: np.ndarray, follower: np.ndarray, limit: np.ndarray, out: np.ndarray
) -> bool:
    """The command's angles kept within ``limit`` of the follower's into ``out`` (rad, (n,)
    arrays); True if any joint was held back. Compiled unless :data:`vfil.jit.ENABLED` is off."""
    if jit.ENABLED:
        return _offset_guard(command, follower, limit, out)
    return offset_guard_numpy(command, follower, limit, out)
