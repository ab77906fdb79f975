"""The assembled rig: an arm pair, its nominal model and the tuned controller gains.

This is where robot (the arms) and control (the law) meet; teleoperation, the runtime and the
evaluation build their loops from it. The pair is any :class:`~vfil.robot.interface.ArmPair`;
:class:`RigConfig` describes the simulated one.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from vfil.control.bilateral import BilateralController, FollowerController
from vfil.control.joint import JointGains
from vfil.robot.crane_x7 import ArmParameters
from vfil.robot.dynamics import GravityModel
from vfil.robot.interface import ArmPair
from vfil.robot.sim import BilateralSim, SimConfig
from vfil.supervisor import Supervisor, SupervisorStop

#: Gains tuned for the simulated arm (order j1 j2 j4 j5 j6 j7 gripper); see docs/control.md.
#: Start: RT's public bilateral code (reference §4.2): J_n 0.0123 0.113 0.04 0.0057 0.0066
#: 0.0063 0.0069, Kp 256 196 144 289 324 144 324, Kd 40 28 24 34 36 24 36,
#: Kf 0.7 0.7 1 0.8 1 0.8 1, g 15–20 rad/s. Our simulated encoder and current path are cleaner
#: than the real servos', so the bandwidths go up; J_n of j1, j2, j4 is the total inertia at the
#: wiping pose (the public J_n of j1 is the arm-folded value, 5x too small when reaching out).
NOMINAL_INERTIA = (0.05, 0.10, 0.037, 0.0059, 0.0066, 0.0063, 0.0069)
KP = (900.0,) * 7
KD = (60.0,) * 7
KF = (1.0,) * 7
DOB_CUTOFF = (40.0,) * 7
RFOB_CUTOFF = (40.0,) * 7
VELOCITY_CUTOFF = (60.0,) * 7


@dataclass(frozen=True)
class ControlConfig:
    """Controller gains (per joint, order of CONTROLLED_JOINTS) and the gravity model's error."""

    kp: tuple[float, ...] = KP
    kd: tuple[float, ...] = KD
    kf: tuple[float, ...] = KF
    dob_cutoff_rad_s: tuple[float, ...] = DOB_CUTOFF
    rfob_cutoff_rad_s: tuple[float, ...] = RFOB_CUTOFF
    velocity_cutoff_rad_s: tuple[float, ...] = VELOCITY_CUTOFF
    gravity_mass_scale: float = 1.0
    nominal_inertia: tuple[float, ...] | None = NOMINAL_INERTIA

    def gains(self, arm: ArmParameters) -> JointGains:
        """JointGains for an arm: our gains plus the arm's nominal inertia, friction and limits."""
        return JointGains(
            nominal_inertia=self.nominal_inertia or arm.nominal_inertia,
            kp=self.kp,
            kd=self.kd,
            kf=self.kf,
            dob_cutoff_rad_s=self.dob_cutoff_rad_s,
            rfob_cutoff_rad_s=self.rfob_cutoff_rad_s,
            velocity_cutoff_rad_s=self.velocity_cutoff_rad_s,
            torque_limit_nm=tuple(float(v) for v in arm.torque_limits_nm),
            viscous_friction=arm.viscous_friction,
            coulomb_friction_nm=arm.coulomb_friction_nm,
        )


@dataclass(frozen=True)
class RigConfig:
    """Simulator plus controller settings."""

    sim: SimConfig = field(default_factory=SimConfig)
    control: ControlConfig = field(default_factory=ControlConfig)

    def with_seed(self, seed: int) -> RigConfig:
        """The same rig with another seed."""
        return replace(self, sim=replace(self.sim, seed=seed))


class Rig:
    """An arm pair with its tuned bilateral controller, ready to step.

    ``pair`` is any :class:`~vfil.robot.interface.ArmPair` — a lab's own hardware, or the
    simulator (:class:`~vfil.robot.sim.BilateralSim`), which a :class:`RigConfig` (or nothing)
    builds. The controller's nominal model (gains, gravity, friction) comes from the follower's
    own :attr:`~vfil.robot.interface.Arm.parameters`.

    In teleoperation the safety supervisor (:mod:`vfil.supervisor`) sits between the leader (a
    human's arm) and the follower's controller, as it does for a model in the autonomous loop:
    a leader state outside its envelope makes the follower hold the last safe one (the leader
    goes on tracking the follower); a stop puts the follower in its servo hold and raises
    :class:`~vfil.supervisor.SupervisorStop`. ``supervisor=None`` takes the default limits;
    pass ``Supervisor(SupervisorConfig.preset("off"))`` to run without.
    """

    def __init__(
        self,
        pair: ArmPair | RigConfig | None = None,
        control: ControlConfig | None = None,
        supervisor: Supervisor | None = None,
    ) -> None:
        if pair is None or isinstance(pair, RigConfig):
            config = pair or RigConfig()
            if control is not None:
                config = replace(config, control=control)
            pair = BilateralSim(config.sim)
            control = config.control
        self.pair: ArmPair = pair
        self.control = control or ControlConfig()
        arm = pair.follower.parameters
        # One copy of the arm per arm of the pair: a follower-only world's observer pays for
        # one arm's kinematics and RNE, not two (the same numbers: the copies are independent).
        self.gravity = GravityModel(arm, self.control.gravity_mass_scale, rows=len(pair.arms))
        self.gains = self.control.gains(arm)
        self.bilateral: BilateralController | None = None
        self._angles = np.zeros((len(pair.arms), len(pair.follower.joint_names)))
        if pair.leader is not None:  # a follower-only world runs autonomously
            self.bilateral = BilateralController(self.gains, pair.control_period_s, self.gravity)
            self.bilateral.reset(pair.leader.read_joint_angles(), pair.follower.read_joint_angles())
        self.supervisor = supervisor if supervisor is not None else Supervisor()
        if self.bilateral is not None:
            self.supervisor.start(self.bilateral.follower_state)

    @property
    def sim(self) -> BilateralSim:
        """The simulated pair (its ground truth and external forces); refused on hardware."""
        if not isinstance(self.pair, BilateralSim):
            raise TypeError(f"this rig's arm pair is a {type(self.pair).__name__}, not simulated")
        return self.pair

    @property
    def config(self) -> RigConfig:
        """The simulated rig's configuration."""
        return RigConfig(sim=self.sim.config, control=self.control)

    def follower_controller(self) -> FollowerController:
        """A follower-only controller (for autonomous operation) started at the present angles."""
        pair = self.pair
        ctrl = FollowerController(self.gains, pair.control_period_s, self.gravity)
        ctrl.reset(pair.follower.read_joint_angles())
        return ctrl

    def bilateral_step(self) -> tuple[np.ndarray, np.ndarray]:
        """One 4-channel period: read encoders, control, command, advance the world.

        Returns the leader's and the follower's torque commands (N·m), copies.
        """
        tau = self.bilateral_step_into().copy()
        return tau[0], tau[1]

    def bilateral_step_into(self) -> np.ndarray:
        """:meth:`bilateral_step` without allocating: torques (N·m), (2, 7), in a buffer.

        The 500 Hz path: the encoders' buffer straight into the controller, its torque buffer
        straight into the servos. The returned array is overwritten by the next step.
        """
        pair, bilateral = self.pair, self.bilateral
        if bilateral is None:
            raise RuntimeError("this rig has no leader arm: build it with include_leader=True")
        if isinstance(pair, BilateralSim):
            angles = pair.encoder_angles_rad  # a read-only view, no copy
            control_step = pair.step_count
        else:
            angles = pair.read_angles_into(self._angles)
            control_step = round(pair.time_s / pair.control_period_s)
        bilateral.observe(angles)
        leader = bilateral.leader_state
        try:
            reference = self.supervisor.check(control_step, bilateral.follower_state, leader)
        except SupervisorStop:
            pair.follower.hold()
            raise
        if reference is leader:
            tau = bilateral.command_tracking()
        else:
            tau = bilateral.command_follower_toward(reference)
        pair.command_all(tau)
        pair.step()
        return tau
