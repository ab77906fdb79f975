"""Real-time factor of one autonomous trial (model + control + physics) at each commanded label.

Run: python benchmarks/closed_loop.py [--seconds 10] [--checkpoint RUN/best] [--threaded]
For the paper (8 x 200) and quick model sizes, runs the follower-only world with the model as
leader (VFIL timing) and prints simulated seconds per wall second, the model steps taken and
the time per control step; the model-free loop (the follower holding still) is measured in the
same run as the baseline. Without --checkpoint the models have random weights: the timing of
inference does not depend on them, but the arm's motion (and so the contacts) does.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from vfil.eval.trial import TrialConfig, TrialSpec, trial_rig_config
from vfil.model import F2FL, ChannelScaler, ModelConfig, StepPolicy, load_checkpoint
from vfil.rig import Rig
from vfil.runtime.leaders import ModelLeader, PlaybackLeader
from vfil.runtime.loop import AutonomousLoop


def _policy(preset: str, checkpoint: Path | None) -> StepPolicy:
    if checkpoint is not None:
        ck = load_checkpoint(checkpoint)
        return StepPolicy(ck.model, ck.scaler)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    scaler = ChannelScaler.fit(rng.normal(size=(256, 22)), rng.normal(size=(256, 42)) * 0.01)
    return StepPolicy(F2FL(ModelConfig.preset(preset)), scaler)


def _run(leader, seconds: float) -> tuple[float, int]:
    rig = Rig(trial_rig_config(TrialSpec("vfil", 0.10, 0.6, 0, 1), TrialConfig()))
    loop = AutonomousLoop(rig.sim, rig.follower_controller(), leader)
    n = round(seconds / rig.sim.control_period_s)
    stats = loop.run(n)
    return stats.real_time_factor, len(getattr(leader, "model_step_control_steps", []))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated s per run")
    parser.add_argument(
        "--checkpoint",
        type=Path,
        default=None,
        help="a trained checkpoint to use for the quick size",
    )
    parser.add_argument("--threaded", action="store_true", help="model on its own thread")
    args = parser.parse_args()
    torch.set_num_threads(1)
    hold = np.zeros((2, 7))
    rtf, _ = _run(PlaybackLeader(hold, hold, hold, 500.0, 0.6), args.seconds)
    ts = 0.002
    print(
        f"{'leader':28s}{'label Hz':>9s}{'model steps':>12s}{'x real time':>12s}"
        f"{'us/ctrl step':>13s}"
    )
    print(f"{'none (hold still)':28s}{'-':>9s}{0:>12d}{rtf:12.1f}{ts / rtf * 1e6:13.1f}")
    for preset in ("quick", "paper"):
        ck = args.checkpoint if preset == "quick" else None
        policy = _policy(preset, ck)
        for f in (0.2, 0.6, 1.0, 1.4):
            leader = ModelLeader(policy, "vfil", f, threaded=args.threaded)
            start = time.perf_counter()
            rtf, steps = _run(leader, args.seconds)
            del start
            name = f"{preset} ({'trained' if ck else 'random weights'})"
            print(f"{name:28s}{f:9.1f}{steps:12d}{rtf:12.1f}{ts / rtf * 1e6:13.1f}")


if __name__ == "__main__":
    main()
