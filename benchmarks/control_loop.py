"""Control steps per second of the full bilateral pair: both arms, observers, 4ch law, physics.

Run: python benchmarks/control_loop.py [--seconds 10] [--repeats 3]
Prints steps/s and the real-time factor (simulated seconds per wall second) for the whole loop,
and, measured in the same run, for the physics alone (the floor the loop cannot beat).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import mujoco
import numpy as np

from vfil import jit
from vfil.rig import Rig, RigConfig
from vfil.robot.sim import SimConfig
from vfil.teleop.scripted import READY_POSE_RAD


def _rig() -> Rig:
    """A fresh pair at the ready pose (each repeat starts from the same world)."""
    return Rig(RigConfig(sim=SimConfig(initial_angles_rad=READY_POSE_RAD)))


def _loop(steps: int, compiled: bool) -> float:
    """Wall time of ``steps`` bilateral periods (the 500 Hz path the teleoperation loop runs)
    with the compiled controller kernels or with the NumPy path."""
    jit.ENABLED = compiled and jit.AVAILABLE
    rig = _rig()
    sim = rig.sim
    hand = np.array([0.2, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0])
    start = time.perf_counter()
    for k in range(steps):
        if k % 250 == 0:  # the operator changes its push every 0.5 s
            sim.apply_joint_torques(sim.leader, hand * np.sin(k * 0.004))
        rig.bilateral_step_into()
    return time.perf_counter() - start


def _physics_only(rig: Rig, steps: int) -> float:
    m, d, n = rig.sim.model, rig.sim.data, rig.sim.config.substeps
    start = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(m, d, nstep=n)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated s per repeat")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    rig = _rig()
    period = rig.sim.control_period_s
    steps = round(args.seconds / period)
    _loop(500, True)  # warm up (and compile, or load the kernels' cache)
    _loop(500, False)
    loops = {True: [], False: []}
    physics_walls = []
    for _ in range(args.repeats):  # interleaved, so that a busy moment hits all three alike
        for compiled in (False, True):
            loops[compiled].append(_loop(steps, compiled))
        physics_walls.append(_physics_only(_rig(), steps))
    numpy_loop, loop, physics = min(loops[False]), min(loops[True]), min(physics_walls)
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
        f"mujoco {mujoco.__version__}, numpy {np.__version__}"
    )
    print(
        f"control period {period * 1e3:.1f} ms, physics {rig.sim.config.substeps} substeps; "
        f"best of {args.repeats} x {steps} steps"
    )
    print(f"{'':24s}{'steps/s':>10s}{'us/step':>10s}{'x real time':>13s}")
    rows = [("bilateral loop, NumPy", numpy_loop), ("physics alone", physics)]
    if jit.AVAILABLE:
        rows.insert(0, ("bilateral loop, compiled", loop))
    for name, wall in rows:
        print(
            f"{name:26s}{steps / wall:10.0f}{wall / steps * 1e6:10.1f}{steps * period / wall:13.1f}"
        )
    if jit.AVAILABLE:
        print(
            f"compiled loop: {physics / loop:.2f} x the physics-alone step rate "
            f"(loop / physics time {loop / physics:.2f}); NumPy loop {physics / numpy_loop:.2f} x"
        )
    else:
        print(f"numba not importable: NumPy loop {physics / numpy_loop:.2f} x the physics rate")


if __name__ == "__main__":
    main()
