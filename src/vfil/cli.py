"""The ``vfil`` command line: one subcommand per verb, each a thin layer over the library."""

from __future__ import annotations

import argparse
import errno
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from vfil.arguments import output_directory
from vfil.processes import output_lock


def _workers(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: give at least 1 worker process")
    return value


def _positive_float(text: str) -> float:
    value = float(text)
    if not (value > 0 and np.isfinite(value)):
        raise argparse.ArgumentTypeError(f"{text!r}: must be a finite number > 0")
    return value


#: Longest bilateral demo (s): ten minutes of 500 Hz simulation (about a minute to run).
MAX_DEMO_DURATION_S = 600.0


def _cmd_bilateral_demo(args: argparse.Namespace) -> int:
    from vfil.atomic import write_json_atomically
    from vfil.teleop.demo_plot import plot_bilateral_demo
    from vfil.teleop.scripted import DemoScript, demo_rig_config, run_bilateral_demo

    if args.duration > MAX_DEMO_DURATION_S:
        raise ValueError(
            f"--duration {args.duration:g} s: outside the allowed range (at most "
            f"{MAX_DEMO_DURATION_S:g} s)"
        )
    script = DemoScript(duration_s=args.duration)
    press_end = script.press_start_s + script.press_ramp_s
    if args.duration < press_end + 0.5:
        raise ValueError(
            f"--duration {args.duration:g} s is too short: the press ramps up until "
            f"{press_end:g} s, so give at least {press_end + 0.5:g} s"
        )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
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
    write_json_atomically(out / "bilateral_demo.json", summary)
    print(json.dumps(summary, indent=2))
    return 0


def _add_arms_options(parser: argparse.ArgumentParser, *, leader: bool) -> None:
    """--robot, the ports, --emulate, --baud and --seconds: where collect/evaluate run."""
    parser.add_argument(
        "--robot",
        choices=("sim", "dynamixel"),
        default="sim",
        help="sim: the simulated arms (default); dynamixel: real CRANE-X7 arms over their "
        "serial ports, one demonstration or trial after another (docs/real_arms.md)",
    )
    if leader:
        parser.add_argument("--leader", default=None, help="dynamixel: the leader's serial port")
    parser.add_argument("--follower", default=None, help="dynamixel: the follower's serial port")
    parser.add_argument(
        "--emulate",
        action="store_true",
        help="dynamixel: emulated servos instead of ports (no person, no board: for trying "
        "the commands and for the tests)",
    )
    parser.add_argument(
        "--baud", type=int, default=3_000_000, help="dynamixel: bus baud rate (default 3000000)"
    )
    parser.add_argument(
        "--seconds",
        type=_positive_float,
        default=40.0,
        help="dynamixel: length of each demonstration or trial in s (default 40)",
    )


def _refuse_sim_only(args: argparse.Namespace, **defaults: object) -> None:
    """Options that only the simulator has are refused on real arms, not silently ignored."""
    given = [k for k, v in defaults.items() if getattr(args, k) != v]
    if given:
        flags = ", ".join("--" + k.replace("_", "-") for k in given)
        raise ValueError(f"{flags}: only for --robot sim")


def _refuse_arms_only(args: argparse.Namespace) -> None:
    """Ports and --emulate mean real arms: refused with --robot sim rather than ignored."""
    given = [f for f in ("leader", "follower") if getattr(args, f, None) is not None]
    given += ["emulate"] if args.emulate else []
    if given:
        flags = ", ".join(f"--{f}" for f in given)
        raise ValueError(f"{flags}: only with --robot dynamixel")


def _ask(prompt: str) -> str:
    """One line from the experimenter (EOF: an empty answer)."""
    try:
        return input(prompt).strip().lower()
    except EOFError:
        return ""


def _arms_control(emulate: bool):  # -> ControlConfig
    """The controller on arms: the emulated servos have no gravity to compensate and move
    the arm's own nominal inertia (which the controller then takes as its model)."""
    from vfil.rig import ControlConfig

    if emulate:
        return ControlConfig(gravity_mass_scale=0.0, nominal_inertia=None)
    return ControlConfig()


def _collect_on_arms(args: argparse.Namespace) -> int:
    from vfil.robot.clock import SimulatedClock, WallClock
    from vfil.robot.dynamixel import BusError, DynamixelConfig, SafetyStop
    from vfil.robot.dynamixel_check import open_pair
    from vfil.tasks.wiping import START_POSE_RAD
    from vfil.teleop.arms import (
        ArmsRecording,
        EmulatedWipingHand,
        record_session,
        still_to_record,
    )
    from vfil.teleop.collect import CollectionPlan, parse_list

    _refuse_sim_only(args, workers=None, operator_pace="natural", resume=False)
    plan = CollectionPlan(
        frequencies_hz=parse_list(args.frequencies, "frequencies"),
        heights_m=parse_list(args.heights_cm, "heights-cm", scale=0.01),
        repeats=args.repeats,
        seed=args.seed,
    )
    recordings = [
        ArmsRecording(s.f_label_hz, s.board_height_m, args.seconds, args.lead_in)
        for s in plan.specs()
    ]
    out = Path(args.out)
    todo = still_to_record(out, recordings)
    if not todo:
        print(f"{out} already holds every demonstration of the plan")
        return 0
    if not args.emulate and args.leader is None:
        raise ValueError("teleoperation needs the leader arm: give --leader PORT")
    pair, buses = open_pair(
        args.follower,
        "emulated" if args.emulate else args.leader,
        DynamixelConfig(baudrate=args.baud),
        emulate=args.emulate,
        pose_rad=START_POSE_RAD,
    )

    def before(i: int, recording: ArmsRecording) -> None:
        what = (
            f"demonstration {i}/{len(todo)}: {recording.f_label_hz:g} Hz "
            f"({recording.bpm:g} bpm), board at {recording.board_height_m * 100:g} cm"
        )
        if args.emulate:
            print(f"{what} (emulated hand)", file=sys.stderr)
        else:
            _ask(
                f"{what}: set the board, put the eraser, take the leader; Enter starts "
                f"{recording.lead_in_s:g} s to approach and grasp, then the metronome "
                "(Ctrl-C stops, torque off) "
            )

    def beat(b: int, t: float) -> None:
        print("\a" if b % 2 == 0 else ".", end="", file=sys.stderr, flush=True)

    try:
        with output_lock(out, "collect"), pair:
            count = record_session(
                out,
                pair,
                recordings,
                SimulatedClock if args.emulate else WallClock,
                control=_arms_control(args.emulate),
                seed=args.seed,
                before=before,
                hand_for=(lambda r: EmulatedWipingHand(buses[0].servos[2], r))
                if args.emulate
                else None,
                metronome=None if args.emulate else beat,
                extra={
                    "robot": "dynamixel-emulated" if args.emulate else "dynamixel",
                    "leader_port": str(args.leader),
                    "follower_port": str(args.follower),
                },
                log=lambda line: print(f"\n{line}", file=sys.stderr),
            )
    except (BusError, SafetyStop) as exc:
        print(f"vfil collect: stopped (torque off): {exc}", file=sys.stderr)
        return 1
    print(f"{out}: {count} episodes")
    return 0


def _cmd_collect(args: argparse.Namespace) -> int:
    if args.robot == "dynamixel":
        return _collect_on_arms(args)
    _refuse_arms_only(args)
    from vfil.teleop.collect import CollectionPlan, collect_to_directory, parse_list
    from vfil.teleop.demonstration import CollectionConfig
    from vfil.teleop.operator import OperatorConfig

    plan = CollectionPlan(
        frequencies_hz=parse_list(args.frequencies, "frequencies"),
        heights_m=parse_list(args.heights_cm, "heights-cm", scale=0.01),
        repeats=args.repeats,
        seed=args.seed,
    )
    n = len(plan.specs())
    config = CollectionConfig(operator=OperatorConfig(pace=args.operator_pace))
    with output_lock(args.out, "collect"):  # makes the directory: fail now, not after
        print(
            f"collecting {n} demonstrations (seed {plan.seed}) into {args.out} ...",
            file=sys.stderr,
        )
        episodes, elapsed = collect_to_directory(
            args.out,
            plan,
            config,
            workers=args.workers,
            show_progress=not args.quiet,
            resume=args.resume,
        )
    print(f"wrote {len(episodes)} episodes to {args.out} in {elapsed:.1f} s")
    return 0


def _summaries(directory: str) -> list:
    from vfil.data import open_dataset
    from vfil.teleop.report import summarize

    index = open_dataset(directory)
    if not len(index):
        raise ValueError(f"{directory}: the dataset holds no episodes")
    return [summarize(i, index.load(i)) for i in range(len(index))]


def _cmd_inspect(args: argparse.Namespace) -> int:
    from vfil.teleop.report import summaries_table, summary_dicts

    rows = _summaries(args.directory)
    if args.json:
        print(json.dumps(summary_dicts(rows), indent=2))
    else:
        print(summaries_table(rows))
    return 0


def _cmd_plot_demos(args: argparse.Namespace) -> int:
    from vfil.data import open_dataset
    from vfil.teleop.report import plot_episode, plot_frequencies, summarize

    index = open_dataset(args.directory)
    if not 0 <= args.episode < len(index):
        raise ValueError(f"--episode {args.episode}: the dataset has {len(index)} episodes")
    out = Path(args.out or args.directory)
    rows = [summarize(i, index.load(i)) for i in range(len(index))]
    one = plot_episode(index.load(args.episode), out / f"demo_{args.episode:03d}.png")
    freq = plot_frequencies(rows, out / "demo_frequencies.png")
    print(one)
    print(freq)
    return 0


def resolve_checkpoint(run: str) -> Path:
    """A training run directory (its best checkpoint) or a checkpoint directory itself
    (RUN/best, RUN/selected from `vfil select`, RUN/snapshots/epoch_NNN, RUN/last), or an
    ensemble directory from `vfil ensemble`."""
    from vfil.model.ensemble import ENSEMBLE_FILE

    path = Path(run)
    for candidate in (
        path / "best" / "checkpoint.json",
        path / "checkpoint.json",
        path / ENSEMBLE_FILE,
    ):
        if candidate.is_file():
            return candidate.parent
    if path.is_file() and path.name in ("checkpoint.json", ENSEMBLE_FILE):
        return path.parent
    raise FileNotFoundError(
        f"{run}: no checkpoint here (expected RUN/best/checkpoint.json, "
        f"RUN/selected/checkpoint.json or an ensemble's {ENSEMBLE_FILE} from `vfil ensemble`)"
    )


def _evaluate_on_arms(args: argparse.Namespace, plan, sources) -> int:
    from vfil.eval.arms import ArmsSession, evaluate_on_arms
    from vfil.robot.clock import WallClock
    from vfil.robot.dynamixel import BusError, DynamixelConfig, SafetyStop
    from vfil.robot.dynamixel_check import open_pair
    from vfil.tasks.wiping import START_POSE_RAD

    _refuse_sim_only(args, workers=None, ray=None, eraser="felt")
    seconds = args.seconds
    session = ArmsSession(
        duration_s=seconds,
        to_start_s=min(3.0, seconds),
        measure_from_s=min(15.0, seconds / 2),
        control=_arms_control(args.emulate),
    )
    pair, _ = open_pair(
        args.follower,
        None,
        DynamixelConfig(baudrate=args.baud),
        emulate=args.emulate,
        pose_rad=START_POSE_RAD,
    )
    interactive = not args.emulate

    def before(spec) -> None:
        if interactive:
            _ask(
                f"trial {spec.name}: board at {spec.height_m * 100:g} cm, eraser in place, "
                "arm clear; Enter starts "
            )

    def judge(spec, result) -> bool | None:
        while True:
            answer = _ask(f"{spec.name}: did it keep the eraser on the board and wipe? [y/n/s] ")
            if answer in ("y", "n", "s", ""):
                return None if answer in ("s", "") else answer == "y"

    out = Path(args.out)
    try:
        with output_lock(out, "evaluate"), pair:
            results = evaluate_on_arms(
                out,
                pair,
                plan,
                sources,
                session,
                clock_factory=None if args.emulate else WallClock,
                judge=judge if args.judge == "ask" and interactive else None,
                before_trial=before,
                resume=args.resume,
                log=lambda line: print(line, file=sys.stderr),
            )
    except (BusError, SafetyStop, RuntimeError) as exc:
        print(f"vfil evaluate: stopped (torque off): {exc}", file=sys.stderr)
        return 1
    print((out / "table.md").read_text())
    print(f"{len(results)} trials on arms; results in {out / 'results.json'}")
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from vfil.eval.protocol import EvaluationPlan, Sources
    from vfil.eval.run import run_evaluation
    from vfil.eval.trial import TrialConfig
    from vfil.teleop.collect import parse_list

    methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    if args.vfil is None and "vfil" in methods and args.methods == _DEFAULT_METHODS:
        methods = tuple(m for m in methods if m != "vfil")
    if args.cfil is None and "cfil" in methods and args.methods == _DEFAULT_METHODS:
        methods = tuple(m for m in methods if m != "cfil")
    if args.data is None and "playback" in methods and args.methods == _DEFAULT_METHODS:
        methods = tuple(m for m in methods if m != "playback")
    if not methods:
        raise ValueError("nothing to evaluate: give --vfil RUN, --cfil RUN and/or --data DIR")
    plan = EvaluationPlan(
        methods=methods,
        heights_m=parse_list(args.heights_cm, "heights-cm", scale=0.01),
        labels_hz=parse_list(args.labels, "labels"),
        trials=args.trials,
        seed=args.seed,
    )
    out = Path(args.out)
    sources = Sources(
        vfil_checkpoint=resolve_checkpoint(args.vfil) if args.vfil else None,
        cfil_checkpoint=resolve_checkpoint(args.cfil) if args.cfil else None,
        dataset=Path(args.data) if args.data else None,
        threaded_model=args.threaded,
        model_process=args.model_process,
        runtime=_runtime_from_args(args),
        lag_cache=Path(args.lag_cache) if args.lag_cache else out / "tracking_lag.json",
    )
    if args.robot == "dynamixel":
        sources = replace(sources, threaded_model=not args.emulate or args.threaded)
        return _evaluate_on_arms(args, plan, sources)
    _refuse_arms_only(args)
    config = TrialConfig()
    if args.eraser != config.rig.sim.scene.eraser_contact:
        sim = config.rig.sim
        scene = replace(sim.scene, eraser_contact=args.eraser)
        config = replace(config, rig=replace(config.rig, sim=replace(sim, scene=scene)))
    with output_lock(out, "evaluate"):
        results, elapsed = run_evaluation(
            out,
            plan,
            sources,
            config,
            workers=args.workers,
            show_progress=not args.quiet,
            ray_address=args.ray,
            resume=args.resume,
        )
    print((out / "table.md").read_text())
    print(f"{len(results)} trials in {elapsed:.1f} s; results in {out / 'results.json'}")
    return 0


_DEFAULT_METHODS = "vfil,cfil,playback"


def _cmd_sweep(args: argparse.Namespace) -> int:
    from vfil.atomic import write_json_atomically, write_text_atomically
    from vfil.eval.protocol import EvaluationPlan, Sources
    from vfil.eval.run import run_evaluation
    from vfil.eval.sweep import (
        following_ranges,
        sweep_labels,
        sweep_plot,
        sweep_points,
        sweep_table,
    )

    labels = sweep_labels(args.start, args.stop, args.step)
    methods = tuple(m for m, run in (("vfil", args.vfil), ("cfil", args.cfil)) if run)
    if not methods:
        raise ValueError("nothing to sweep: give --vfil RUN and/or --cfil RUN")
    out = Path(args.out)
    plan = EvaluationPlan(
        methods=methods,
        heights_m=(args.height_cm / 100,),
        labels_hz=labels,
        trials=args.trials,
        seed=args.seed,
    )
    sources = Sources(
        vfil_checkpoint=resolve_checkpoint(args.vfil) if args.vfil else None,
        cfil_checkpoint=resolve_checkpoint(args.cfil) if args.cfil else None,
        dataset=Path(args.data),
        runtime=_runtime_from_args(args),
        lag_cache=out / "tracking_lag.json",
    )
    with output_lock(out, "sweep"):  # a sweep and an evaluate must not share one --out
        results, elapsed = run_evaluation(
            out,
            plan,
            sources,
            workers=args.workers,
            show_progress=not args.quiet,
            ray_address=args.ray,
        )
    points = sweep_points(results)
    from vfil.data import open_dataset

    trained = sorted({e.f_label_hz for e in open_dataset(Path(args.data))})
    png = sweep_plot(points, out / "sweep.png", args.height_cm, trained_hz=trained)
    table = sweep_table(points)
    command = (
        f"vfil sweep {'--vfil ' + args.vfil if args.vfil else ''} "
        f"{'--cfil ' + args.cfil if args.cfil else ''} --data {args.data} --height-cm "
        f"{args.height_cm:g} --start {args.start:g} --stop {args.stop:g} --step {args.step:g} "
        f"--trials {args.trials} --seed {args.seed} --out {out}"
    )
    ranges = {m: following_ranges(points, m) for m in methods}
    lines = [f"# Frequency sweep at {args.height_cm:g} cm", "", f"Command: `{command}`", ""]
    for m, spans in ranges.items():
        text = ", ".join(f"{lo:g}–{hi:g} Hz" for lo, hi in spans) or "nowhere"
        lines.append(f"- {m}: every successful trial within ±5 % of the command at {text}")
    lines += ["", table]
    write_text_atomically(out / "sweep.md", "\n".join(lines) + "\n")
    write_json_atomically(
        out / "sweep.json",
        {
            "command": command,
            "within_5_percent": {m: [list(r) for r in spans] for m, spans in ranges.items()},
            "points": [
                {**p.__dict__, "mean_error": p.mean_error, "within_band": p.within_band}
                for p in points
            ],
        },
    )
    print("\n".join(lines))
    print(f"{len(results)} trials in {elapsed:.1f} s; figure {png}")
    return 0


def _cmd_eraser_contact(args: argparse.Namespace) -> int:
    from vfil.atomic import write_json_atomically
    from vfil.eval.contact_figure import contact_comparison, plot_contact_comparison

    data = Path(args.data)
    if not (data / "dataset.json").is_file():
        raise FileNotFoundError(f"{data}: no dataset here (expected dataset.json)")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    runs = contact_comparison(data, args.height_cm / 100, args.label, seed=args.seed)
    png = plot_contact_comparison(runs, out / "eraser_contact.png")
    summary = {
        "command": f"vfil eraser-contact --data {data} --height-cm {args.height_cm:g} "
        f"--label {args.label:g} --seed {args.seed} --out {out}",
        "runs": [
            {
                "eraser_contact": r.eraser_contact,
                "success": r.result.success,
                "reason": r.result.reason,
                "grasp_time_s": r.result.grasp_time_s,
                "achieved_frequency_hz": r.result.achieved_frequency_hz,
                **{k: round(v, 4) for k, v in r.stats.items()},
            }
            for r in runs
        ],
    }
    write_json_atomically(out / "eraser_contact.json", summary)
    for r in summary["runs"]:
        print(json.dumps(r))
    print(f"figure: {png}")
    return 0


def _cmd_ensemble(args: argparse.Namespace) -> int:
    from vfil.model.ensemble import write_ensemble

    members = [resolve_checkpoint(run) for run in args.runs]
    path = write_ensemble(args.out, members)
    print(f"ensemble of {len(members)} ({', '.join(str(m) for m in members)}): {path}")
    return 0


def _cmd_select(args: argparse.Namespace) -> int:
    from vfil.eval.selection import SelectionConfig, select_checkpoint
    from vfil.teleop.collect import parse_list

    run = Path(args.run)
    if not (run / "run.json").is_file():
        raise FileNotFoundError(f"{run}: not a training run (no run.json)")
    config = SelectionConfig(
        labels_hz=parse_list(args.labels, "labels") if args.labels else None,
        heights_m=parse_list(args.heights_cm, "heights-cm", scale=0.01)
        if args.heights_cm
        else None,
        trials=args.trials,
        probe_seed=args.probe_seed,
        duration_s=args.duration,
        evaluation_seed=args.eval_seed,
    )
    with output_lock(run, "select", beside=True):  # the lock `vfil train` holds on RUN
        result = select_checkpoint(
            run,
            args.data,
            config,
            runtime=_runtime_from_args(args),
            lag_cache=Path(run) / "tracking_lag.json",
            workers=args.workers,
            show_progress=not args.quiet,
        )
    print("| rank | candidate | epoch | on tempo | successes | tempo error | val loss |")
    print("|---|---|---|---|---|---|---|")
    for row in result.ranking:
        sc = row["score"]
        err = "–" if sc["neg_mean_tempo_error"] is None else f"{-sc['neg_mean_tempo_error']:.3f}"
        val = "–" if row["val_loss"] is None else f"{row['val_loss']:.4g}"
        name = row["name"] + "".join(f" (= {a})" for a in row["also"])
        print(
            f"| {row['rank']} | {name} | {row['epoch']} | {sc['on_tempo']}/{row['trials']} | "
            f"{sc['successes']}/{row['trials']} | {err} | {val} |"
        )
    print(
        f"selected {result.winner.name} (epoch {result.winner.epoch}) -> {result.selected}; "
        f"{result.report} in {result.wall_s:.1f} s"
    )
    return 0


def _trials_per_cell(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: give at least 1")
    return value


def _cmd_robot_check(args: argparse.Namespace) -> int:
    from vfil.robot.conformance import ConformanceError
    from vfil.robot.dynamixel import BusError, DynamixelConfig, SafetyStop
    from vfil.robot.dynamixel_check import run_check

    if not args.emulate and args.follower is None:
        raise ValueError("give --follower PORT (and --leader PORT), or --emulate")
    leader = args.leader
    if args.emulate:
        leader = None if args.follower_only else "emulated"
    try:
        run_check(args.follower, leader, DynamixelConfig(baudrate=args.baud), emulate=args.emulate)
    except (BusError, SafetyStop, ConformanceError) as exc:
        print(f"vfil robot check: error: {exc}", file=sys.stderr)
        return 1
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from vfil.reproduce import ReproduceConfig, reproduce

    config = ReproduceConfig(
        out=Path(args.out),
        preset=args.preset,
        seed=args.seed,
        trials=args.trials,
        workers=args.workers,
        show_progress=not args.quiet,
        train_seeds=args.train_seeds,
        select=args.select,
        operator_pace=args.operator_pace,
        feedback_passes=args.feedback_passes,
        feedback_prob=args.feedback_prob,
        label_noise=args.label_noise,
        ensemble=args.ensemble,
    )
    with output_lock(args.out, "reproduce", beside=True):
        report = reproduce(config)
    print(report.read_text())
    print(f"report: {report}")
    return 0


def _add_ray_option(parser: argparse.ArgumentParser) -> None:
    """``--ray ADDRESS``: where the trials of an evaluation or a sweep run."""
    parser.add_argument(
        "--ray",
        default=None,
        metavar="ADDRESS",
        help="run the trials on a Ray cluster: 'auto' joins a running one, 'local' starts one "
        "here, or give its address (needs the optional extra: pip install 'vfil[ray]'); "
        "default: local processes",
    )


def _add_runtime_options(parser: argparse.ArgumentParser) -> None:
    """--interpolation, --lead, --velocity-reference, --label-input, --adapt-lead, the tempo
    servo's and the offset guard's options: how the runtime delivers the model."""
    from vfil.runtime.interpolation import (
        DEFAULT_GUARD_RELEASE_S,
        DEFAULT_GUARD_RELEASE_SCOPE,
        DEFAULT_GUARD_SCALING,
        DEFAULT_INTERPOLATION,
        DEFAULT_LABEL_INPUT,
        DEFAULT_OFFSET_GUARD,
        DEFAULT_TEMPO_GAIN,
        DEFAULT_VELOCITY_REFERENCE,
        GUARD_RELEASE_SCOPES,
        GUARD_SCALINGS,
        INTERPOLATIONS,
        LABEL_INPUTS,
        VELOCITY_REFERENCES,
    )
    from vfil.runtime.tempo import (
        DEFAULT_TEMPO_HYSTERESIS_RAD,
        DEFAULT_TEMPO_JOINT,
        DEFAULT_TEMPO_LIMIT,
    )

    parser.add_argument(
        "--interpolation",
        default=DEFAULT_INTERPOLATION,
        choices=INTERPOLATIONS,
        help="how the command moves between model steps: hold (the paper), ramp (to each "
        "prediction at its model step), predictive (ramp to the prediction extrapolated one "
        f"model period) (default {DEFAULT_INTERPOLATION})",
    )
    parser.add_argument(
        "--lead",
        default="measured",
        help="command lead: 'measured' (the follower's tracking lag at each label, measured "
        "by replaying the 0.6 Hz demonstration of --data; cached), 'none', or a time such as "
        "5ms (default measured)",
    )
    parser.add_argument(
        "--velocity-reference",
        default=DEFAULT_VELOCITY_REFERENCE,
        choices=VELOCITY_REFERENCES,
        help="ω handed to the 4-channel law by ramp/predictive: model (the predicted leader ω "
        "× f/f0, interpolated like θ) or slope (Δθ over the segment) "
        f"(default {DEFAULT_VELOCITY_REFERENCE})",
    )
    parser.add_argument(
        "--label-input",
        default=DEFAULT_LABEL_INPUT,
        choices=LABEL_INPUTS,
        help="the model's frequency-label input: commanded (the paper: the commanded f) or "
        "clamped (f clipped to the labels the checkpoint was trained on; the clock still runs "
        f"at f) (default {DEFAULT_LABEL_INPUT})",
    )
    parser.add_argument(
        "--adapt-lead",
        type=float,
        default=0.0,
        metavar="PERIODS",
        help="0 (default): the lead stays --lead. PERIODS > 0: start from --lead, then adjust it "
        "each model step by how far the follower trails the model's own prediction of it along "
        "its velocity, integrated over about PERIODS motion periods of normalized time (each "
        "trial's final and mean lead are in results.json). Tried and not adopted: "
        "docs/runtime.md",
    )
    parser.add_argument(
        "--tempo-servo",
        type=float,
        default=DEFAULT_TEMPO_GAIN,
        metavar="GAIN",
        help="GAIN in (0, 1]: the runtime times each stroke period the follower achieves "
        "(turning points of --tempo-joint) and corrects the rate of VFIL's normalized time by "
        "GAIN x its log error, so that the motion keeps the commanded tempo (VFIL only; each "
        f"trial's clock gain is in results.json); default {DEFAULT_TEMPO_GAIN:g} (chosen at the "
        "training labels, "
        "docs/runtime.md); 0: the paper's clock at the commanded f",
    )
    parser.add_argument(
        "--tempo-joint",
        type=int,
        default=DEFAULT_TEMPO_JOINT,
        metavar="J",
        help=f"joint (0-6) the tempo servo times; default {DEFAULT_TEMPO_JOINT}, the base yaw "
        "that sweeps the stroke",
    )
    parser.add_argument(
        "--tempo-hysteresis",
        type=float,
        default=DEFAULT_TEMPO_HYSTERESIS_RAD,
        metavar="RAD",
        help="the tempo servo's turning-point band (rad, default "
        f"{DEFAULT_TEMPO_HYSTERESIS_RAD:g}: 40 %% of the wiping stroke's peak-to-peak on the "
        "base yaw, above the swings of the approach)",
    )
    parser.add_argument(
        "--tempo-limit",
        type=float,
        default=DEFAULT_TEMPO_LIMIT,
        metavar="G",
        help="the tempo servo's clock gain stays within [1/G, G] (G > 1; default "
        f"{DEFAULT_TEMPO_LIMIT:g}: the model runs at most twice or half as fast as its normalized "
        "time; chosen on label-edge models 2.5 x beyond their labels, docs/runtime.md)",
    )
    parser.add_argument(
        "--tempo-first-gain",
        type=float,
        default=0.0,
        metavar="GAIN",
        help="the tempo servo's gain on the first stroke period it accepts, in (0, 1]; "
        "default 0: --tempo-servo's, like every other period",
    )
    parser.add_argument(
        "--offset-guard",
        type=float,
        default=DEFAULT_OFFSET_GUARD,
        metavar="K",
        help="keep the commanded angles within K x the largest leader-follower offset of the "
        "demonstrations (per joint, from --data: give the data the model was trained on) of "
        f"the follower's measured angles; default {DEFAULT_OFFSET_GUARD:g} (the offsets the "
        "demonstrations had, no "
        "more; chosen at the training labels, docs/runtime.md); 0: the model's command as it is",
    )
    parser.add_argument(
        "--guard-scaling",
        default=DEFAULT_GUARD_SCALING,
        choices=GUARD_SCALINGS,
        help="fixed: the guard's bound is the same at every label; speed: VFIL's bound grows "
        "x max(1, f / the fastest demonstration's label), as its motion runs that much faster "
        "than any demonstration; slow: VFIL's bound shrinks x min(1, f / the slowest "
        "demonstration's label), as its motion runs that much slower (chosen far below the "
        f"labels, docs/runtime.md) (default {DEFAULT_GUARD_SCALING})",
    )
    parser.add_argument(
        "--guard-release",
        type=float,
        default=DEFAULT_GUARD_RELEASE_S,
        metavar="S",
        help="VFIL below the slowest label of --data only: a joint whose command was beyond the "
        "offset guard's bound for more than half of about the last S seconds gets a narrower "
        "bound, down to 10 %% when always, so that a stall (the command pushing on at the end "
        "of a stroke while the follower turns) gives way; default "
        f"{DEFAULT_GUARD_RELEASE_S:g} (0: off; docs/runtime.md)",
    )
    parser.add_argument(
        "--guard-release-scope",
        default=DEFAULT_GUARD_RELEASE_SCOPE,
        choices=GUARD_RELEASE_SCOPES,
        help="slow: the release below the slowest label only; approach: at every other label "
        "too, until the stroke starts (VFIL's tempo servo's first turning point); default "
        f"{DEFAULT_GUARD_RELEASE_SCOPE}",
    )


def _runtime_from_args(args: argparse.Namespace):  # -> RuntimeConfig
    """The runtime settings of --interpolation, --lead and --velocity-reference."""
    from vfil.runtime.interpolation import RuntimeConfig, parse_lead

    return RuntimeConfig(
        interpolation=args.interpolation,
        lead=parse_lead(args.lead),
        velocity_reference=args.velocity_reference,
        label_input=args.label_input,
        adapt_lead=args.adapt_lead,
        tempo_gain=args.tempo_servo,
        tempo_joint=args.tempo_joint,
        tempo_hysteresis_rad=args.tempo_hysteresis,
        tempo_limit=args.tempo_limit,
        tempo_first_gain=args.tempo_first_gain,
        offset_guard=args.offset_guard,
        guard_scaling=args.guard_scaling,
        guard_release_s=args.guard_release,
        guard_release_scope=args.guard_release_scope,
    )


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
    demo.add_argument(
        "--out", required=True, type=output_directory, help="output directory (created if missing)"
    )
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

    col = sub.add_parser(
        "collect",
        help="teleoperate the paper's 18 demonstrations with the operator model (or on real arms)",
        description="Runs the operator model through 4-channel bilateral control: by default 3 "
        "demonstrations at each of 0.4, 0.6, 0.8 Hz and each of 10 and 15 cm (18 in all), "
        "40 s each, in parallel over the cores, and writes a validated dataset directory. With "
        "--robot dynamixel a person teleoperates real arms instead, one demonstration after "
        "another in time with a metronome, each appended to OUT as it ends (no ground truth).",
    )
    col.add_argument(
        "--out",
        required=True,
        type=output_directory,
        help="dataset directory (replaced atomically)",
    )
    col.add_argument(
        "--frequencies",
        default="0.4,0.6,0.8",
        help="comma-separated wiping frequencies in Hz (default 0.4,0.6,0.8)",
    )
    col.add_argument(
        "--heights-cm", default="10,15", help="comma-separated board heights in cm (default 10,15)"
    )
    col.add_argument("--repeats", type=int, default=3, help="demonstrations per pair (default 3)")
    col.add_argument("--seed", type=int, default=0, help="base seed of the whole set (default 0)")
    col.add_argument(
        "--workers", type=_workers, default=None, help="parallel processes (default: one per core)"
    )
    col.add_argument(
        "--operator-pace",
        choices=("natural", "beat"),
        default="natural",
        help="how the operator paces settle, approach, descent, press and grasp: at its own "
        "pace whatever the tempo (natural, default) or counted in beats, so that they scale "
        "with 0.6 Hz / f (beat)",
    )
    col.add_argument(
        "--resume",
        action="store_true",
        help="keep the demonstrations an interrupted collection of the same plan into OUT "
        "finished (OUT/.partial) and collect only the others",
    )
    col.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_arms_options(col, leader=True)
    col.add_argument(
        "--lead-in",
        type=float,
        default=8.0,
        help="dynamixel: seconds to approach, press and grasp before the metronome starts "
        "(default 8)",
    )
    col.set_defaults(func=_cmd_collect)

    ins = sub.add_parser(
        "inspect",
        help="table of a dataset's episodes: label, height, samples, success, measured frequency",
        description="Loads and validates every episode and prints, per episode, the label, the "
        "board height, the sample count, success by the paper's criterion and the measured "
        "wiping frequency.",
    )
    ins.add_argument("directory", help="dataset directory written by `vfil collect`")
    ins.add_argument("--json", action="store_true", help="print JSON instead of a table")
    ins.set_defaults(func=_cmd_inspect)

    pd = sub.add_parser(
        "plot-demos",
        help="PNGs of one demonstration by phase and of measured vs label frequency",
    )
    pd.add_argument("directory", help="dataset directory written by `vfil collect`")
    pd.add_argument("--episode", type=int, default=0, help="which episode to draw (default 0)")
    pd.add_argument(
        "--out",
        default=None,
        type=output_directory,
        help="where to write the PNGs (default: DIRECTORY)",
    )
    pd.set_defaults(func=_cmd_plot_demos)

    ev = sub.add_parser(
        "evaluate",
        help="the paper's protocol: trials per method x height x label, Table I and figures",
        description="Runs autonomous 40 s trials (the model, or the playback, as the leader) at "
        "each commanded frequency and board height, in parallel, and writes results.json "
        "(one record per trial), table.md (Table I's layout per method), frequencies_*.png "
        "(achieved against commanded frequency) and traces/ (to recompute every figure). "
        "Methods without a source (--vfil, --cfil, --data) are skipped. With --robot dynamixel "
        "the trials run on a real follower one after another, the experimenter judging each.",
    )
    ev.add_argument(
        "--vfil", default=None, help="VFIL training run (RUN, RUN/best or RUN/selected)"
    )
    ev.add_argument(
        "--cfil", default=None, help="CFIL training run (RUN, RUN/best or RUN/selected)"
    )
    ev.add_argument("--data", default=None, help="demonstration dataset, for the playback method")
    ev.add_argument("--out", required=True, type=output_directory, help="output directory")
    ev.add_argument(
        "--methods",
        default=_DEFAULT_METHODS,
        help="comma-separated subset of vfil,cfil,playback (default: all with a source)",
    )
    ev.add_argument(
        "--labels",
        default="0.2,0.6,1.0,1.4",
        help="commanded frequencies in Hz (default 0.2,0.6,1.0,1.4)",
    )
    ev.add_argument("--heights-cm", default="15,10", help="board heights in cm (default 15,10)")
    ev.add_argument("--trials", type=int, default=5, help="trials per cell (default 5)")
    ev.add_argument("--seed", type=int, default=0, help="base seed of the trial variation")
    ev.add_argument("--workers", type=_workers, default=None, help="processes (default: cores)")
    where = ev.add_mutually_exclusive_group()
    where.add_argument(
        "--threaded",
        action="store_true",
        help="run the model on its own thread, as the real-time runtime does",
    )
    where.add_argument(
        "--model-process",
        action="store_true",
        help="run each trial's model in its own process, on another core (the same results; "
        "for a single trial's speed: use with --workers 1)",
    )
    _add_runtime_options(ev)
    ev.add_argument(
        "--lag-cache",
        default=None,
        help="JSON cache of measured tracking lags (default OUT/tracking_lag.json)",
    )
    ev.add_argument(
        "--eraser",
        choices=("felt", "box"),
        default="felt",
        help="eraser contact model: the compliant felt pad (default) or the earlier rigid box "
        "(docs/task.md)",
    )
    _add_ray_option(ev)
    ev.add_argument(
        "--resume",
        action="store_true",
        help="keep the trials an earlier run of the same plan into OUT finished (results.json "
        "and traces/) and run only the others",
    )
    ev.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_arms_options(ev, leader=False)
    ev.add_argument(
        "--judge",
        choices=("ask", "none"),
        default="ask",
        help="dynamixel: ask the experimenter after each trial whether it succeeded (default), "
        "or record no verdict (an emulated bus never asks)",
    )
    ev.set_defaults(func=_cmd_evaluate)

    sw = sub.add_parser(
        "sweep",
        help="achieved against commanded frequency over a dense range (default 0.1–2.0 Hz)",
        description="Runs the protocol's trials at one board height over a dense grid of "
        "commanded frequencies and writes sweep.png (achieved against commanded, the range "
        "within ±5 % shaded), sweep.md, sweep.json and the evaluation's results.json.",
    )
    sw.add_argument("--vfil", default=None, help="VFIL training run (RUN, RUN/best, RUN/selected)")
    sw.add_argument("--cfil", default=None, help="CFIL training run")
    sw.add_argument("--data", required=True, help="demonstration dataset (for the measured lead)")
    sw.add_argument("--out", required=True, type=output_directory, help="output directory")
    sw.add_argument("--height-cm", type=_positive_float, default=15.0, help="default 15")
    sw.add_argument("--start", type=_positive_float, default=0.1, help="Hz (default 0.1)")
    sw.add_argument("--stop", type=_positive_float, default=2.0, help="Hz (default 2.0)")
    sw.add_argument("--step", type=_positive_float, default=0.1, help="Hz (default 0.1)")
    sw.add_argument("--trials", type=int, default=2, help="trials per frequency (default 2)")
    sw.add_argument("--seed", type=int, default=0, help="base seed of the trial variation")
    sw.add_argument("--workers", type=_workers, default=None, help="processes (default: cores)")
    _add_ray_option(sw)
    sw.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_runtime_options(sw)
    sw.set_defaults(func=_cmd_sweep)

    ec = sub.add_parser(
        "eraser-contact",
        help="play one demonstration back with the rigid-box and the felt eraser; draw both",
        description="Replays the 0.6 Hz demonstration at the board height, time-scaled to the "
        "label, once with the eraser as one rigid box and once as the compliant felt pad, and "
        "writes eraser_contact.png (normal force, tilt, contact state) and eraser_contact.json.",
    )
    ec.add_argument("--data", required=True, help="demonstration dataset (from `vfil collect`)")
    ec.add_argument("--out", required=True, type=output_directory, help="output directory")
    ec.add_argument("--height-cm", type=_positive_float, default=10.0, help="default 10")
    ec.add_argument("--label", type=_positive_float, default=1.4, help="Hz (default 1.4)")
    ec.add_argument("--seed", type=int, default=0, help="trial variation seed (default 0)")
    ec.set_defaults(func=_cmd_eraser_contact)

    from vfil.train.commands import add_train_parser, add_validate_parser

    add_train_parser(sub)
    add_validate_parser(sub)

    from vfil.interop.commands import add_interop_parsers

    add_interop_parsers(sub)

    from vfil.render import add_render_parser

    add_render_parser(sub)

    ens = sub.add_parser(
        "ensemble",
        help="make one policy of several trained runs: the mean of their outputs each step",
        description="Writes OUT/ensemble.json naming the checkpoints of RUN... (each RUN its "
        "best checkpoint, or a checkpoint directory) and the SHA-256 of each. `vfil evaluate "
        "--vfil OUT` (or --cfil, `vfil sweep`) then runs them as one policy: every member reads "
        "the same inputs and keeps its own LSTM state; the leader command is the mean of their "
        "outputs. The members must share the method, the time-wise normalization and the "
        "training labels; a member changed afterwards is refused when the ensemble loads.",
    )
    ens.add_argument("runs", metavar="RUN", nargs="+", help="training runs (or checkpoints)")
    ens.add_argument("--out", required=True, type=output_directory, help="ensemble directory")
    ens.set_defaults(func=_cmd_ensemble)

    from vfil.eval.selection import DEFAULT_PROBE_SEED

    sel = sub.add_parser(
        "select",
        help="closed-loop model selection: probe every snapshot of a run, keep the best as "
        "RUN/selected",
        description="Runs a short seeded closed-loop probe of every snapshot of RUN "
        "(RUN/snapshots/epoch_NNN, written with --snapshot-every) and of RUN/best, at the run's "
        "training labels and heights only (never the evaluation's unseen labels) with trial seeds "
        "disjoint from the evaluation's. Ranks by (on-tempo successes, successes, -mean "
        "|achieved/label - 1|), writes RUN/selection.json (scores, per-cell counts, seeds, the "
        "open-loop validation loss as a diagnostic) and the winner to RUN/selected, which "
        "`vfil evaluate --vfil RUN/selected` then runs.",
    )
    sel.add_argument("run", metavar="RUN", help="training run directory written by `vfil train`")
    sel.add_argument("--data", required=True, help="the dataset the run was trained on")
    sel.add_argument(
        "--labels",
        default=None,
        help="comma-separated probe labels in Hz, each a training label (default: all of them)",
    )
    sel.add_argument(
        "--heights-cm", default=None, help="probe board heights in cm (default: all demonstrated)"
    )
    sel.add_argument(
        "--trials", type=_trials_per_cell, default=2, help="trials per cell (default 2)"
    )
    sel.add_argument(
        "--probe-seed",
        type=int,
        default=DEFAULT_PROBE_SEED,
        help=f"base seed of the probe's trials (default {DEFAULT_PROBE_SEED})",
    )
    sel.add_argument(
        "--eval-seed",
        type=int,
        default=0,
        help="base seed of the evaluation whose trial seeds the probe must avoid (default 0)",
    )
    sel.add_argument(
        "--duration", type=_positive_float, default=30.0, help="s per probe trial (default 30)"
    )
    sel.add_argument("--workers", type=_workers, default=None, help="processes (default: cores)")
    sel.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_runtime_options(sel)
    sel.set_defaults(func=_cmd_select)

    rep = sub.add_parser(
        "reproduce",
        help="the main job: collect, train VFIL and CFIL, evaluate, write report.md",
        description="Collects the 18 demonstrations, trains F2FL by VFIL and by CFIL, runs the "
        "paper's protocol for VFIL, CFIL and playback, and writes DIR/report.md with Table I "
        "for each method, the achieved-frequency plots and the settings (preset, seeds, "
        "software versions, machine). The quick preset takes 11–16 minutes on 2 cores "
        "(machines differ); "
        "--preset paper uses the published model size (a GPU is advisable).",
    )
    rep.add_argument("--out", required=True, type=output_directory, help="output directory")
    rep.add_argument(
        "--preset",
        default="quick",
        choices=("quick", "paper", "smoke"),
        help="model and training preset (default quick)",
    )
    rep.add_argument("--seed", type=int, default=0, help="base seed of everything (default 0)")
    rep.add_argument("--trials", type=int, default=5, help="trials per cell (default 5)")
    rep.add_argument("--workers", type=_workers, default=None, help="processes (default: cores)")
    rep.add_argument(
        "--train-seeds",
        type=int,
        default=1,
        help="training seeds per method, SEED … SEED+K-1, each evaluated on the same trial seeds; "
        "K > 1 pools them in eval/table.md with Wilson and seeds x trials bootstrap intervals "
        "(default 1: today's layout)",
    )
    rep.add_argument(
        "--select",
        action="store_true",
        help="choose each run's checkpoint by `vfil select` (closed-loop probe at the training "
        "labels) and evaluate RUN/selected instead of RUN/best",
    )
    rep.add_argument(
        "--ensemble",
        action="store_true",
        help="with --train-seeds K >= 2: also run each method's K checkpoints as one policy "
        "(the mean of their outputs, as `vfil ensemble`) and evaluate both ensembles on the "
        "same trial seeds into eval/ensemble/, reported beside the pooled seeds",
    )
    rep.add_argument(
        "--operator-pace",
        choices=("natural", "beat"),
        default="natural",
        help="how the operator model paces the phases before the wipe in the demonstrations "
        "(as `vfil collect --operator-pace`; default natural)",
    )
    rep.add_argument(
        "--feedback-passes",
        type=int,
        default=None,
        help="self-feedback passes for both methods' training, as `vfil train --feedback-passes` "
        "(default: each method's chosen recipe, 2 for quick VFIL and 0 for CFIL; "
        "docs/training.md measures 4)",
    )
    rep.add_argument(
        "--feedback-prob",
        type=float,
        default=None,
        help="probability per step that a feedback pass replaces a follower input, 0 to 1 "
        "(default: preset, 0.5)",
    )
    rep.add_argument(
        "--label-noise",
        type=float,
        default=None,
        help="label-input noise std (scaled units, one draw per sequence) for both methods' "
        "training, as `vfil train --label-noise` (default: each method's recipe, 3.0 for quick "
        "VFIL and 1.0 for CFIL; 1.0 gives the recipe before that, docs/training.md)",
    )
    rep.add_argument("--quiet", action="store_true", help="no progress bars")
    rep.set_defaults(func=_cmd_reproduce)

    robot = sub.add_parser(
        "robot", help="real CRANE-X7 arms over Dynamixel (see docs/real_arms.md)"
    )
    robot_sub = robot.add_subparsers(dest="robot_command", required=True, metavar="ACTION")
    chk = robot_sub.add_parser(
        "check",
        help="connect, report servos and offsets, run the conformance check at low current",
        description="Connects each arm (pings IDs 2-9, reads model and firmware, verifies modes "
        "and Current Limits, arms the bus watchdog), prints every servo and the encoder offsets, "
        "runs the robot interface's conformance check with torque limits at 0.3 of normal, and "
        "turns torque off. The arms move a little: keep them clear.",
    )
    chk.add_argument("--leader", default=None, help="the leader arm's serial port")
    chk.add_argument("--follower", default=None, help="the follower arm's serial port")
    chk.add_argument(
        "--baud", type=int, default=3_000_000, help="bus baud rate in bit/s (default 3000000)"
    )
    chk.add_argument(
        "--emulate", action="store_true", help="run on emulated servos instead of real ports"
    )
    chk.add_argument("--follower-only", action="store_true", help="with --emulate: no leader arm")
    chk.set_defaults(func=_cmd_robot_check)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``vfil`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, OSError) as exc:  # DatasetError is a ValueError
        message = str(exc)
        if isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):
            where = exc.filename or getattr(args, "out", None) or "the output"
            why = "a file-size limit hit" if exc.errno == errno.EFBIG else "no space left"
            message = f"{why} on the device writing {where}; free some space and rerun"
        print(f"vfil {args.command}: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
