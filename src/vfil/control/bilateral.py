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

    def reset(self, theta_leader_rad: np.ndarray, theta_follower_rad: np.ndarray) -> None:
        """Starts both arms' observers at the given angles (rad)."""
        self.joints.reset(np.stack([theta_leader_rad, theta_follower_rad]))

    def step(
        self, theta_leader_rad: np.ndarray, theta_follower_rad: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """One control period: observe both arms, then each tracks the other; torques (N·m)."""
        angles = self._angles
        angles[0] = theta_leader_rad
        angles[1] = theta_follower_rad
        state = self.joints.observe(angles)
        other = JointState(state.theta[::-1], state.omega[::-1], state.tau[::-1])
        tau = self.joints.command(self.joints.four_channel(other))
        return tau[0], tau[1]

    def side(self, row: int) -> JointState:
        """The latest observed state of one arm (copies)."""
        j = self.joints
        return JointState(j.theta[row].copy(), j.omega[row].copy(), j.tau_res[row].copy())


class FollowerController:
    """The follower's side alone, tracking a leader state supplied from outside (e.g. a model)."""

    def __init__(self, gains: JointGains, control_period_s: float, gravity: GravityFn) -> None:
        self.joints = JointController(gains, control_period_s, gravity, rows=1)

    def reset(self, theta_rad: np.ndarray) -> None:
        """Starts the observers at the given angles (rad)."""
        self.joints.reset(theta_rad)

    def observe(self, theta_rad: np.ndarray) -> JointState:
        """Updates the follower's observers from encoder angles (rad) and returns its state."""
        s = self.joints.observe(theta_rad)
        return JointState(s.theta[0], s.omega[0], s.tau[0])

    def command(self, leader: JointState) -> np.ndarray:
        """Torque (N·m) that drives the follower toward ``leader`` with the 4-channel law."""
        reference = JointState(
            np.asarray(leader.theta).reshape(1, -1),
            np.asarray(leader.omega).reshape(1, -1),
            np.asarray(leader.tau).reshape(1, -1),
        )
        for name, value in (
            ("theta", reference.theta),
            ("omega", reference.omega),
            ("tau", reference.tau),
        ):
            if not np.isfinite(value).all():
                raise ValueError(f"leader state '{name}' is not finite: {value.ravel().tolist()}")
        return self.joints.command(self.joints.four_channel(reference))[0]
