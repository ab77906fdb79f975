"""Acceleration-based joint control with a disturbance observer and a reaction force observer.

Per joint (the paper's Fig. "controller"), vectorised over joints and over arms (arrays of shape
(rows, n_joints)):

* velocity by pseudo-differentiation, ω = g_v·s/(s + g_v)·θ;
* DOB: τ̂_dis = g/(s + g)·(τ_ref + g·J_n·ω) − g·J_n·ω, the total disturbance (load, gravity,
  friction, inertia error);
* RFOB: τ̂_res = g_r/(s + g_r)·(τ_ref + g_r·J_n·ω − τ_g(θ) − τ_fric(ω)) − g_r·J_n·ω, the
  disturbance minus modelled gravity and friction: the torque the joint exerts on its
  surroundings (operator or environment), i.e. minus the external torque applied to it;
* τ_ref = J_n·θ̈_ref + τ̂_dis, saturated at the servo limit (the observers see the saturated
  value, so they do not wind up).

Each first-order filter is discretised exactly for a zero-order-held input: x ← α·x + (1−α)·u
with α = exp(−g·T). The module knows nothing about simulators: angles come in, torques go out.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from vfil import jit
from vfil.control import kernels

#: Gravity torque (N·m) of angles (rad), shape (rows, n_joints) in and out. An object that also
#: has ``into(theta, out)`` (as :class:`vfil.robot.dynamics.GravityModel`) is asked to write into
#: the controller's buffer instead, with the same numbers.
GravityFn = Callable[[np.ndarray], np.ndarray]


def _per_joint(name: str, values: tuple[float, ...], n: int, positive: bool = False) -> None:
    if len(values) != n:
        raise ValueError(f"JointGains.{name}: expected {n} values, got {len(values)}")
    for v in values:
        if not math.isfinite(v) or v < 0 or (positive and v == 0):
            allowed = "> 0" if positive else ">= 0"
            raise ValueError(
                f"JointGains.{name}: value {v!r} not allowed (must be finite, {allowed})"
            )


@dataclass(frozen=True)
class JointGains:
    """Gains and nominal model of the joint controllers, one value per joint (SI units).

    ``kp`` (1/s²), ``kd`` (1/s) and ``kf`` (dimensionless) are the 4-channel gains; the
    ``*_cutoff_rad_s`` are the observers' and pseudo-derivative's cutoffs g (rad/s).
    """

    nominal_inertia: tuple[float, ...]
    kp: tuple[float, ...]
    kd: tuple[float, ...]
    kf: tuple[float, ...]
    dob_cutoff_rad_s: tuple[float, ...]
    rfob_cutoff_rad_s: tuple[float, ...]
    velocity_cutoff_rad_s: tuple[float, ...]
    torque_limit_nm: tuple[float, ...]
    viscous_friction: tuple[float, ...]
    coulomb_friction_nm: tuple[float, ...]
    coulomb_velocity_scale_rad_s: float = 0.02

    def __post_init__(self) -> None:
        n = len(self.nominal_inertia)
        for name in (
            "nominal_inertia",
            "dob_cutoff_rad_s",
            "rfob_cutoff_rad_s",
            "velocity_cutoff_rad_s",
            "torque_limit_nm",
        ):
            _per_joint(name, getattr(self, name), n, positive=True)
        for name in ("kp", "kd", "kf", "viscous_friction", "coulomb_friction_nm"):
            _per_joint(name, getattr(self, name), n)
        if not self.coulomb_velocity_scale_rad_s > 0:
            raise ValueError("JointGains.coulomb_velocity_scale_rad_s must be > 0")

    @property
    def n_joints(self) -> int:
        """Number of joints these gains describe."""
        return len(self.nominal_inertia)


@dataclass(frozen=True)
class JointState:
    """What one side of a bilateral pair tells the other: angle (rad), velocity (rad/s),
    reaction torque (N·m); arrays of shape (n_joints,) or (rows, n_joints)."""

    theta: np.ndarray
    omega: np.ndarray
    tau: np.ndarray


class JointController:
    """Observers plus the acceleration-based torque law for ``rows`` arms at once."""

    def __init__(
        self,
        gains: JointGains,
        control_period_s: float,
        gravity: GravityFn,
        rows: int = 1,
    ) -> None:
        if not (control_period_s > 0 and math.isfinite(control_period_s)):
            raise ValueError(f"control_period_s={control_period_s!r}: must be finite and > 0")
        self.gains = gains
        self.control_period_s = control_period_s
        self.rows = rows
        self._gravity = gravity
        shape = (rows, gains.n_joints)
        g = np.asarray(gains.dob_cutoff_rad_s)
        gr = np.asarray(gains.rfob_cutoff_rad_s)
        gv = np.asarray(gains.velocity_cutoff_rad_s)
        n = gains.n_joints
        # The per-joint constants, one row each, in one block: a compiled kernel reads them all
        # through one argument (vfil.control.kernels); the names below are views of its rows.
        c = self._constants = np.zeros((kernels.N_CONSTANTS, n))
        c[kernels.INERTIA] = np.asarray(gains.nominal_inertia, dtype=float)
        self._J = c[kernels.INERTIA]
        c[kernels.A_V] = np.exp(-gv * control_period_s)
        self._a_v = c[kernels.A_V]
        c[kernels.B_V] = (1.0 - self._a_v) / control_period_s
        self._b_v = c[kernels.B_V]
        # The DOB (row 0) and the RFOB (row 1) are one stacked pair of first-order filters.
        gain = kernels.OBS_GAIN
        c[gain : gain + 2] = np.stack([g * self._J, gr * self._J])
        self._obs_gain = c[gain : gain + 2][:, None, :]
        blend = kernels.OBS_BLEND
        c[blend : blend + 2] = 1.0 - np.exp(-np.stack([g, gr]) * control_period_s)
        self._obs_blend = c[blend : blend + 2][:, None, :]
        c[kernels.HALF_KP] = 0.5 * np.asarray(gains.kp)
        self._half_kp = c[kernels.HALF_KP]
        c[kernels.HALF_KD] = 0.5 * np.asarray(gains.kd)
        self._half_kd = c[kernels.HALF_KD]
        c[kernels.HALF_KF_OVER_J] = 0.5 * np.asarray(gains.kf) / self._J
        self._half_kf_over_J = c[kernels.HALF_KF_OVER_J]
        c[kernels.LIMIT] = np.asarray(gains.torque_limit_nm, dtype=float)
        self._limit = c[kernels.LIMIT]
        c[kernels.VISCOUS] = np.asarray(gains.viscous_friction)
        self._viscous = c[kernels.VISCOUS]
        c[kernels.COULOMB] = np.asarray(gains.coulomb_friction_nm)
        self._coulomb = c[kernels.COULOMB]
        self._inv_vscale = 1.0 / gains.coulomb_velocity_scale_rad_s
        c[kernels.NEG_LIMIT] = -self._limit
        self._neg_limit = c[kernels.NEG_LIMIT]
        # The state and work buffers, likewise one (N_BUFFERS, rows, n) block of named views.
        b = self._buffers = np.zeros((kernels.N_BUFFERS, *shape))
        self.theta = b[kernels.THETA]
        self.omega = b[kernels.OMEGA]
        self.tau_ref = b[kernels.TAU_REF]
        self._filters = b[kernels.FILTERS : kernels.FILTERS + 2]
        self._estimates = b[kernels.ESTIMATES : kernels.ESTIMATES + 2]
        self.tau_dis = self._estimates[0]  # views: updated in place by observe()
        self.tau_res = self._estimates[1]
        self._gain_omega = b[kernels.GAIN_OMEGA : kernels.GAIN_OMEGA + 2]
        self._inputs = np.zeros((2, *shape))
        self._tmp = b[kernels.TMP]
        self._model = b[kernels.MODEL]  # modelled gravity + friction (N·m)
        self._acc = b[kernels.ACC]  # θ̈_ref of the last four_channel_into (rad/s²)
        self._gravity_into: Callable[[np.ndarray, np.ndarray], object] | None = getattr(
            gravity, "into", None
        )
        self.state = JointState(self.theta, self.omega, self.tau_res)
        self._initialised = False

    def reset(self, theta_rad: np.ndarray | None = None) -> None:
        """Forgets all filter states; the next observation initialises them."""
        for arr in (self.omega, self.tau_ref, self._filters, self._estimates):
            arr.fill(0.0)
        self._initialised = False
        if theta_rad is not None:
            self._initialise(np.asarray(theta_rad, dtype=float).reshape(self.theta.shape))

    def _initialise(self, theta: np.ndarray) -> None:
        # Start the observers at the static gravity load so nothing jumps at t = 0.
        self.theta[:] = theta
        gravity = self._gravity(theta)
        self._filters[0] = gravity
        self._estimates[0] = gravity
        self.tau_ref[:] = gravity
        self._initialised = True

    def observe(self, theta_rad: np.ndarray) -> JointState:
        """Updates velocity and both observers from new encoder angles (rad); returns the state.

        The state is :attr:`state`, whose arrays are this controller's buffers (updated in
        place by the next call): copy what you keep.
        """
        theta = np.asarray(theta_rad, dtype=float)
        if theta.shape != self.theta.shape:
            theta = theta.reshape(self.theta.shape)
        if not self._initialised:
            self._initialise(theta)
        if jit.ENABLED:
            # The same arithmetic as below in two compiled passes around NumPy's tanh.
            buffers, constants = self._buffers, self._constants
            kernels.velocity_update(theta, buffers, constants, self._inv_vscale)
            np.tanh(self._tmp, out=self._tmp)
            model = self._model
            if self._gravity_into is not None:
                self._gravity_into(self.theta, model)
            else:
                np.copyto(model, self._gravity(self.theta))
            kernels.observers(buffers, constants)
            return self.state
        omega, tmp, model = self.omega, self._tmp, self._model
        # Pseudo-derivative: ω ← a·ω + (1−a)/T·Δθ.
        np.subtract(theta, self.theta, out=tmp)
        tmp *= self._b_v
        omega *= self._a_v
        omega += tmp
        np.copyto(self.theta, theta)
        # Filter inputs: τ_ref + g·J_n·ω for the DOB; minus modelled gravity and friction for
        # the RFOB. τ_ref is the (saturated) torque applied over the last period.
        gain_omega = np.multiply(self._obs_gain, omega, out=self._gain_omega)
        inputs = np.add(gain_omega, self.tau_ref, out=self._inputs)
        if self._gravity_into is not None:
            self._gravity_into(theta, model)
        else:
            np.copyto(model, self._gravity(theta))
        np.multiply(self._viscous, omega, out=tmp)
        model += tmp
        np.multiply(omega, self._inv_vscale, out=tmp)
        np.tanh(tmp, out=tmp)
        tmp *= self._coulomb
        model += tmp
        inputs[1] -= model
        # x ← α·x + (1−α)·u, then τ̂ = x − g·J_n·ω.
        inputs -= self._filters
        inputs *= self._obs_blend
        self._filters += inputs
        np.subtract(self._filters, gain_omega, out=self._estimates)
        return self.state

    @property
    def acceleration_ref(self) -> np.ndarray:
        """θ̈_ref (rad/s²) of the last :meth:`four_channel_into` or :meth:`track_into` (a buffer)."""
        return self._acc

    def track_into(self, theta_ref: np.ndarray, omega_ref: np.ndarray, tau_ref: np.ndarray) -> bool:
        """:meth:`four_channel_into` then, only if every θ̈_ref is finite, :meth:`command_into`:
        the 500 Hz path in one pass. References are (rows, n) arrays (rad, rad/s, N·m); returns
        whether τ_ref was written (θ̈_ref is in :attr:`acceleration_ref` either way)."""
        if jit.ENABLED:
            return kernels.track(theta_ref, omega_ref, tau_ref, self._buffers, self._constants)
        acc = self.four_channel_into(theta_ref, omega_ref, tau_ref)
        if not math.isfinite(np.add.reduce(acc, axis=None)):
            return False
        self.command_into(acc)
        return True

    def command_into(self, acceleration_ref: np.ndarray) -> np.ndarray:
        """τ_ref = J_n·θ̈_ref + τ̂_dis, saturated (N·m), written into :attr:`tau_ref` (returned).

        The returned array is the controller's buffer, overwritten by the next call.
        """
        tau = np.multiply(self._J, acceleration_ref, out=self.tau_ref)
        tau += self.tau_dis
        # np.clip's arithmetic (max with the lower limit, then min with the upper), without
        # its Python wrapper; NaN propagates as through np.clip.
        np.maximum(tau, self._neg_limit, out=tau)
        np.minimum(tau, self._limit, out=tau)
        return tau

    def command(self, acceleration_ref: np.ndarray) -> np.ndarray:
        """τ_ref = J_n·θ̈_ref + τ̂_dis, saturated at the servo limit (N·m); remembered for the DOB."""
        acc = np.asarray(acceleration_ref)
        tau = self.command_into(acc)
        return tau.reshape(np.broadcast_shapes(self._J.shape, acc.shape)).copy()

    def four_channel_into(
        self, theta_ref: np.ndarray, omega_ref: np.ndarray, tau_ref: np.ndarray
    ) -> np.ndarray:
        """θ̈_ref (rad/s²) of :meth:`four_channel` from the other side's θ, ω, τ, in a buffer.

        The returned array is the controller's buffer, overwritten by the next call.
        """
        acc, tmp = self._acc, self._tmp
        np.subtract(theta_ref, self.theta, out=acc)
        acc *= self._half_kp
        np.subtract(omega_ref, self.omega, out=tmp)
        tmp *= self._half_kd
        acc += tmp
        np.add(tau_ref, self.tau_res, out=tmp)
        tmp *= self._half_kf_over_J
        acc -= tmp
        return acc

    def four_channel(self, reference: JointState) -> np.ndarray:
        """4-channel law toward ``reference`` (the other side's state); returns θ̈_ref (rad/s²).

        θ̈_ref = ½·Kp·(θ_ref − θ) + ½·Kd·(ω_ref − ω) − ½·(Kf/J_n)·(τ_ref + τ̂_res): position
        synchronisation and action–reaction, the same law on the leader and the follower.
        """
        return self.four_channel_into(reference.theta, reference.omega, reference.tau).copy()

    def position_control(
        self, theta_ref: np.ndarray, omega_ref: np.ndarray | None = None
    ) -> np.ndarray:
        """Plain PD acceleration toward a position (rad) and velocity (rad/s): θ̈_ref (rad/s²)."""
        acc = 2.0 * self._half_kp * (theta_ref - self.theta)
        if omega_ref is None:
            acc -= 2.0 * self._half_kd * self.omega
        else:
            acc += 2.0 * self._half_kd * (omega_ref - self.omega)
        return acc
