"""Compiled kernels of the simulator's 500 Hz path: encoders, servo torques, the gravity model's
scatter and gather — each the same IEEE-754 operations in the same order as the NumPy
expressions in :mod:`vfil.robot.sim` and :mod:`vfil.robot.dynamics` it replaces (see
:mod:`vfil.control.kernels` for why and how, :mod:`vfil.jit` for the switch).
"""

from __future__ import annotations

import numpy as np

from vfil.jit import njit
from vfil.robot.mujoco_c import call_model_data, call_rne

_PLAIN = 1e300
"""Values up to this size cannot overflow the NumPy path's sums (a few dozen terms): the
kernels answer for them, and hand anything larger or non-finite back to the NumPy check (which
then decides exactly as before: NaN, ±inf, or a finite sum that overflows)."""

__all__ = [
    "copy_if_finite",
    "copy_row_if_finite",
    "gravity_bias",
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


INV_LSB, LSB, NEG_LIMIT, LIMIT = 0, 1, 2, 3
"""Rows of :func:`servo_torques`' (4, rows, n) constants: 1/LSB and the LSB of the current
command (N·m), the negative and the positive torque limits (N·m)."""


@njit(cache=True, nogil=True)
def servo_torques(
    command: np.ndarray,
    constants: np.ndarray,
    quantize: bool,
    noise: np.ndarray,
    noise_row: int,
    applied: np.ndarray,
    ctrl: np.ndarray,
) -> None:
    """What the servos apply (no arm holding): the command (N·m) quantized to the current
    LSB, plus the period's noise ``noise[noise_row]`` (none if ``noise_row`` < 0), saturated;
    into ``applied`` and the actuators' ``ctrl``."""
    rows, n = command.shape
    for r in range(rows):
        for j in range(n):
            t = command[r, j]
            if quantize:
                t = np.rint(t * constants[INV_LSB, r, j]) * constants[LSB, r, j]
            if noise_row >= 0:
                t = t + noise[noise_row, r, j]
            if t < constants[NEG_LIMIT, r, j]:  # NaN compares false: it propagates, as np.clip
                t = constants[NEG_LIMIT, r, j]
            if t > constants[LIMIT, r, j]:
                t = constants[LIMIT, r, j]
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


@njit(cache=True, nogil=True)
def gravity_bias(
    theta: np.ndarray,
    qpos: np.ndarray,
    bias: np.ndarray,
    index: np.ndarray,
    handles: np.ndarray,
    out: np.ndarray,
) -> None:
    """The gravity model's whole pass: :func:`gravity_scatter`, then MuJoCo's
    ``mj_kinematics``, ``mj_comPos`` and ``mj_rne`` (no acceleration) into ``bias``, then
    :func:`gravity_gather`, for (k, n) angles (rad) into (k, n) torques (N·m).

    ``index`` is (4, k, n) int64: the joints' qpos addresses, finger b's qpos address (column
    0), the joints' dof addresses, finger b's dof address (column 0). ``handles`` is int64:
    the addresses of the three functions, of the ``mjModel`` and the ``mjData``, and of
    ``bias``'s data (:mod:`vfil.robot.mujoco_c`)."""
    gravity_scatter(theta, qpos, index[0], index[1, :, 0])
    call_model_data(handles[0], handles[3], handles[4])
    call_model_data(handles[1], handles[3], handles[4])
    call_rne(handles[2], handles[3], handles[4], handles[5])
    gravity_gather(bias, index[2], index[3, :, 0], out)
