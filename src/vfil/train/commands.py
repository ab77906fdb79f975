"""The ``vfil train`` and ``vfil validate`` subcommands: thin argparse layers over the library.

Register them on the CLI's subparsers object::

    add_train_parser(sub)
    add_validate_parser(sub)

Each sets ``func`` to a handler taking the parsed namespace and returning an exit code; the
handlers raise ValueError (TrainingError, DatasetError, CheckpointError) for the CLI to report.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from typing import Any

from vfil.arguments import output_directory
from vfil.processes import output_lock
from vfil.timebase import METHODS
from vfil.train.config import DEVICES, TrainConfig
from vfil.train.trainer import train
from vfil.train.validate import validate_run

__all__ = ["add_train_parser", "add_validate_parser", "run_train", "run_validate"]


def _int_at_least(low: int) -> Any:
    """Returns an argparse type accepting integers ≥ low."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"{text!r}: must be an integer ≥ {low}")
        return value

    return parse


def _method(text: str) -> str:
    """Returns a valid method name, or an argparse error naming the allowed ones."""
    if text not in METHODS:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a method; use vfil (time-wise normalized, the paper's method) or "
            "cfil (constant frequency, the baseline)"
        )
    return text


def add_train_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Registers ``vfil train`` on an argparse subparsers object and returns its parser."""
    p = subparsers.add_parser(
        "train",
        help="train the F2FL model on a dataset, by VFIL or by the constant-frequency baseline",
        description="Trains the F2FL LSTM (follower θ ω τ + frequency label → next follower and "
        "leader θ ω τ) on the demonstrations of a dataset. --method vfil time-normalizes each "
        "demonstration to f0 = 0.6 Hz (velocities × f0/f) before cutting it into 20 episodes at "
        "25 Hz; --method cfil only cuts. 3 demonstrations (one per label) are held out for "
        "validation and early stopping. Writes RUN/best and RUN/last checkpoints, RUN/loss.csv, "
        "RUN/loss.png and RUN/run.json.",
        epilog="Presets: quick (3×64 LSTM, ≤ 50 epochs, 2–3 min on 2 CPU cores), paper "
        "(8×200 as published, ≈ 35 s per epoch, hours on CPU), smoke (tests). --resume "
        "continues RUN/last exactly (epoch count, Adam state, RNG streams); it refuses a run "
        "whose method, options (--threads, --device and --snapshot-every excepted) or dataset "
        "differ.",
    )
    p.add_argument("--data", required=True, help="dataset directory written by `vfil collect`")
    p.add_argument(
        "--method",
        required=True,
        type=_method,
        metavar="{vfil,cfil}",
        help="vfil (time-wise normalization, the paper's method) or cfil (constant frequency)",
    )
    p.add_argument(
        "--preset",
        default="quick",
        choices=TrainConfig.PRESETS,
        help="model size and training schedule (default quick)",
    )
    p.add_argument(
        "--out", required=True, type=output_directory, help="run directory RUN (created if missing)"
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in RUN from RUN/last (same method, preset, options and dataset)",
    )
    p.add_argument("--seed", type=_int_at_least(0), default=None, help="training seed (default 0)")
    p.add_argument(
        "--split-seed",
        type=_int_at_least(0),
        default=None,
        help="seed of the choice of held-out demonstrations (default 0)",
    )
    p.add_argument(
        "--epochs", type=_int_at_least(1), default=None, help="maximum epochs (default: preset)"
    )
    p.add_argument(
        "--val-demos",
        type=_int_at_least(0),
        default=None,
        help="demonstrations held out for validation, one per label in turn (default 3; 0 "
        "trains on all and monitors the training loss)",
    )
    p.add_argument(
        "--threads",
        type=_int_at_least(1),
        default=None,
        help="torch threads (default: preset; 1 for quick, which is fastest on a busy 2-core "
        "machine)",
    )
    p.add_argument(
        "--torque-noise",
        type=float,
        default=None,
        help="noise std on the scaled follower-torque inputs (default: preset, 1.5 for quick)",
    )
    p.add_argument(
        "--label-noise",
        type=float,
        default=None,
        help="noise std on the scaled label input, one draw per sequence (default: the "
        "preset's recipe for the method; quick: 3.0 for VFIL, 1.0 for CFIL)",
    )
    p.add_argument(
        "--feedback-passes",
        type=_int_at_least(0),
        default=None,
        help="self-feedback passes: before each gradient step, replace the follower inputs by "
        "the model's own follower predictions of the step before, this many times over, so it "
        "learns from the states its own errors lead to (default: preset and method: 2 for quick "
        "VFIL, else 0 = teacher forcing)",
    )
    p.add_argument(
        "--feedback-prob",
        type=float,
        default=None,
        help="probability per step that a feedback pass replaces the recorded follower input, "
        "0 to 1 (default: preset, 0.5)",
    )
    p.add_argument(
        "--average-observations",
        choices=("on", "off"),
        default=None,
        help="average the follower's ω and τ inputs over one model period (in normalized time "
        "under VFIL), in training and at run time alike (default: preset)",
    )
    p.add_argument(
        "--device",
        choices=DEVICES,
        default=None,
        help="where to train: cpu (default), cuda (an error without a GPU) or auto (CUDA when "
        "present); checkpoints are always saved as CPU tensors",
    )
    p.add_argument(
        "--snapshot-every",
        type=_int_at_least(0),
        default=None,
        help="save every N-th epoch and the last to RUN/snapshots/epoch_NNN for `vfil select` "
        "(default: preset, 5 for quick; 0 saves none)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run_train)
    return p


def _config_from_args(args: argparse.Namespace) -> TrainConfig:
    """Returns the preset with the options given on the command line applied."""
    overrides: dict[str, Any] = {}
    for option, name in (
        ("seed", "seed"),
        ("split_seed", "split_seed"),
        ("epochs", "max_epochs"),
        ("val_demos", "val_demos"),
        ("threads", "threads"),
        ("torque_noise", "torque_noise_std"),
        ("label_noise", "label_noise_std"),
        ("feedback_passes", "feedback_passes"),
        ("feedback_prob", "feedback_prob"),
        ("device", "device"),
        ("snapshot_every", "snapshot_every"),
    ):
        value = getattr(args, option)
        if value is not None:
            overrides[name] = value
    config = TrainConfig.from_preset(args.preset, args.method, **overrides)
    if args.average_observations is not None:
        normalization = dataclasses.replace(
            config.normalization, average_observations=args.average_observations == "on"
        )
        config = dataclasses.replace(config, normalization=normalization)
    return config


def run_train(args: argparse.Namespace) -> int:
    """Handles ``vfil train``: trains, then prints a one-line summary; returns 0."""
    config = _config_from_args(args)
    with output_lock(args.out, "train", beside=True):  # RUN itself must not exist yet
        result = train(
            args.data, args.out, args.method, config, resume=args.resume, progress=not args.quiet
        )
    if result.stop_reason == "already_complete":
        print(
            f"{args.out}: already complete ({result.epochs_completed} epochs); nothing to do",
            file=sys.stderr,
        )
    last = result.history[-1] if result.history else {}
    summary = {
        "run": str(result.run_dir),
        "method": result.method,
        "preset": config.preset,
        "epochs": result.epochs_completed,
        "resumed_from_epoch": result.start_epoch,
        "stop_reason": result.stop_reason,
        "best_epoch": result.best_epoch,
        f"best_{result.monitor}": result.best_loss,
        "last_train_loss": last.get("train_loss"),
        "wall_s": round(result.wall_s, 2),
        "setup_s": round(result.setup_s, 2),
        "val_demos": list(result.split.val),
    }
    print(json.dumps(summary))
    return 0


def add_validate_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Registers ``vfil validate`` on an argparse subparsers object and returns its parser."""
    p = subparsers.add_parser(
        "validate",
        help="open-loop errors of a trained run: one-step and autoregressive, per channel",
        description="Loads RUN's best checkpoint and runs it on held-out demonstrations (by "
        "default the run's validation split) through the run's own normalization: one-step "
        "(teacher forced) and autoregressive (the model's follower prediction fed back as its "
        "next input, through the runtime's StepPolicy). Reports RMSE per joint of θ (rad), ω "
        "(real-time rad/s) and τ (N·m) for follower and leader; writes OUT/validation.json and "
        "OUT/validation.png (recorded vs predicted θ and τ of one demonstration).",
    )
    p.add_argument("run", metavar="RUN", help="run directory written by `vfil train`")
    p.add_argument(
        "--data", default=None, help="dataset directory (default: the dataset the run used)"
    )
    p.add_argument(
        "--demos",
        default="val",
        help="which demonstrations: val (the run's held-out ones, default), train, all (every "
        "demonstration of --data, any dataset), or comma-separated indices",
    )
    p.add_argument(
        "--checkpoint", choices=("best", "last"), default="best", help="which checkpoint"
    )
    p.add_argument(
        "--out",
        default=None,
        type=output_directory,
        help="output directory (default RUN/validation)",
    )
    p.add_argument("--json", action="store_true", help="print the JSON report instead of a table")
    p.set_defaults(func=run_validate)
    return p


def _parse_demos(text: str) -> str | list[int]:
    """Returns "val"/"train"/"all" or a list of indices parsed from --demos."""
    if text in ("val", "train", "all"):
        return text
    try:
        demos = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise ValueError(
            f"--demos {text!r}: expected val, train, all or comma-separated integers"
        ) from None
    if not demos:
        raise ValueError(f"--demos {text!r}: expected at least one demonstration index")
    if len(set(demos)) != len(demos):
        raise ValueError(f"--demos {text!r}: each demonstration may be given once")
    return demos


def run_validate(args: argparse.Namespace) -> int:
    """Handles ``vfil validate``: evaluates and prints a table (or the JSON); returns 0."""
    report = validate_run(
        args.run,
        args.data,
        demos=_parse_demos(args.demos),
        checkpoint=args.checkpoint,
        out_dir=args.out,
    )
    if args.json:
        print(json.dumps(report.to_dict(), indent=2))
    else:
        print(report.summary())
        print(f"wrote {report.json_path} and {report.figure}")
    return 0
