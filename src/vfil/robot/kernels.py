"""Compiled kernels of the simulator's 500 Hz path: encoders, servo torques, the gravity model's
scatter and gather — each the same IEEE-754 operations in the same order as the NumPy
expressions in :mod:`vfil.robot.sim` and :mod:`vfil.robot.dynamics` it replaces (see
:mod:`vfil.control.kernels` for why and how, :mod:`vfil.jit` for the switch).
"""

from __future__ import annotations

import numpy as np

from vfil.jit import njit

_PLAIN = 1e300
"""Values up to this size cannot overflow the NumPy path's sums (a few dozen terms): the
kernels answer for them, and hand anything larger or non-finite back to the NumPy check (which
then decides exactly as before: NaN, ±inf, or a finite sum that overflows)."""

__all__ = [
    "copy_if_finite",
    "copy_row_if_finite",
    "gravity_gather",
    "gravity_scatter",
    "read_encoders",
    "servo_torques",
]


@njit(cache=True, nogil=True)
def read_encoders(
    qpos: np.ndarray, qadr: np.ndarray, counts_per_rad: float, out: np.ndarray
) -> bool:
    """Whether the whole state ``qpos`` is plainly finite (each |q| ≤ 1e300); if so, the
    joints' angles ``qpos[qadr]`` (rad), quantized to ``counts_per_rad`` unless it is 0, into
    ``out`` (rows, n)."""
    for i in range(qpos.shape[0]):
        if not abs(qpos[i]) <= _PLAIN:  # NaN fails too
            return False
    rows, n = qadr.shape
    for r in range(rows):
        for j in range(n):
            q = qpos[qadr[r, j]]
            if counts_per_rad != 0.0:
                q = np.rint(q * counts_per_rad) / counts_per_rad
            out[r, j] = q
    return True


@njit(cache=True, nogil=True)
def copy_if_finite(source: np.ndarray, target: np.ndarray) -> bool:
    """Copies (rows, n) ``source`` into ``target`` if every |value| ≤ 1e300; returns whether."""
    rows, n = source.shape
    for r in range(rows):
        for j in range(n):
            if not abs(source[r, j]) <= _PLAIN:
                return False
    for r in range(rows):
        for j in range(n):
            target[r, j] = source[r, j]
    return True


@njit(cache=True, nogil=True)
def copy_row_if_finite(source: np.ndarray, target: np.ndarray, row: int) -> bool:
    """Copies (n,) ``source`` into ``target[row]`` if every |value| ≤ 1e300; returns whether."""
    n = source.shape[0]
    for j in range(n):
        if not abs(source[j]) <= _PLAIN:
            return False
    for j in range(n):
        target[row, j] = source[j]
    return True


@njit(cache=True, nogil=True)
def servo_torques(
    command: np.ndarray,
    inv_lsb: np.ndarray,
    lsb: np.ndarray,
    quantize: bool,
    noise: np.ndarray,
    add_noise: bool,
    neg_limit: np.ndarray,
    limit: np.ndarray,
    applied: np.ndarray,
    ctrl: np.ndarray,
) -> None:
    """What the servos apply (no arm holding): the command (N·m) quantized to the current
    LSB, plus the period's noise, saturated; into ``applied`` and the actuators' ``ctrl``."""
    rows, n = command.shape
    for r in range(rows):
        for j in range(n):
            t = command[r, j]
            if quantize:
                t = np.rint(t * inv_lsb[j]) * lsb[j]
            if add_noise:
                t = t + noise[r, j]
            if t < neg_limit[r, j]:  # NaN compares false: it propagates, as through np.clip
                t = neg_limit[r, j]
            if t > limit[r, j]:
                t = limit[r, j]
            applied[r, j] = t
            ctrl[r, j] = t


@njit(cache=True, nogil=True)
def gravity_scatter(
    theta: np.ndarray, qpos: np.ndarray, qadr: np.ndarray, finger_q: np.ndarray
) -> None:
    """Writes (k, n) angles (rad) into the gravity model's ``qpos``, the gripper's also into
    the passive finger b (as the mimic coupling holds it)."""
    k, n = theta.shape
    for r in range(k):
        for j in range(n):
            qpos[qadr[r, j]] = theta[r, j]
        qpos[finger_q[r]] = theta[r, n - 1]


@njit(cache=True, nogil=True)
def gravity_gather(
    bias: np.ndarray, dofadr: np.ndarray, finger_dof: np.ndarray, out: np.ndarray
) -> None:
    """The joints' gravity torques (N·m) from RNE's ``bias`` into (k, n) ``out``, the passive
    finger's load added to the gripper's."""
    k, n = dofadr.shape
    for r in range(k):
        for j in range(n):
            out[r, j] = bias[dofadr[r, j]]
        out[r, n - 1] = out[r, n - 1] + bias[finger_dof[r]]
