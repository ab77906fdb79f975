"""Compiled kernels of the 500 Hz joint controller: the NumPy expressions of
:class:`~vfil.control.joint.JointController`, fused into loops over all rows and joints.

Why: on (2, 7) arrays every NumPy call costs ≈ 0.4 µs of call overhead for ≈ 14 flops, so the
controller's ≈ 30 calls per period cost more than its arithmetic (docs/performance.md). Each
kernel performs the same IEEE-754 operations on the same operands in the same order as the
expression it replaces (numba compiles without fast-math: no reassociation, no fused
multiply-add), so the results are bit-identical; ``tanh`` stays NumPy's (its SIMD
implementation need not round like libm's), called between two kernels. Saturation keeps
``np.clip``'s NaN propagation. Tested against the NumPy path, element for element.

Whether they run is :data:`vfil.jit.ENABLED`, read at every call (:mod:`vfil.jit`).
"""

from __future__ import annotations

import numpy as np

from vfil.jit import njit

__all__ = ["observers", "track", "velocity_update"]


@njit(cache=True, nogil=True)
def velocity_update(
    theta_in: np.ndarray,
    theta: np.ndarray,
    omega: np.ndarray,
    a_v: np.ndarray,
    b_v: np.ndarray,
    inv_vscale: float,
    tanh_arg: np.ndarray,
) -> None:
    """Pseudo-derivative ω ← a·ω + (Δθ·b) (rad/s), θ ← θ_in (rad), and ω/ω_c into
    ``tanh_arg`` for the Coulomb friction's tanh; all (rows, n)."""
    rows, n = theta.shape
    for r in range(rows):
        for j in range(n):
            step = (theta_in[r, j] - theta[r, j]) * b_v[j]
            w = omega[r, j] * a_v[j] + step
            omega[r, j] = w
            theta[r, j] = theta_in[r, j]
            tanh_arg[r, j] = w * inv_vscale


@njit(cache=True, nogil=True)
def observers(
    omega: np.ndarray,
    tau_ref: np.ndarray,
    model: np.ndarray,
    tanh_value: np.ndarray,
    obs_gain: np.ndarray,
    obs_blend: np.ndarray,
    viscous: np.ndarray,
    coulomb: np.ndarray,
    filters: np.ndarray,
    estimates: np.ndarray,
    gain_omega: np.ndarray,
) -> None:
    """DOB (row 0 of the stacked pair) and RFOB (row 1): with ``model`` holding gravity (N·m),
    adds viscous and Coulomb friction to it, then x ← x + (u − x)·α and τ̂ = x − g·J_n·ω."""
    rows, n = omega.shape
    for r in range(rows):
        for j in range(n):
            w = omega[r, j]
            friction_model = model[r, j] + viscous[j] * w
            friction_model = friction_model + tanh_value[r, j] * coulomb[j]
            model[r, j] = friction_model
            for s in range(2):
                go = obs_gain[s, 0, j] * w
                gain_omega[s, r, j] = go
                u = go + tau_ref[r, j]
                if s == 1:
                    u = u - friction_model
                u = u - filters[s, r, j]
                u = u * obs_blend[s, 0, j]
                x = filters[s, r, j] + u
                filters[s, r, j] = x
                estimates[s, r, j] = x - go


@njit(cache=True, nogil=True)
def track(
    theta_ref: np.ndarray,
    omega_ref: np.ndarray,
    tau_other: np.ndarray,
    theta: np.ndarray,
    omega: np.ndarray,
    tau_res: np.ndarray,
    tau_dis: np.ndarray,
    half_kp: np.ndarray,
    half_kd: np.ndarray,
    half_kf_over_j: np.ndarray,
    inertia: np.ndarray,
    limit: np.ndarray,
    neg_limit: np.ndarray,
    acc: np.ndarray,
    tau: np.ndarray,
) -> bool:
    """The 4-channel law θ̈_ref (rad/s²) into ``acc``; then, only if all of it is finite,
    τ_ref = J_n·θ̈_ref + τ̂_dis saturated (N·m) into ``tau``. Returns whether ``tau`` was
    written. The references may be views of θ, ω, τ̂_res (the other row): only ``acc`` and
    ``tau`` are written."""
    rows, n = theta.shape
    finite = True
    for r in range(rows):
        for j in range(n):
            a = (theta_ref[r, j] - theta[r, j]) * half_kp[j]
            d = (omega_ref[r, j] - omega[r, j]) * half_kd[j]
            a = a + d
            f = (tau_other[r, j] + tau_res[r, j]) * half_kf_over_j[j]
            a = a - f
            acc[r, j] = a
            if not np.isfinite(a):
                finite = False
    if not finite:
        return False
    for r in range(rows):
        for j in range(n):
            t = inertia[j] * acc[r, j] + tau_dis[r, j]
            if t < neg_limit[j]:
                t = neg_limit[j]
            if t > limit[j]:
                t = limit[j]
            tau[r, j] = t
    return True
