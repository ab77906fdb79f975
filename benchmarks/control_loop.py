"""Control steps per second of the full bilateral pair: both arms, observers, 4ch law, physics.

Run: python benchmarks/control_loop.py [--seconds 10] [--repeats 3]
Prints steps/s and the real-time factor (simulated seconds per wall second) for the whole loop,
and, measured in the same run, for the physics alone (the floor the loop cannot beat), two ways:

* "physics alone": ``mj_step`` on a fresh pair with no torques (the arms sag from the ready pose:
  not the loop's motion, so not quite its physics work);
* "the same trajectory's physics-alone rate": a shadow copy of the world replays the compiled
  loop's own actuator torques and operator push every 100 periods, timed, interleaved with the
  loop (benchmarks/_shadow.py: bit for bit the loop's physics, checked; the replays are taken
  out of the loop's time). On a shared machine whose physics cost moves from one second to the
  next this is the ratio to trust; the median over the repeats is printed.

The blocks are interleaved with each other and the best of ``--repeats`` is kept. "own physics"
is the share of the compiled loop's time spent in its own ``mj_step`` calls (timed around
each): a little higher than the ratio above, because the loop's own physics runs with caches
the controller has just used, and so runs slower than the shadow's.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import mujoco
import numpy as np

from _shadow import Shadow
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
    start = time.perf_counter()
    _drive(rig, steps)
    return time.perf_counter() - start


def _drive(rig: Rig, steps: int) -> None:
    """``steps`` bilateral periods with an operator whose push changes every 0.5 s."""
    sim = rig.sim
    hand = np.array([0.2, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0])
    for k in range(steps):
        if k % 250 == 0:
            sim.apply_joint_torques(sim.leader, hand * np.sin(k * 0.004))
        rig.bilateral_step_into()


def _same_trajectory(steps: int) -> tuple[float, float]:
    """A compiled loop's rate against its own trajectory's physics alone (benchmarks/_shadow.py:
    replayed on a copy of the world every 100 periods, timed, taken out of the loop's time),
    and the share of the loop's time spent in its own ``mj_step`` calls."""
    jit.ENABLED = jit.AVAILABLE
    rig = _rig()
    with Shadow(rig.sim.model, rig.sim.data) as shadow:
        start = time.perf_counter()
        _drive(rig, steps)
        wall = time.perf_counter() - start
    alone = shadow.finish()
    loop = wall - alone
    return alone / loop, shadow.own_seconds / loop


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
    physics_walls, same, shares = [], [], []
    for _ in range(args.repeats):  # interleaved, so that a busy moment hits all alike
        for compiled in (False, True):
            loops[compiled].append(_loop(steps, compiled))
        physics_walls.append(_physics_only(_rig(), steps))
        if jit.AVAILABLE:
            ratio, share = _same_trajectory(steps)
            same.append(ratio)
            shares.append(share)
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
        print(
            f"compiled loop: {np.median(same):.2f} x the same trajectory's physics-alone rate "
            f"(median of {len(same)}: {min(same):.2f}-{max(same):.2f}); own physics "
            f"{np.median(shares):.2f} of its time ({min(shares):.2f}-{max(shares):.2f})"
        )
    else:
        print(f"numba not importable: NumPy loop {physics / numpy_loop:.2f} x the physics rate")


if __name__ == "__main__":
    main()
