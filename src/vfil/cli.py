"""The ``vfil`` command line: one subcommand per verb, each a thin layer over the library."""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np


def _positive_float(text: str) -> float:
    value = float(text)
    if not (value > 0 and np.isfinite(value)):
        raise argparse.ArgumentTypeError(f"{text!r}: must be a finite number > 0")
    return value


def _cmd_bilateral_demo(args: argparse.Namespace) -> int:
    from vfil.teleop.demo_plot import plot_bilateral_demo
    from vfil.teleop.scripted import DemoScript, demo_rig_config, run_bilateral_demo

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    script = DemoScript(duration_s=args.duration)
    press_end = script.press_start_s + script.press_ramp_s
    if args.duration < press_end + 0.5:
        raise ValueError(
            f"--duration {args.duration:g} s is too short: the press ramps up until "
            f"{press_end:g} s, so give at least {press_end + 0.5:g} s"
        )
    start = time.perf_counter()
    log = run_bilateral_demo(
        script, demo_rig_config(seed=args.seed, board_height_m=args.board_height_cm / 100)
    )
    elapsed = time.perf_counter() - start
    png = plot_bilateral_demo(log, out / "bilateral_demo.png")
    press = log["t"] >= max(press_end, script.duration_s - 1.0)  # the last second, pressed
    err = log["theta_follower"] - log["theta_leader"]
    tf, tl = log["tau_follower"][press], log["tau_leader"][press]
    summary = {
        "seed": args.seed,
        "board_height_m": float(log["board_height"]),
        "duration_s": script.duration_s,
        "wall_time_s": round(elapsed, 3),
        "rms_sync_error_rad": dict(
            zip(
                ("j1", "j2", "j4", "j5", "j6", "j7", "gripper"),
                np.sqrt((err**2).mean(axis=0)).round(5).tolist(),
                strict=True,
            )
        ),
        "steady_press_mean_tau_f_nm": tf.mean(axis=0).round(4).tolist(),
        "steady_press_mean_tau_f_plus_tau_l_nm": (tf + tl).mean(axis=0).round(4).tolist(),
        "steady_press_ratio_j2_j4": (
            np.abs((tf + tl).mean(axis=0)[[1, 2]]) / np.abs(tf.mean(axis=0)[[1, 2]])
        )
        .round(5)
        .tolist(),
        "final_fingertip_height_leader_m": round(float(log["tip_leader"][-1]), 4),
        "final_fingertip_height_follower_m": round(float(log["tip_follower"][-1]), 4),
        "png": str(png),
    }
    (out / "bilateral_demo.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary, indent=2))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    parser = argparse.ArgumentParser(
        prog="vfil",
        description="Variable-frequency imitation learning on simulated CRANE-X7 arms.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    demo = sub.add_parser(
        "bilateral-demo",
        help="drive the leader with a scripted torque profile and plot 4-channel bilateral control",
        description="Moves the leader with smooth scripted torques, then presses the follower onto "
        "the board through 4-channel bilateral control, and writes bilateral_demo.png (angles, "
        "observer estimates against ground truth, τ_f + τ_l) and bilateral_demo.json.",
    )
    demo.add_argument("--out", required=True, help="output directory (created if missing)")
    demo.add_argument("--seed", type=int, default=0, help="seed of sensor noise (default 0)")
    demo.add_argument(
        "--duration", type=_positive_float, default=8.0, help="length of the demo in s (default 8)"
    )
    demo.add_argument(
        "--board-height-cm",
        type=_positive_float,
        default=10.0,
        help="board surface height in cm (default 10)",
    )
    demo.set_defaults(func=_cmd_bilateral_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``vfil`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, FileNotFoundError) as exc:
        print(f"vfil {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
