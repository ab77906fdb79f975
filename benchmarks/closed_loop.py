"""Real-time factor of one autonomous trial (model + control + physics) at each commanded label.

Run: python benchmarks/closed_loop.py [--seconds 10] [--checkpoint RUN/best]
     [--paper-checkpoint RUN/best] [--threaded | --process] [--interpolation ramp]
     [--repeats 1] [--numpy]
For the paper (8 x 200) and quick model sizes, runs the follower-only world with the model as
leader (VFIL timing) and prints simulated seconds per wall second, the model steps taken and
the time per control step; the model-free loop (the follower holding still) and the physics
alone (``mj_step`` on the same world) are measured in the same run as the baselines, and each
row's step rate is printed as a fraction of the physics-alone rate. The model's own work per step
(a full step: the prepared step plus prepare(), median over 200 calls) is timed in the same run,
and "bound" is the rate the row could reach if nothing but the physics and that work ran, one
after the other: physics / (physics + model work per control step). "own physics" is the share
of each run's wall time spent in its own ``mj_step`` calls (timed around each call): the
physics of a moving arm in contact costs other than that of the arm at rest, so this is the
same-run ratio of the row against its own physics, timed interleaved with it step by step.
"x same traj." is the row's rate against ``mj_step`` alone on the very trajectory the row ran:
a shadow copy of the world replays the run's torques every 100 control steps, timed, interleaved
with the run (benchmarks/_shadow.py; bit for bit the run's physics, checked; the replays are
taken out of the run's time). On a shared machine whose physics cost moves ±30 % from one second
to the next, and with an arm whose contacts cost more than the arm at rest, it is the
physics-alone ratio to trust. --process steps the model in its own process
(vfil.runtime.model_process); --repeats N runs every row N times, one after the other, and
prints the median (and the range) of both ratios. --numpy runs the 500 Hz path
without the compiled kernels (vfil.jit). Without --checkpoint the models have random weights:
the timing of inference does not depend on them, but the arm's motion (and so the contacts) does.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import mujoco
import numpy as np
import torch

from _shadow import Shadow
from vfil import jit
from vfil.eval.trial import TrialConfig, TrialSpec, trial_rig_config
from vfil.model import F2FL, ChannelScaler, ModelConfig, StepPolicy, load_checkpoint
from vfil.rig import Rig
from vfil.runtime.interpolation import DEFAULT_INTERPOLATION, INTERPOLATIONS
from vfil.runtime.leaders import ModelLeader, PlaybackLeader
from vfil.runtime.loop import AutonomousLoop
from vfil.supervisor import Supervisor, SupervisorConfig


def _policy(preset: str, checkpoint: Path | None) -> StepPolicy:
    if checkpoint is not None:
        ck = load_checkpoint(checkpoint)
        return StepPolicy(ck.model, ck.scaler)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    scaler = ChannelScaler.fit(rng.normal(size=(256, 22)), rng.normal(size=(256, 42)) * 0.01)
    return StepPolicy(F2FL(ModelConfig.preset(preset)), scaler)


def _rig() -> Rig:
    return Rig(trial_rig_config(TrialSpec("vfil", 0.10, 0.6, 0, 1), TrialConfig()))


def _physics_alone(seconds: float) -> float:
    """Simulated seconds per wall second of ``mj_step`` alone on the trials' world."""
    sim = _rig().sim
    n = round(seconds / sim.control_period_s)
    start = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(sim.model, sim.data, nstep=sim.config.substeps)
    return seconds / (time.perf_counter() - start)


def _run(leader, seconds: float, supervised: bool = True) -> tuple[float, int, float, float]:
    """Real-time factor, model steps, the share of the run's time spent in its own ``mj_step``
    calls, and its rate against the same trajectory's physics alone (:mod:`_shadow`, replays
    excluded from the run's time) of one run; it must run its whole length (a run the
    supervisor stops early would time nothing)."""
    rig = _rig()
    supervisor = Supervisor(SupervisorConfig.preset("quick" if supervised else "off"))
    loop = AutonomousLoop(rig.sim, rig.follower_controller(), leader, supervisor)
    n = round(seconds / rig.sim.control_period_s)
    with Shadow(rig.sim.model, rig.sim.data) as shadow:
        stats = loop.run(n)
    if stats.failure is not None or stats.control_steps < n:
        raise SystemExit(
            f"the run stopped after {stats.control_steps} of {n} steps ({stats.failure}): "
            "nothing to time"
        )
    alone = shadow.finish()
    wall = stats.wall_time_s - alone
    steps = len(getattr(leader, "model_step_control_steps", []))
    return stats.simulated_time_s / wall, steps, shadow.own_seconds / wall, alone / wall


def _row(make_leader, seconds: float, supervised: bool, repeats: int) -> dict[str, object]:
    """One row: ``repeats`` runs, one after the other; medians (and ranges)."""
    runs = [_run(make_leader(), seconds, supervised) for _ in range(repeats)]
    return {
        "rtf": float(np.median([r[0] for r in runs])),
        "steps": runs[0][1],
        "own": _spread([r[2] for r in runs]),
        "same": _spread([r[3] for r in runs]),
    }


def _model_step_us(policy: StepPolicy, calls: int = 200) -> float:
    """Median µs of one full model step (the prepared step + prepare()), on varied inputs."""
    rng = np.random.default_rng(1)
    xs = rng.normal(size=(calls, policy.config.input_size)) * 0.1 + 0.5
    xs[:, -1] = 0.6
    policy.reset()
    times = []
    for x in xs:
        start = time.perf_counter()
        policy.step(x)
        policy.prepare()
        times.append(time.perf_counter() - start)
    policy.reset()
    return float(np.median(times)) * 1e6


def _spread(values: list[float]) -> str:
    """The median of ``values``, with their range when there are several."""
    mid = float(np.median(values))
    if len(values) == 1:
        return f"{mid:.2f}"
    return f"{mid:.2f} ({min(values):.2f}-{max(values):.2f})"


def _hold_still() -> PlaybackLeader:
    """The follower commanded to stay at the trials' start pose (at rest)."""
    pose = _rig().sim.encoder_angles_rad[-1]
    still = np.tile(pose, (2, 1))
    rest = np.zeros((2, 7))
    return PlaybackLeader(still, rest, rest, 500.0, 0.6)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated s per run")
    parser.add_argument(
        "--checkpoint",
        type=Path,
        default=None,
        help="a trained checkpoint to use for the quick size",
    )
    parser.add_argument(
        "--paper-checkpoint",
        type=Path,
        default=None,
        help="a trained checkpoint to use for the paper size (8 x 200)",
    )
    worker = parser.add_mutually_exclusive_group()
    worker.add_argument("--threaded", action="store_true", help="model on its own thread")
    worker.add_argument("--process", action="store_true", help="model in its own process")
    parser.add_argument(
        "--interpolation",
        choices=INTERPOLATIONS,
        default=DEFAULT_INTERPOLATION,
        help=f"command interpolation between model steps (default {DEFAULT_INTERPOLATION})",
    )
    parser.add_argument("--repeats", type=int, default=1, help="runs per row (median shown)")
    parser.add_argument("--numpy", action="store_true", help="without the compiled kernels")
    args = parser.parse_args()
    jit.ENABLED = jit.AVAILABLE and not args.numpy
    torch.set_num_threads(1)
    _run(_hold_still(), 1.0)  # warm up (kernels compiled or loaded from their cache)
    physics = _physics_alone(args.seconds)
    still = _row(_hold_still, args.seconds, True, args.repeats)
    ts = 0.002
    physics_us = ts / physics * 1e6
    where = "own process" if args.process else ("own thread" if args.threaded else "inline")
    print(
        f"500 Hz path: {'compiled kernels' if jit.ENABLED else 'NumPy'}; model {where}, "
        f"interpolation {args.interpolation}; {args.repeats} run(s) per row"
    )
    print(
        f"{'leader':28s}{'label Hz':>9s}{'model steps':>12s}{'x real time':>12s}"
        f"{'us/ctrl step':>13s}{'x physics rate':>15s}{'bound':>7s}{'x same traj.':>18s}"
        f"{'own physics':>18s}"
    )
    print(
        f"{'physics alone (mj_step)':28s}{'-':>9s}{0:>12d}{physics:12.1f}"
        f"{physics_us:13.1f}{1.0:15.2f}"
    )
    rtf = still["rtf"]
    print(
        f"{'none (hold still)':28s}{'-':>9s}{0:>12d}{rtf:12.1f}{ts / rtf * 1e6:13.1f}"
        f"{rtf / physics:15.2f}{'':7s}{still['same']:>18s}{still['own']:>18s}"
    )
    n = round(args.seconds / ts)
    work = {}
    for preset in ("quick", "paper"):
        ck = args.checkpoint if preset == "quick" else args.paper_checkpoint
        policy = _policy(preset, ck)
        work[preset] = _model_step_us(policy)
        for f in (0.2, 0.6, 1.0, 1.4):

            def leader(f: float = f, policy: StepPolicy = policy) -> ModelLeader:
                return ModelLeader(
                    policy,
                    "vfil",
                    f,
                    threaded=args.threaded,
                    model_process=args.process,
                    interpolation=args.interpolation,
                )

            # Random weights command anything: the supervisor would stop the run, so it is off
            # there (its cost, ~1.3 us per step, is in the hold-still and trained rows).
            row = _row(leader, args.seconds, ck is not None, args.repeats)
            rtf, steps = row["rtf"], row["steps"]
            name = f"{preset} ({'trained' if ck else 'random weights'})"
            bound = physics_us / (physics_us + work[preset] * steps / n)
            print(
                f"{name:28s}{f:9.1f}{steps:12d}{rtf:12.1f}{ts / rtf * 1e6:13.1f}"
                f"{rtf / physics:15.2f}{bound:7.2f}{row['same']:>18s}{row['own']:>18s}"
            )
    print(
        "model work per model step (step + prepare, median): "
        + ", ".join(f"{k} {v:.0f} us" for k, v in work.items())
        + "; bound = physics / (physics + that work per control step), loop cost excluded; "
        "x same traj. = the rate against mj_step alone on the run's own trajectory, replayed "
        "on a shadow world every 100 steps (the ratio to trust); own physics = the share of "
        "the run's time spent in its own mj_step calls; both median (range) over the repeats"
    )


if __name__ == "__main__":
    main()
