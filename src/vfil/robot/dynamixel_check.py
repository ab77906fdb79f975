"""``vfil robot check``: connect to real CRANE-X7 arms, report what is there, run the
conformance check in low-current mode.

A lab runs this once per session before teleoperating: it connects each arm (which pings every
servo, reads its model and firmware, verifies IDs, modes and Current Limits and arms the bus
watchdog, :meth:`~vfil.robot.dynamixel.DynamixelArm.connect`), reports every servo and the
encoder offsets (the reading of each joint, rad, with the arm in its zero pose, to copy into
:attr:`~vfil.robot.dynamixel.DynamixelConfig.offsets_rad`), and then runs
:func:`~vfil.robot.conformance.check_pair` with torque limits at ``torque_fraction`` (0.3) of
normal, which the servos' Current Limit enforces. ``emulate=True`` runs the same on two
emulated buses (:mod:`vfil.robot.servo_emulator`), so that the command can be tried without
arms.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence

import numpy as np

from vfil.robot import dynamixel_table as dt
from vfil.robot.conformance import check_pair
from vfil.robot.crane_x7 import CONTROLLED_JOINTS
from vfil.robot.dynamixel import DynamixelArm, DynamixelConfig, DynamixelPair
from vfil.robot.servo_emulator import EmulatedBus, EmulatedPort, crane_x7_bus

__all__ = ["CHECK_TORQUE_FRACTION", "emulated_pair", "format_arm", "open_pair", "run_check"]

#: The conformance check's torque limits, as a fraction of the normal ones.
CHECK_TORQUE_FRACTION = 0.3


def emulated_pair(
    config: DynamixelConfig | None = None,
    *,
    leader: bool = True,
    pose_rad: Sequence[float] | None = None,
) -> tuple[DynamixelPair, list[EmulatedBus], Callable[[], float]]:
    """A :class:`DynamixelPair` on emulated buses whose servos run on the pair's time;
    returns the pair, its buses (leader first) and the pair's bus time (s) as a clock.
    ``pose_rad``: where the controlled joints rest at the start (rad; default all 0)."""
    cfg = config or DynamixelConfig()
    arm = cfg.arm
    holder: list[DynamixelPair] = []
    buses = [
        crane_x7_bus(
            nominal_inertia=arm.nominal_inertia,
            viscous=arm.viscous_friction,
            coulomb_nm=arm.coulomb_friction_nm,
            baudrate=cfg.baudrate,
            now=lambda: holder[0].time_s,
        )
        for _ in range(2 if leader else 1)
    ]
    if pose_rad is not None:
        for bus in buses:
            for dxl_id, angle in zip(dt.CRANE_X7_SERVOS.controlled_ids, pose_rad, strict=True):
                servo = bus.servos[dxl_id]
                servo.theta = float(angle)
                servo.advance(0.0)
    ports = [EmulatedPort(bus, f"emulated-{k}") for k, bus in enumerate(buses)]
    pair = DynamixelPair(ports[-1], ports[0] if leader else None, cfg)
    holder.append(pair)
    return pair, buses, lambda: max(b.wire_time_s for b in buses)


def open_pair(
    follower_port: str | None,
    leader_port: str | None,
    config: DynamixelConfig | None = None,
    *,
    emulate: bool = False,
    pose_rad: Sequence[float] | None = None,
) -> tuple[DynamixelPair, list[EmulatedBus]]:
    """The pair ``vfil collect`` / ``vfil evaluate --robot dynamixel`` run on (not connected
    yet): on the two ports, or with ``emulate`` on emulated buses (no leader unless
    ``leader_port`` is given) whose servos rest at ``pose_rad``; the buses are [] on hardware."""
    if emulate:
        pair, buses, _ = emulated_pair(config, leader=leader_port is not None, pose_rad=pose_rad)
        return pair, buses
    if follower_port is None:
        raise ValueError("give --follower PORT (and --leader PORT for teleoperation), or --emulate")
    return DynamixelPair(follower_port, leader_port, config or DynamixelConfig()), []


def format_arm(arm: DynamixelArm) -> list[str]:
    """One line per servo: ID, joint, model, firmware, the reading (counts and rad)."""
    lines = [f"{arm.name} on {arm.port.getPortName()}:"]
    angles = dict(zip(CONTROLLED_JOINTS, arm.read_joint_angles().tolist(), strict=True))
    angles["j3"] = arm.held_angle_rad
    for dxl_id, info in sorted(arm.servo_info.items()):
        angle = angles[info.joint]
        count = dt.CENTER_COUNT + round(angle / dt.RAD_PER_COUNT)
        lines.append(
            f"  ID {dxl_id} {info.joint:<7s} {info.model} (model {info.model_number}, firmware "
            f"{info.firmware})  reads {count} counts = {angle:+.4f} rad"
        )
    temps = arm.temperatures_c
    lines.append(f"  temperatures {temps.min():.0f}–{temps.max():.0f} °C, no hardware error")
    return lines


def run_check(
    follower_port: str | None,
    leader_port: str | None,
    config: DynamixelConfig | None = None,
    *,
    emulate: bool = False,
    periods: int = 100,
    print_line: Callable[[str], None] = print,
) -> None:
    """Connects, reports, runs :func:`check_pair` at low current, closes (torque off).

    Raises :class:`~vfil.robot.dynamixel.BusError`, :class:`~vfil.robot.dynamixel.SafetyStop`
    or :class:`~vfil.robot.conformance.ConformanceError` naming the first problem.
    """
    cfg = dataclasses.replace(config or DynamixelConfig(), torque_fraction=CHECK_TORQUE_FRACTION)
    if emulate:
        pair, _, now = emulated_pair(cfg, leader=leader_port is not None)
    else:
        if follower_port is None:
            raise ValueError("robot check: give --follower PORT (or --emulate)")
        pair = DynamixelPair(follower_port, leader_port, cfg)
        now = time.perf_counter
    with pair:
        for arm in pair.arms:
            assert isinstance(arm, DynamixelArm)
            for line in format_arm(arm):
                print_line(line)
        offsets = np.round(pair.follower.read_joint_angles(), 4).tolist()
        print_line(f"offsets_rad, if the arms stand in the zero pose (follower): {offsets}")
        check_pair(pair, now=now, periods=periods)
        limits = np.round(pair.follower.torque_limits_nm, 3).tolist()
        print_line(
            f"conformance check passed over {periods} periods at {CHECK_TORQUE_FRACTION:g} of "
            f"the torque limits ({limits} N·m)"
        )
    print_line("torque off, ports closed")
