"""The 500 Hz loop as it was before the preallocated fast path (main at 3f8be73), for comparison.

Each method below is the old code verbatim, bound to today's objects (they keep the attributes
it reads), so that a test can run the old arithmetic and the new side by side and demand equal
bits. Nothing here is used by the library.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from vfil.control.joint import JointController, JointState
from vfil.rig import RigConfig
from vfil.robot.crane_x7 import N_CONTROLLED
from vfil.robot.dynamics import GravityModel
from vfil.robot.interface import UnsafeCommandError
from vfil.robot.sim import BilateralSim
from vfil.runtime.leaders import LeaderSource, PolicyError


class ReferenceGravity(GravityModel):
    """GravityModel.__call__ as it was (and no ``into``, so the controller calls it)."""

    into = None  # type: ignore[assignment]

    def __call__(self, theta_rad: np.ndarray) -> np.ndarray:
        theta = np.asarray(theta_rad, dtype=float)
        rows = theta.reshape(-1, N_CONTROLLED)
        k = rows.shape[0]
        if k > self.rows:
            raise ValueError(f"GravityModel built for {self.rows} arm(s), got {k}")
        m, d = self._model, self._data
        d.qpos[self._qadr[:k]] = rows
        d.qpos[self._finger_b_q[:k]] = rows[:, -1]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_rne(m, d, 0, self._bias)
        out = self._bias[self._dofadr[:k]]
        out[:, -1] += self._bias[self._finger_b_dof[:k]]
        return out.reshape(theta.shape)


class ReferenceJointController(JointController):
    """JointController.observe, command and four_channel as they were."""

    def observe(self, theta_rad: np.ndarray) -> JointState:
        theta = np.asarray(theta_rad, dtype=float).reshape(self.theta.shape)
        if not self._initialised:
            self._initialise(theta)
        omega, tmp = self.omega, self._tmp
        np.subtract(theta, self.theta, out=tmp)
        tmp *= self._b_v
        omega *= self._a_v
        omega += tmp
        self.theta[:] = theta
        gain_omega = np.multiply(self._obs_gain, omega, out=self._gain_omega)
        inputs = np.add(gain_omega, self.tau_ref, out=self._inputs)
        model = self._gravity(theta)
        model += self._viscous * omega
        model += self._coulomb * np.tanh(omega * self._inv_vscale)
        inputs[1] -= model
        inputs -= self._filters
        inputs *= self._obs_blend
        self._filters += inputs
        np.subtract(self._filters, gain_omega, out=self._estimates)
        return JointState(self.theta, self.omega, self.tau_res)

    def command(self, acceleration_ref: np.ndarray) -> np.ndarray:
        tau = self._J * acceleration_ref
        tau += self.tau_dis
        np.clip(tau, -self._limit, self._limit, out=tau)
        self.tau_ref[:] = tau
        return tau

    def four_channel(self, reference: JointState) -> np.ndarray:
        acc = self._half_kp * (reference.theta - self.theta)
        acc += self._half_kd * (reference.omega - self.omega)
        acc -= self._half_kf_over_J * (reference.tau + self.tau_res)
        return acc


class ReferenceSim(BilateralSim):
    """BilateralSim's per-period methods as they were: fresh arrays every step."""

    def _read_encoders(self) -> None:
        q = self.data.qpos[self._qadr]
        if self._counts_per_rad:
            q *= self._counts_per_rad
            np.rint(q, out=q)
            q /= self._counts_per_rad
        self._encoders = q

    def _encoder(self, arm: int) -> np.ndarray:
        return self._encoders[arm].copy()

    def _set_command(self, arm: int, torque_nm: np.ndarray) -> None:
        tau = np.asarray(torque_nm, dtype=float)
        if tau.shape != (N_CONTROLLED,):
            raise ValueError("bad shape")
        if not math.isfinite(tau.sum()):
            self._refuse(arm, tau)
        self._command[arm] = tau

    def _servo_torques(self) -> np.ndarray:
        if self._quantize_torque:
            tau = self._command * self._inv_lsb
            np.rint(tau, out=tau)
            tau *= self._lsb
        else:
            tau = self._command.copy()
        if self._holding.any():
            d = self.data
            for arm in np.flatnonzero(self._holding):
                q = d.qpos[self._qadr[arm]]
                qd = d.qvel[self._dofadr[arm]]
                tau[arm] = (
                    self._hold_kp * (self._hold_angles[arm] - q)
                    - self._hold_kd * qd
                    + d.qfrc_bias[self._dofadr[arm]]
                )
        if self.config.sensors.torque_noise_std_nm:
            tau += self._next_noise()
        np.clip(tau, -self._limits2, self._limits2, out=tau)
        return tau

    def step(self) -> None:
        tau = self._servo_torques()
        self.applied_torque_nm = tau
        self.data.ctrl[: self._n_arms * N_CONTROLLED] = tau.ravel()
        mujoco.mj_step(self.model, self.data, nstep=self.config.substeps)
        self._steps += 1
        if not math.isfinite(self.data.qpos.sum()):
            raise FloatingPointError(f"simulation diverged at t={self.time_s:.3f} s")
        self._read_encoders()


class ReferenceRig:
    """The old Rig: ReferenceSim, ReferenceGravity and the old bilateral step."""

    def __init__(self, config: RigConfig) -> None:
        self.config = config
        self.sim = ReferenceSim(config.sim)
        self.gravity = ReferenceGravity(config.sim.arm, config.control.gravity_mass_scale, rows=2)
        self.gains = config.control.gains(config.sim.arm)
        period = self.sim.control_period_s
        self.joints: ReferenceJointController | None = None
        self._angles = np.zeros((2, N_CONTROLLED))
        if self.sim.leader is not None:
            self.joints = ReferenceJointController(self.gains, period, self.gravity, rows=2)
            self.joints.reset(
                np.stack(
                    [self.sim.leader.read_joint_angles(), self.sim.follower.read_joint_angles()]
                )
            )

    def bilateral_step(self) -> tuple[np.ndarray, np.ndarray]:
        """Old Rig.bilateral_step with old BilateralController.step inside."""
        sim, joints = self.sim, self.joints
        assert joints is not None and sim.leader is not None
        angles = self._angles
        angles[0] = sim.leader.read_joint_angles()
        angles[1] = sim.follower.read_joint_angles()
        state = joints.observe(angles)
        other = JointState(state.theta[::-1], state.omega[::-1], state.tau[::-1])
        tau = joints.command(joints.four_channel(other))
        tau_l, tau_f = tau[0], tau[1]
        sim.leader.command_joint_torques(tau_l)
        sim.follower.command_joint_torques(tau_f)
        sim.step()
        return tau_l, tau_f

    def follower_joints(self) -> ReferenceJointController:
        """The old FollowerController's JointController, started at the present angles."""
        joints = ReferenceJointController(
            self.gains, self.sim.control_period_s, self.gravity, rows=1
        )
        joints.reset(self.sim.follower.read_joint_angles())
        return joints


def reference_autonomous_run(
    rig: ReferenceRig, leader: LeaderSource, n_steps: int, on_step
) -> str | None:
    """The old AutonomousLoop.run (not real time) with the old FollowerController inside."""
    joints = rig.follower_joints()
    follower = rig.sim.follower

    def observe() -> JointState:
        s = joints.observe(follower.read_joint_angles())
        return JointState(s.theta[0], s.omega[0], s.tau[0])

    def command(ref: JointState) -> np.ndarray:
        reference = JointState(
            np.asarray(ref.theta).reshape(1, -1),
            np.asarray(ref.omega).reshape(1, -1),
            np.asarray(ref.tau).reshape(1, -1),
        )
        for name, value in (
            ("theta", reference.theta),
            ("omega", reference.omega),
            ("tau", reference.tau),
        ):
            if not np.isfinite(value).all():
                raise ValueError(f"leader state '{name}' is not finite: {value.ravel().tolist()}")
        return joints.command(joints.four_channel(reference))[0]

    state = observe()
    leader.start(state)
    failure = None
    try:
        for k in range(n_steps):
            if k:
                state = observe()
            try:
                cmd = leader.command(k, state)
                follower.command_joint_torques(command(cmd))
                rig.sim.step()
            except (PolicyError, ValueError, UnsafeCommandError, FloatingPointError) as exc:
                failure = f"t={k * 0.002:.3f} s: {type(exc).__name__}: {exc}"
                follower.hold()
                break
            on_step(k, state, cmd)
    finally:
        leader.close()
    return failure
