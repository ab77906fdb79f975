"""Where the time of one 500 Hz control step goes, per call site, beyond the physics.

Run: python benchmarks/profile_loop.py [--steps 5000] [--top 15]
Two loops, each measured three ways in one run:

* the bilateral (teleoperation) step, ``Rig.bilateral_step`` with a pushing hand on the leader;
* the autonomous trial (``run_trial`` with a hold-still ``PlaybackLeader``, so no model cost).

1. total µs per control step of the loop as the library runs it, and of ``mj_step`` alone on the
   same world (the floor);
2. the loop's public call sites timed one by one with ``perf_counter_ns`` (µs per step, timer
   overhead subtracted), plus the gravity model alone;
3. ``cProfile``: the functions with most own time (µs per step, inflated by the profiler's own
   per-call cost, so read it for the ranking, not the absolute numbers).
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time

import mujoco
import numpy as np

from vfil.eval.trial import TrialConfig, TrialSpec, run_trial, trial_rig_config
from vfil.rig import Rig, RigConfig
from vfil.robot.sim import SimConfig
from vfil.runtime.leaders import PlaybackLeader
from vfil.runtime.loop import AutonomousLoop
from vfil.teleop.scripted import READY_POSE_RAD

HAND = np.array([0.2, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0])


def _bilateral_rig() -> Rig:
    return Rig(RigConfig(sim=SimConfig(initial_angles_rad=READY_POSE_RAD)))


def _push(rig: Rig, k: int) -> None:
    if k % 250 == 0:  # the operator changes its push every 0.5 s
        rig.sim.apply_joint_torques(rig.sim.leader, HAND * np.sin(k * 0.004))


def _bilateral(rig: Rig, steps: int) -> None:
    for k in range(steps):
        _push(rig, k)
        rig.bilateral_step()


def _physics(rig: Rig, steps: int) -> float:
    m, d, n = rig.sim.model, rig.sim.data, rig.sim.config.substeps
    start = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(m, d, nstep=n)
    return (time.perf_counter() - start) / steps * 1e6


def _timer_overhead_ns() -> float:
    clock = time.perf_counter_ns
    start = clock()
    for _ in range(10000):
        clock()
    return (clock() - start) / 10000


def _bilateral_sites(rig: Rig, steps: int) -> dict[str, float]:
    """The public call sites of one bilateral step, timed one by one (µs per step)."""
    sim, ctrl = rig.sim, rig.bilateral
    assert ctrl is not None and sim.leader is not None
    clock = time.perf_counter_ns
    names = ("read encoders (2 arms)", "BilateralController.step", "command torques (2 arms)")
    names += ("BilateralSim.step",)
    acc = np.zeros(len(names))
    for k in range(steps):
        _push(rig, k)
        t0 = clock()
        angles_l = sim.leader.read_joint_angles()
        angles_f = sim.follower.read_joint_angles()
        t1 = clock()
        tau_l, tau_f = ctrl.step(angles_l, angles_f)
        t2 = clock()
        sim.leader.command_joint_torques(tau_l)
        sim.follower.command_joint_torques(tau_f)
        t3 = clock()
        sim.step()
        t4 = clock()
        acc += (t1 - t0, t2 - t1, t3 - t2, t4 - t3)
    overhead = _timer_overhead_ns()
    return {n: (a / steps - overhead) / 1e3 for n, a in zip(names, acc, strict=True)}


def _gravity(rig: Rig, steps: int) -> float:
    theta = np.stack([rig.sim.leader.read_joint_angles(), rig.sim.follower.read_joint_angles()])
    start = time.perf_counter()
    for _ in range(steps):
        rig.gravity(theta)
    return (time.perf_counter() - start) / steps * 1e6


def _hold_leader() -> PlaybackLeader:
    """The follower commanded to stay at the trials' start pose, at rest (a leader commanding
    the zero pose would be held, then stopped, by the safety supervisor: no loop to time)."""
    rig = Rig(trial_rig_config(TrialSpec("vfil", 0.10, 0.6, 0, 1), TrialConfig()))
    still = np.tile(rig.sim.encoder_angles_rad[-1], (2, 1))
    rest = np.zeros((2, 7))
    return PlaybackLeader(still, rest, rest, 500.0, 0.6)


def _autonomous_sites(steps: int) -> dict[str, float]:
    """The autonomous loop's public call sites, timed one by one (µs per step)."""
    rig = Rig(trial_rig_config(TrialSpec("vfil", 0.10, 0.6, 0, 1), TrialConfig()))
    sim, ctrl, leader = rig.sim, rig.follower_controller(), _hold_leader()
    follower = sim.follower
    clock = time.perf_counter_ns
    names = ("read encoders", "FollowerController.observe", "leader.command (playback)")
    names += ("FollowerController.command", "command torques", "BilateralSim.step")
    acc = np.zeros(len(names))
    state = ctrl.observe(follower.read_joint_angles())
    leader.start(state)
    for k in range(steps):
        t0 = clock()
        angles = follower.read_joint_angles()
        t1 = clock()
        state = ctrl.observe(angles)
        t2 = clock()
        command = leader.command(k, state)
        t3 = clock()
        torque = ctrl.command(command)
        t4 = clock()
        follower.command_joint_torques(torque)
        t5 = clock()
        sim.step()
        t6 = clock()
        acc += (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t6 - t5)
    overhead = _timer_overhead_ns()
    return {n: (a / steps - overhead) / 1e3 for n, a in zip(names, acc, strict=True)}


def _autonomous_loop(steps: int) -> tuple[float, float]:
    """The bare AutonomousLoop and mj_step alone on the follower-only world (µs per step)."""
    rig = Rig(trial_rig_config(TrialSpec("vfil", 0.10, 0.6, 0, 1), TrialConfig()))
    loop = AutonomousLoop(rig.sim, rig.follower_controller(), _hold_leader())
    stats = loop.run(steps)
    if stats.failure is not None or stats.control_steps < steps:
        raise SystemExit(f"the autonomous loop stopped early: {stats.failure}")
    return stats.wall_time_s / steps * 1e6, _physics(rig, steps)


def _trial(seconds: float) -> float:
    """µs per control step of a whole run_trial (loop plus its trace recording)."""
    config = TrialConfig(duration_s=seconds)
    start = time.perf_counter()
    run_trial(TrialSpec("playback", 0.10, 0.6, 0, 1), _hold_leader(), config)
    return (time.perf_counter() - start) / round(seconds / 0.002) * 1e6


def _profile(label: str, fn, steps: int, top: int) -> None:
    profiler = cProfile.Profile()
    profiler.enable()
    fn()
    profiler.disable()
    stats = pstats.Stats(profiler)
    rows = sorted(stats.stats.items(), key=lambda kv: kv[1][2], reverse=True)[:top]
    print(f"\n{label}: cProfile, own time per control step (µs), top {top}")
    print(f"{'us/step':>9s}{'calls/step':>12s}  function")
    for (file, line, func), (_, ncalls, tottime, _, _) in rows:
        where = f"{file.rsplit('/src/', 1)[-1]}:{line}({func})" if line else func
        print(f"{tottime / steps * 1e6:9.2f}{ncalls / steps:12.1f}  {where}")


def _table(title: str, rows: dict[str, float], floor: float) -> None:
    print(f"\n{title}")
    for name, us in rows.items():
        print(f"{name:40s}{us:8.2f} us")
    print(f"{'(mj_step alone, same world)':40s}{floor:8.2f} us")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000, help="control steps per measurement")
    parser.add_argument("--top", type=int, default=15, help="cProfile rows to print")
    args = parser.parse_args()
    n = args.steps

    rig = _bilateral_rig()
    _bilateral(rig, 500)  # warm up
    start = time.perf_counter()
    _bilateral(rig, n)
    loop_us = (time.perf_counter() - start) / n * 1e6
    physics_us = _physics(rig, n)
    print(f"bilateral: Rig.bilateral_step {loop_us:.1f} us/step, mj_step alone {physics_us:.1f}")
    print(f"  loop / physics {loop_us / physics_us:.2f}; beyond physics {loop_us - physics_us:.1f}")
    sites = _bilateral_sites(_bilateral_rig(), n)
    sites["  of which gravity model (GravityModel)"] = _gravity(rig, n)
    _table("bilateral call sites (us per step)", sites, physics_us)
    _profile("bilateral", lambda: _bilateral(_bilateral_rig(), n), n, args.top)

    auto_us, auto_physics_us = _autonomous_loop(n)
    trial_us = _trial(n * 0.002)
    print(f"\nautonomous: AutonomousLoop.run {auto_us:.1f} us/step, mj_step alone ")
    print(f"  {auto_physics_us:.1f}; loop / physics {auto_us / auto_physics_us:.2f}")
    print(f"  run_trial (loop + trace recording) {trial_us:.1f} us/step")
    _table("autonomous call sites (us per step)", _autonomous_sites(n), auto_physics_us)
    _profile("autonomous run_trial", lambda: _trial(n * 0.002), n, args.top)


if __name__ == "__main__":
    main()
