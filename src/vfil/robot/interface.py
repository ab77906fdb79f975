"""The robot interface that a simulated arm and a real CRANE-X7 both implement.

An arm reads joint angles as its encoders give them and takes torque (current) commands; that is
all a controller may see. True velocities, true torques and contact forces are the simulator's
ground truth and live elsewhere (see :class:`vfil.robot.sim.GroundTruth`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np


class UnsafeCommandError(RuntimeError):
    """A torque command was refused (NaN or infinite); the arm has switched to holding still."""


class Arm(ABC):
    """One torque-controlled arm: encoder angles in, torque commands out (7 controlled joints)."""

    joint_names: tuple[str, ...]

    @abstractmethod
    def read_joint_angles(self) -> np.ndarray:
        """Returns the encoder reading of every controlled joint (rad), quantized."""

    def read_joint_angles_into(self, out: np.ndarray) -> np.ndarray:
        """Writes the encoder reading (rad) into ``out`` and returns it; override to skip a copy."""
        out[...] = self.read_joint_angles()
        return out

    @abstractmethod
    def command_joint_torques(self, torque_nm: np.ndarray) -> None:
        """Sends torque commands (N·m); the servo saturates them at its limits.

        A non-finite value raises :class:`UnsafeCommandError` and makes the arm hold its
        present angles until :meth:`release_hold` is called.
        """

    @abstractmethod
    def hold(self) -> None:
        """Switches to the servo's own position hold at the present angles (safe stop)."""

    @abstractmethod
    def release_hold(self) -> None:
        """Leaves the safe holding mode entered after a refused command."""

    @property
    @abstractmethod
    def torque_limits_nm(self) -> np.ndarray:
        """Servo torque limits (N·m) per controlled joint."""

    @property
    @abstractmethod
    def joint_ranges_rad(self) -> np.ndarray:
        """Lower and upper joint limits (rad), shape (n_joints, 2)."""


class ArmPair(ABC):
    """A leader and a follower sharing one clock: the loop calls :meth:`step` once per period."""

    leader: Arm
    follower: Arm
    control_period_s: float

    @abstractmethod
    def step(self) -> None:
        """Advances both arms by one control period (a simulator integrates; hardware waits)."""

    @property
    @abstractmethod
    def time_s(self) -> float:
        """Time since the start (s)."""
