"""4-channel bilateral control of a leader and a follower at a constant control period.

Goals: position synchronisation θ_f − θ_l → 0 and action–reaction τ_f + τ_l → 0. The leader and
the follower run the same law (:meth:`JointController.four_channel`) toward each other's state;
the follower's side takes its "leader" state as a :class:`JointState` from any source — the real
leader during teleoperation, a learned model during autonomous operation.
"""

from __future__ import annotations

import numpy as np

from vfil.control.joint import GravityFn, JointController, JointGains, JointState


class BilateralController:
    """Both arms' controllers, stacked as rows (0 = leader, 1 = follower) for vector speed."""

    LEADER = 0
    FOLLOWER = 1

    def __init__(self, gains: JointGains, control_period_s: float, gravity: GravityFn) -> None:
        self.joints = JointController(gains, control_period_s, gravity, rows=2)
        self._angles = np.zeros((2, gains.n_joints))
        j = self.joints
        # The other side's state: the rows swapped, as views of the controller's own buffers.
        self._other = (j.theta[::-1], j.omega[::-1], j.tau_res[::-1])
        self.leader_state = JointState(j.theta[0], j.omega[0], j.tau_res[0])
        self.follower_state = JointState(j.theta[1], j.omega[1], j.tau_res[1])
        n = gains.n_joints
        self._reference = (np.zeros((2, n)), np.zeros((2, n)), np.zeros((2, n)))

    def reset(self, theta_leader_rad: np.ndarray, theta_follower_rad: np.ndarray) -> None:
        """Starts both arms' observers at the given angles (rad)."""
        self.joints.reset(np.stack([theta_leader_rad, theta_follower_rad]))

    def step_into(self, angles_rad: np.ndarray) -> np.ndarray:
        """One control period from both arms' angles (rad), shape (2, n): torques (N·m), (2, n).

        The 500 Hz path: one vectorised pass over both arms on preallocated buffers. The
        returned array is the controller's buffer, overwritten by the next call.
        """
        j = self.joints
        j.observe(angles_rad)
        return self._track(*self._other)

    def observe(self, angles_rad: np.ndarray) -> None:
        """The first half of :meth:`step_into`: both arms' observers from their angles (rad);
        :attr:`leader_state` and :attr:`follower_state` (views) then hold the new states."""
        self.joints.observe(angles_rad)

    def command_tracking(self) -> np.ndarray:
        """The second half of :meth:`step_into`: each arm tracks the other; torques (N·m)."""
        return self._track(*self._other)

    def command_follower_toward(self, reference: JointState) -> np.ndarray:
        """Torques (N·m) with the follower tracking ``reference`` in place of the leader (a
        safety hold), the leader still tracking the follower (the operator feels it stop)."""
        j = self.joints
        theta, omega, tau = self._reference
        theta[0], omega[0], tau[0] = j.theta[1], j.omega[1], j.tau_res[1]
        theta[1], omega[1], tau[1] = reference.theta, reference.omega, reference.tau
        return self._track(theta, omega, tau)

    def _track(self, theta: np.ndarray, omega: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Both arms' law and saturated torques (N·m) in one pass; a non-finite θ̈_ref goes
        through as before (NaN torques, which the servos refuse)."""
        j = self.joints
        if not j.track_into(theta, omega, tau):
            j.command_into(j.acceleration_ref)
        return j.tau_ref

    def step(
        self, theta_leader_rad: np.ndarray, theta_follower_rad: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """One control period: observe both arms, then each tracks the other; torques (N·m)."""
        angles = self._angles
        angles[0] = theta_leader_rad
        angles[1] = theta_follower_rad
        tau = self.step_into(angles).copy()
        return tau[0], tau[1]

    def side(self, row: int) -> JointState:
        """The latest observed state of one arm (copies)."""
        j = self.joints
        return JointState(j.theta[row].copy(), j.omega[row].copy(), j.tau_res[row].copy())


class FollowerController:
    """The follower's side alone, tracking a leader state supplied from outside (e.g. a model)."""

    def __init__(self, gains: JointGains, control_period_s: float, gravity: GravityFn) -> None:
        self.joints = JointController(gains, control_period_s, gravity, rows=1)
        j = self.joints
        self.state = JointState(j.theta[0], j.omega[0], j.tau_res[0])
        self._torque = j.tau_ref[0]  # the row command_into writes

    def reset(self, theta_rad: np.ndarray) -> None:
        """Starts the observers at the given angles (rad)."""
        self.joints.reset(theta_rad)

    def observe(self, theta_rad: np.ndarray) -> JointState:
        """Updates the follower's observers from encoder angles (rad) and returns its state.

        The state is :attr:`state`, views of the controller's buffers (updated in place by the
        next call): copy what you keep.
        """
        self.joints.observe(theta_rad)
        return self.state

    def torque(self, leader: JointState) -> np.ndarray:
        """Torque (N·m), shape (n,), toward ``leader`` with the 4-channel law, in a buffer.

        The 500 Hz path of :meth:`command`: the returned array is the controller's buffer,
        overwritten by the next call. A non-finite leader state raises ``ValueError`` before
        any state changes.
        """
        j = self.joints
        theta, omega, tau = leader.theta, leader.omega, leader.tau
        if theta.ndim == 1:  # (n,) views as (1, n) rows
            theta, omega, tau = theta[None], omega[None], tau[None]
        # Any non-finite input makes θ̈_ref non-finite: τ_ref is then left as it was.
        if not j.track_into(theta, omega, tau):
            _check_finite(leader)
            j.command_into(j.acceleration_ref)  # non-finite only through the controller's own state
        return self._torque

    def command(self, leader: JointState) -> np.ndarray:
        """Torque (N·m) that drives the follower toward ``leader`` with the 4-channel law."""
        return self.torque(leader).copy()


def _check_finite(leader: JointState) -> None:
    """Raises ``ValueError`` naming the first non-finite part of a leader state."""
    for name in ("theta", "omega", "tau"):
        value = np.asarray(getattr(leader, name))
        if not np.isfinite(value).all():
            raise ValueError(f"leader state '{name}' is not finite: {value.ravel().tolist()}")
