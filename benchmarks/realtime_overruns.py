"""Overruns of the threaded real-time runtime per interpolation mode, paper-size model.

Run: python benchmarks/realtime_overruns.py [--seconds 10] [--frequency 1.4] [--preset paper]
     [--process] [--checkpoint RUN/best]
Runs the follower-only world paced to the wall clock (``realtime=True``) with the model on its
own thread, or with ``--process`` in its own process (vfil.runtime.model_process), once per
mode (random weights unless ``--checkpoint``: the timing of inference does not depend on them;
the safety supervisor is then off, as a random model would be stopped within 0.5 s, and a run
that stops early is reported as such, not counted),
and prints late control periods and late model steps: ``hold`` and ``predictive`` give the
model a whole model period, ``ramp`` one control period (its output is needed from the next
control step on). The last row, ``ramp+guard+tempo``, is the evaluation's default runtime:
``ramp`` with the offset guard (its bound from ``--data``'s demonstrations, else 0.01 rad per
joint) and VFIL's tempo servo at gain 0.5.

Before each mode a **floor** run paces a loop that does nothing but spin ``--floor-work-us``
per period on the same :class:`WallClock` for as long: the late periods a loop with no model,
no physics and no Python work beyond the clock still has on this host. Beside each row, the
time the hypervisor took from this machine's CPUs while it ran ("steal", from /proc/stat, where
the kernel reports it): a virtual machine whose vCPU is descheduled for milliseconds misses
deadlines whatever runs on it.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import numpy as np
import torch

from vfil.eval.protocol import demonstrated_offset_rad
from vfil.eval.trial import TrialConfig, TrialSpec, trial_rig_config
from vfil.model import F2FL, ChannelScaler, ModelConfig, StepPolicy
from vfil.rig import Rig
from vfil.robot.clock import WallClock
from vfil.runtime.interpolation import INTERPOLATIONS
from vfil.runtime.leaders import ModelLeader
from vfil.runtime.loop import AutonomousLoop, LoopStats
from vfil.supervisor import Supervisor, SupervisorConfig
from vfil.timebase import CONTROL_PERIOD_S

T = TypeVar("T")


def steal_s() -> float:
    """CPU time the hypervisor took from this machine's CPUs so far (s, all CPUs); NaN unknown."""
    try:
        with open("/proc/stat") as stat:
            fields = stat.readline().split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


def with_steal(fn: Callable[..., T], *args: object) -> tuple[T, float]:
    """``fn(*args)``'s result and the hypervisor's steal time (s) while it ran."""
    before = steal_s()
    result = fn(*args)
    return result, steal_s() - before


def floor_run(seconds: float, work_s: float, period_s: float) -> tuple[int, float]:
    """Late periods and the longest work (s) of a loop that only spins ``work_s`` per period."""
    clock = WallClock(period_s)
    now = time.perf_counter
    worst = 0.0
    clock.start()
    for _ in range(round(seconds / period_s)):
        tick = now()
        while now() - tick < work_s:
            pass
        worst = max(worst, now() - tick)  # the period's work, as the loop's worst step
        clock.wait()
    return clock.overruns, worst


def main() -> None:
    """Prints one line per mode: control steps, overruns, late model steps, worst step."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="wall s per mode")
    parser.add_argument("--frequency", type=float, default=1.4, help="commanded f (Hz)")
    parser.add_argument("--preset", default="paper", choices=("paper", "quick"))
    parser.add_argument("--process", action="store_true", help="the model in its own process")
    parser.add_argument("--checkpoint", type=Path, default=None, help="a trained checkpoint")
    parser.add_argument(
        "--floor-work-us", type=float, default=300.0, help="work per period of the floor run (µs)"
    )
    parser.add_argument(
        "--data", type=Path, default=None, help="demonstrations that bound the offset guard"
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    if args.checkpoint is not None:
        policy = StepPolicy.from_checkpoint(args.checkpoint)
        model_name = f"{policy.config.num_layers} x {policy.config.hidden_size} (trained)"
    else:
        model_name = args.preset
        torch.manual_seed(0)
        rng = np.random.default_rng(0)
        scaler = ChannelScaler.fit(rng.normal(size=(256, 22)), rng.normal(size=(256, 42)) * 0.01)
        policy = StepPolicy(F2FL(ModelConfig.preset(args.preset)), scaler)
    supervisor = SupervisorConfig.preset("quick" if args.checkpoint else "off")
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"load {os.getloadavg()[0]:.2f}; {model_name} model, {args.frequency:g} Hz, "
        f"{args.seconds:g} s per mode; model on its own {'process' if args.process else 'thread'}"
    )
    print(
        f"{'mode':<18}{'steps':>8}{'overruns':>10}{'late model':>12}{'deferred':>10}"
        f"{'worst ms':>10}{'steal ms':>10}"
    )

    guard = demonstrated_offset_rad(args.data) if args.data is not None else np.full(7, 0.01)

    def run(
        mode: str, wait: bool, seconds: float, defaults: bool = False
    ) -> tuple[LoopStats, ModelLeader]:
        """One real-time run of ``seconds`` in interpolation ``mode`` (with ``defaults``, the
        offset guard and the tempo servo too)."""
        rig = Rig(trial_rig_config(TrialSpec("vfil", 0.10, 0.6, 0, 1), TrialConfig()))
        leader = ModelLeader(
            policy,
            "vfil",
            args.frequency,
            threaded=not args.process,
            model_process=args.process,
            interpolation=mode,
            wait_for_model=wait,
            tempo_gain=0.5 if defaults else 0.0,
            offset_limit_rad=guard if defaults else None,
        )
        loop = AutonomousLoop(rig.sim, rig.follower_controller(), leader, Supervisor(supervisor))
        return loop.run(round(seconds / rig.sim.control_period_s), realtime=True), leader

    run("hold", True, 1.0)  # warm up (the kernels' cache, the first model steps, page faults)
    periods = round(args.seconds / CONTROL_PERIOD_S)
    rows = [(mode, True, False) for mode in INTERPOLATIONS] + [("ramp", False, False)]
    for mode, wait, defaults in [*rows, ("ramp", True, True)]:
        (late, worst), stolen = with_steal(
            floor_run, args.seconds, args.floor_work_us * 1e-6, CONTROL_PERIOD_S
        )
        print(
            f"{'  floor':<18}{periods:>8d}{late:>10d}{'':>12}{'':>10}"
            f"{worst * 1e3:>10.2f}{stolen * 1e3:>10.0f}"
        )
        (stats, leader), stolen = with_steal(run, mode, wait, args.seconds, defaults)
        name = "ramp+guard+tempo" if defaults else mode if wait else f"{mode} (no wait)"
        if stats.failure is not None:
            print(f"{name:<18}{stats.control_steps:>8d}  stopped early: {stats.failure}")
            continue
        print(
            f"{name:<18}{stats.control_steps:>8d}{stats.overruns - leader.late_model_steps:>10d}"
            f"{leader.late_model_steps:>12d}{leader.deferred_model_steps:>10d}"
            f"{stats.worst_step_s * 1e3:>10.2f}{stolen * 1e3:>10.0f}"
        )


if __name__ == "__main__":
    main()
