"""Compiled kernels of the 500 Hz joint controller: the NumPy expressions of
:class:`~vfil.control.joint.JointController`, fused into loops over all rows and joints.

Why: on (2, 7) arrays every NumPy call costs ≈ 0.4 µs of call overhead for ≈ 14 flops, so the
controller's ≈ 30 calls per period cost more than its arithmetic (docs/performance.md). Each
kernel performs the same IEEE-754 operations on the same operands in the same order as the
expression it replaces (numba compiles without fast-math: no reassociation, no fused
multiply-add), so the results are bit-identical; ``tanh`` stays NumPy's (its SIMD
implementation need not round like libm's), called between two kernels. Saturation keeps
``np.clip``'s NaN propagation. Tested against the NumPy path, element for element.

The controller keeps its per-joint constants in one (N_CONSTANTS, n) block and its state and
work buffers in one (N_BUFFERS, rows, n) block (the row names below); each kernel takes the
blocks whole, because each array argument costs ≈ 0.09 µs of numba's dispatch.

Whether they run is :data:`vfil.jit.ENABLED`, read at every call (:mod:`vfil.jit`).
"""

from __future__ import annotations

import numpy as np

from vfil.jit import njit

__all__ = ["N_BUFFERS", "N_CONSTANTS", "observers", "track", "velocity_update"]

# Rows of the constants block, (N_CONSTANTS, n): per-joint values.
A_V, B_V = 0, 1  # the pseudo-derivative's a and (1 − a)/T (1/s)
OBS_GAIN = 2  # two rows: g·J_n of the DOB, then of the RFOB (N·m·s/rad)
OBS_BLEND = 4  # two rows: 1 − exp(−g·T) of the DOB, then of the RFOB
HALF_KP, HALF_KD, HALF_KF_OVER_J = 6, 7, 8  # the 4-channel law's halved gains
INERTIA = 9  # J_n (kg·m²)
LIMIT, NEG_LIMIT = 10, 11  # the torque limit and its negative (N·m)
VISCOUS, COULOMB = 12, 13  # the friction model (N·m·s/rad, N·m)
N_CONSTANTS = 14

# Rows of the buffers block, (N_BUFFERS, rows, n).
THETA, OMEGA, TAU_REF = 0, 1, 2  # θ (rad), ω (rad/s), the last τ_ref (N·m)
FILTERS = 3  # two rows: the DOB's and the RFOB's filter states (N·m)
ESTIMATES = 5  # two rows: τ̂_dis, then τ̂_res (N·m)
GAIN_OMEGA = 7  # two rows: g·J_n·ω of each observer (N·m)
TMP = 9  # ω/ω_c, then its tanh (between two kernels)
MODEL = 10  # modelled gravity + friction (N·m)
ACC = 11  # θ̈_ref (rad/s²)
N_BUFFERS = 12


@njit(cache=True, nogil=True)
def velocity_update(
    theta_in: np.ndarray, buffers: np.ndarray, constants: np.ndarray, inv_vscale: float
) -> None:
    """Pseudo-derivative ω ← a·ω + (Δθ·b) (rad/s), θ ← θ_in (rad), and ω/ω_c into the TMP
    rows for the Coulomb friction's tanh; ``theta_in`` is (rows, n)."""
    rows, n = theta_in.shape
    for r in range(rows):
        for j in range(n):
            step = (theta_in[r, j] - buffers[THETA, r, j]) * constants[B_V, j]
            w = buffers[OMEGA, r, j] * constants[A_V, j] + step
            buffers[OMEGA, r, j] = w
            buffers[THETA, r, j] = theta_in[r, j]
            buffers[TMP, r, j] = w * inv_vscale


@njit(cache=True, nogil=True)
def observers(buffers: np.ndarray, constants: np.ndarray) -> None:
    """DOB (filter 0) and RFOB (filter 1): with the MODEL rows holding gravity (N·m), adds
    viscous and Coulomb friction (TMP holding the tanh) to it, then x ← x + (u − x)·α and
    τ̂ = x − g·J_n·ω."""
    rows, n = buffers.shape[1], buffers.shape[2]
    for r in range(rows):
        for j in range(n):
            w = buffers[OMEGA, r, j]
            friction_model = buffers[MODEL, r, j] + constants[VISCOUS, j] * w
            friction_model = friction_model + buffers[TMP, r, j] * constants[COULOMB, j]
            buffers[MODEL, r, j] = friction_model
            for s in range(2):
                go = constants[OBS_GAIN + s, j] * w
                buffers[GAIN_OMEGA + s, r, j] = go
                u = go + buffers[TAU_REF, r, j]
                if s == 1:
                    u = u - friction_model
                u = u - buffers[FILTERS + s, r, j]
                u = u * constants[OBS_BLEND + s, j]
                x = buffers[FILTERS + s, r, j] + u
                buffers[FILTERS + s, r, j] = x
                buffers[ESTIMATES + s, r, j] = x - go


@njit(cache=True, nogil=True)
def track(
    theta_ref: np.ndarray,
    omega_ref: np.ndarray,
    tau_other: np.ndarray,
    buffers: np.ndarray,
    constants: np.ndarray,
) -> bool:
    """The 4-channel law θ̈_ref (rad/s²) into the ACC rows; then, only if all of it is finite,
    τ_ref = J_n·θ̈_ref + τ̂_dis saturated (N·m) into the TAU_REF rows. Returns whether τ_ref
    was written. The references may be views of θ, ω, τ̂_res (the other row): only ACC and
    TAU_REF are written."""
    rows, n = theta_ref.shape
    finite = True
    for r in range(rows):
        for j in range(n):
            a = (theta_ref[r, j] - buffers[THETA, r, j]) * constants[HALF_KP, j]
            d = (omega_ref[r, j] - buffers[OMEGA, r, j]) * constants[HALF_KD, j]
            a = a + d
            f = (tau_other[r, j] + buffers[ESTIMATES + 1, r, j]) * constants[HALF_KF_OVER_J, j]
            a = a - f
            buffers[ACC, r, j] = a
            if not np.isfinite(a):
                finite = False
    if not finite:
        return False
    for r in range(rows):
        for j in range(n):
            t = constants[INERTIA, j] * buffers[ACC, r, j] + buffers[ESTIMATES, r, j]
            if t < constants[NEG_LIMIT, j]:
                t = constants[NEG_LIMIT, j]
            if t > constants[LIMIT, j]:
                t = constants[LIMIT, j]
            buffers[TAU_REF, r, j] = t
    return True
