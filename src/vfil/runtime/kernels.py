"""Compiled kernels of the runtime's 500 Hz path: the offset guard and its release
(:mod:`vfil.runtime.leaders`).

One call instead of five NumPy calls of ≈ 0.3–0.5 µs each on (7,) arrays; the same IEEE-754
operations in the same order as the NumPy path (:func:`offset_guard_numpy`), so both give the
same bits. Whether it runs is :data:`vfil.jit.ENABLED`, read at every call.
"""

from __future__ import annotations

import numpy as np

from vfil import jit
from vfil.jit import njit

__all__ = [
    "RELEASE_DEPTH",
    "RELEASE_ONSET",
    "offset_guard",
    "offset_guard_numpy",
    "offset_guard_release",
    "offset_guard_release_numpy",
]

RELEASE_ONSET = 0.5
"""The release starts once a joint was held at its bound for this fraction of the recent time."""
RELEASE_DEPTH = 0.9
"""A joint held all the time keeps 1 − this of its bound (10 %)."""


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


@njit(cache=True, nogil=True)
def _offset_guard_release(
    command: np.ndarray,
    follower: np.ndarray,
    limit: np.ndarray,
    held: np.ndarray,
    rate: float,
    out: np.ndarray,
) -> bool:
    clamped = False
    for j in range(command.shape[0]):
        d = command[j] - follower[j]
        at_bound = 1.0 if abs(d) > limit[j] else 0.0
        h = held[j] + rate * (at_bound - held[j])
        held[j] = h
        x = (h - RELEASE_ONSET) / RELEASE_ONSET
        x = min(max(x, 0.0), 1.0)
        bound = limit[j] * (1.0 - RELEASE_DEPTH * x)
        c = min(d, bound)
        c = max(c, -bound)
        if c != d:
            clamped = True
        out[j] = c + follower[j]
    return clamped


def offset_guard_release_numpy(
    command: np.ndarray,
    follower: np.ndarray,
    limit: np.ndarray,
    held: np.ndarray,
    rate: float,
    out: np.ndarray,
) -> bool:
    """:func:`offset_guard_numpy` with a bound that gives way where the command has pushed
    beyond it for a while (a stall): ``held`` (updated in place) is each joint's leaky average
    of "beyond ``limit``", ``rate`` = control period / time constant; the bound is ``limit`` ×
    (1 − :data:`RELEASE_DEPTH` · clip((held − onset) / onset, 0, 1)), onset
    :data:`RELEASE_ONSET`."""
    d = command - follower
    held += rate * ((np.abs(d) > limit) - held)
    x = np.clip((held - RELEASE_ONSET) / RELEASE_ONSET, 0.0, 1.0)
    bound = limit * (1.0 - RELEASE_DEPTH * x)
    c = np.maximum(np.minimum(d, bound), -bound)
    np.add(c, follower, out=out)
    return bool((c != d).any())


def offset_guard_release(
    command: np.ndarray,
    follower: np.ndarray,
    limit: np.ndarray,
    held: np.ndarray,
    rate: float,
    out: np.ndarray,
) -> bool:
    """The offset guard with its release (:func:`offset_guard_release_numpy`); True if any
    joint was held back. Compiled unless :data:`vfil.jit.ENABLED` is off."""
    if jit.ENABLED:
        return _offset_guard_release(command, follower, limit, held, rate, out)
    return offset_guard_release_numpy(command, follower, limit, held, rate, out)
