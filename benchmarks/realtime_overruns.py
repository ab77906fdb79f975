"""Overruns of the threaded real-time runtime per interpolation mode, paper-size model.

Run: python benchmarks/realtime_overruns.py [--seconds 10] [--frequency 1.4] [--preset paper]
Runs the follower-only world paced to the wall clock (``realtime=True``) with the model on its
own thread (random weights: the timing of inference does not depend on them), once per mode,
and prints late control periods and late model steps: ``hold`` and ``predictive`` give the
model a whole model period, ``ramp`` one control period (its output is needed from the next
control step on).
"""

from __future__ import annotations

import argparse
import os
import platform

import numpy as np
import torch

from vfil.eval.trial import TrialConfig, TrialSpec, trial_rig_config
from vfil.model import F2FL, ChannelScaler, ModelConfig, StepPolicy
from vfil.rig import Rig
from vfil.runtime.interpolation import INTERPOLATIONS
from vfil.runtime.leaders import ModelLeader
from vfil.runtime.loop import AutonomousLoop


def main() -> None:
    """Prints one line per mode: control steps, overruns, late model steps, worst step."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="wall s per mode")
    parser.add_argument("--frequency", type=float, default=1.4, help="commanded f (Hz)")
    parser.add_argument("--preset", default="paper", choices=("paper", "quick"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    scaler = ChannelScaler.fit(rng.normal(size=(256, 22)), rng.normal(size=(256, 42)) * 0.01)
    policy = StepPolicy(F2FL(ModelConfig.preset(args.preset)), scaler)
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"load {os.getloadavg()[0]:.2f}; {args.preset} model, {args.frequency:g} Hz, "
        f"{args.seconds:g} s per mode"
    )
    print(
        f"{'mode':<18}{'steps':>8}{'overruns':>10}{'late model':>12}{'deferred':>10}"
        f"{'worst ms':>10}"
    )
    variants = [(mode, True) for mode in INTERPOLATIONS] + [("ramp", False)]
    for mode, wait in variants:
        rig = Rig(trial_rig_config(TrialSpec("vfil", 0.10, 0.6, 0, 1), TrialConfig()))
        leader = ModelLeader(
            policy, "vfil", args.frequency, threaded=True, interpolation=mode, wait_for_model=wait
        )
        loop = AutonomousLoop(rig.sim, rig.follower_controller(), leader)
        stats = loop.run(round(args.seconds / rig.sim.control_period_s), realtime=True)
        name = mode if wait else f"{mode} (no wait)"
        print(
            f"{name:<18}{stats.control_steps:>8d}{stats.overruns - leader.late_model_steps:>10d}"
            f"{leader.late_model_steps:>12d}{leader.deferred_model_steps:>10d}"
            f"{stats.worst_step_s * 1e3:>10.2f}"
        )


if __name__ == "__main__":
    main()
