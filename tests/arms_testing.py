"""Demonstrations recorded on emulated CRANE-X7 arms, for the tests of the real-arm commands."""

from __future__ import annotations

from collections.abc import Mapping

from vfil.data import Episode, ExtraValue
from vfil.rig import ControlConfig, Rig
from vfil.robot.clock import SimulatedClock
from vfil.robot.dynamixel import DynamixelConfig
from vfil.robot.dynamixel_check import emulated_pair
from vfil.tasks.wiping import START_POSE_RAD
from vfil.teleop.arms import ArmsRecording, EmulatedWipingHand, Metronome, record_on_arms

#: The emulated servos have no gravity and move the arm's own nominal inertia.
EMULATED_CONTROL = ControlConfig(gravity_mass_scale=0.0, nominal_inertia=None)


def record_emulated(
    recording: ArmsRecording,
    *,
    seed: int = 0,
    metronome: Metronome | None = None,
    extra: Mapping[str, ExtraValue] | None = None,
) -> Episode:
    """One demonstration on an emulated pair from the start pose, the emulated hand on j1."""
    pair, buses, _ = emulated_pair(DynamixelConfig(), pose_rad=START_POSE_RAD)
    with pair:
        return record_on_arms(
            Rig(pair, EMULATED_CONTROL),
            recording,
            SimulatedClock(pair.control_period_s),
            seed=seed,
            hand=EmulatedWipingHand(buses[0].servos[2], recording),
            metronome=metronome,
            extra=extra,
        )
