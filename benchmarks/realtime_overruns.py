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
control step on).
"""

from __future__ import annotations

import argparse
import os
import platform
from pathlib import Path

import numpy as np
import torch

from vfil.eval.trial import TrialConfig, TrialSpec, trial_rig_config
from vfil.model import F2FL, ChannelScaler, ModelConfig, StepPolicy
from vfil.rig import Rig
from vfil.runtime.interpolation import INTERPOLATIONS
from vfil.runtime.leaders import ModelLeader
from vfil.runtime.loop import AutonomousLoop, LoopStats
from vfil.supervisor import Supervisor, SupervisorConfig


def main() -> None:
    """Prints one line per mode: control steps, overruns, late model steps, worst step."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="wall s per mode")
    parser.add_argument("--frequency", type=float, default=1.4, help="commanded f (Hz)")
    parser.add_argument("--preset", default="paper", choices=("paper", "quick"))
    parser.add_argument("--process", action="store_true", help="the model in its own process")
    parser.add_argument("--checkpoint", type=Path, default=None, help="a trained checkpoint")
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
        f"{'worst ms':>10}"
    )

    def run(mode: str, wait: bool, seconds: float) -> tuple[LoopStats, ModelLeader]:
        """One real-time run of ``seconds`` in interpolation ``mode``."""
        rig = Rig(trial_rig_config(TrialSpec("vfil", 0.10, 0.6, 0, 1), TrialConfig()))
        leader = ModelLeader(
            policy,
            "vfil",
            args.frequency,
            threaded=not args.process,
            model_process=args.process,
            interpolation=mode,
            wait_for_model=wait,
        )
        loop = AutonomousLoop(rig.sim, rig.follower_controller(), leader, Supervisor(supervisor))
        return loop.run(round(seconds / rig.sim.control_period_s), realtime=True), leader

    run("hold", True, 1.0)  # warm up (the kernels' cache, the first model steps, page faults)
    for mode, wait in [(mode, True) for mode in INTERPOLATIONS] + [("ramp", False)]:
        stats, leader = run(mode, wait, args.seconds)
        name = mode if wait else f"{mode} (no wait)"
        if stats.failure is not None:
            print(f"{name:<18}{stats.control_steps:>8d}  stopped early: {stats.failure}")
            continue
        print(
            f"{name:<18}{stats.control_steps:>8d}{stats.overruns - leader.late_model_steps:>10d}"
            f"{leader.late_model_steps:>12d}{leader.deferred_model_steps:>10d}"
            f"{stats.worst_step_s * 1e3:>10.2f}"
        )


if __name__ == "__main__":
    main()
