"""``vfil reproduce``: demonstrations → two trained models → the paper's evaluation → report.md.

Presets: ``quick`` (the default) and ``paper`` run the full protocol — 18 demonstrations, 80
trials per learned method and 40 playback trials — with the small or the published model;
``smoke`` runs the same pipeline on a toy scale (3 short demonstrations, a tiny model, 2 short
trials per method) so that tests can check every file it writes.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import platform
import time
from dataclasses import dataclass, replace
from pathlib import Path

from vfil.atomic import write_text_atomically
from vfil.eval.protocol import EvaluationPlan, Sources
from vfil.eval.report import METHOD_TITLES
from vfil.eval.run import run_evaluation
from vfil.eval.trial import TrialConfig
from vfil.teleop.collect import CollectionPlan, collect_to_directory
from vfil.teleop.demonstration import CollectionConfig


@dataclass(frozen=True)
class ReproduceConfig:
    """What ``vfil reproduce`` runs."""

    out: Path
    preset: str = "quick"
    seed: int = 0
    trials: int = 5
    workers: int | None = None
    show_progress: bool = True

    def __post_init__(self) -> None:
        if self.preset not in ("quick", "paper", "smoke"):
            raise ValueError(f"preset {self.preset!r}: expected quick, paper or smoke")
        if self.trials < 1:
            raise ValueError(f"trials={self.trials}: must be >= 1")


def _stage_plans(
    config: ReproduceConfig,
) -> tuple[CollectionPlan, CollectionConfig, EvaluationPlan, TrialConfig]:
    collection = CollectionConfig()
    if config.preset == "smoke":
        short = replace(collection, operator=replace(collection.operator, trial_s=16.0))
        return (
            CollectionPlan(heights_m=(0.10,), repeats=1, seed=config.seed),
            short,
            EvaluationPlan(heights_m=(0.10,), labels_hz=(0.6, 1.4), trials=1, seed=config.seed),
            TrialConfig(duration_s=14.0),
        )
    return (
        CollectionPlan(seed=config.seed),
        collection,
        EvaluationPlan(trials=config.trials, seed=config.seed),
        TrialConfig(),
    )


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for package in ("vfil", "numpy", "mujoco", "torch", "h5py", "safetensors", "matplotlib"):
        try:
            out[package] = importlib.metadata.version(package)
        except importlib.metadata.PackageNotFoundError:  # pragma: no cover
            out[package] = "not installed"
    return out


def _machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}"


def reproduce(config: ReproduceConfig) -> Path:
    """Runs the whole pipeline into ``config.out`` and returns the path of report.md."""
    from vfil.train import TrainConfig, train, validate_run

    out = config.out
    out.mkdir(parents=True, exist_ok=True)
    collection_plan, collection_config, evaluation_plan, trial_config = _stage_plans(config)
    walls: dict[str, float] = {}
    t0 = time.perf_counter()
    demos = out / "demos"
    collect_to_directory(
        demos,
        collection_plan,
        collection_config,
        workers=config.workers,
        show_progress=config.show_progress,
    )
    walls["collect"] = time.perf_counter() - t0
    runs = {}
    validations = {}
    for method in ("vfil", "cfil"):
        t = time.perf_counter()
        run_dir = out / "runs" / method
        overrides = {"val_demos": 1} if config.preset == "smoke" else {}  # 3 demos only
        train_config = TrainConfig.from_preset(config.preset, seed=config.seed, **overrides)
        result = train(demos, run_dir, method, train_config, progress=config.show_progress)
        walls[f"train {method}"] = time.perf_counter() - t
        runs[method] = result
        validations[method] = validate_run(run_dir, demos)
    t = time.perf_counter()
    sources = Sources(
        vfil_checkpoint=runs["vfil"].best_checkpoint,
        cfil_checkpoint=runs["cfil"].best_checkpoint,
        dataset=demos,
        lag_cache=out / "eval" / "tracking_lag.json",
    )
    run_evaluation(
        out / "eval",
        evaluation_plan,
        sources,
        trial_config,
        workers=config.workers,
        show_progress=config.show_progress,
    )
    walls["evaluate"] = time.perf_counter() - t
    walls["total"] = time.perf_counter() - t0
    return write_report(out, config, evaluation_plan, walls, runs, validations, trial_config)


def _criterion_line(trial: TrialConfig) -> str:
    """The numbers behind a verdict, in words (see docs/task.md for their reasons)."""
    c = trial.contact
    scene = trial.rig.sim.scene
    return (
        f"contact lost when the normal force is below {c.min_normal_force_n:g} N or the felt is "
        f"lifted over {c.max_lift_m * 1000:g} mm for longer than {c.window_s * 1000:g} ms after "
        f"the grasp; at least max({trial.min_wipe_s:g} s, {trial.min_wipe_cycles:g} periods) of "
        f"wiping after the grasp; on tempo within ±{trial.tempo_tolerance * 100:g} % of the "
        f"label; eraser contact model `{scene.eraser_contact}`"
    )


def _runtime_line(settings: Path) -> str:
    """Interpolation, lead setting and the measured leads, from an evaluation's settings."""
    try:
        sources = json.loads(settings.read_text())["sources"]
    except (OSError, ValueError, KeyError):
        return "not recorded"
    runtime = sources.get("runtime", {})
    leads = sources.get("leads_s") or []
    measured = ", ".join(f"{h * 100:g} cm {f:g} Hz: {lead * 1e3:+.1f} ms" for h, f, lead in leads)
    return f"interpolation `{runtime.get('interpolation')}`, lead `{runtime.get('lead')}`" + (
        f" (measured tracking lags: {measured})" if measured else ""
    )


def _validation_lines(report: object) -> list[str]:
    summary = getattr(report, "summary", None)
    text = summary() if callable(summary) else str(report)
    return ["```", text.rstrip(), "```"]


def write_report(
    out: Path,
    config: ReproduceConfig,
    plan: EvaluationPlan,
    walls: dict[str, float],
    runs: dict,
    validations: dict,
    trial_config: TrialConfig | None = None,
) -> Path:
    """DIR/report.md: Table I per method, the frequency plots, settings and timings."""
    table = (out / "eval" / "table.md").read_text()
    lines = [
        "# vfil reproduce — report",
        "",
        f"Command: `vfil reproduce --out {out} --preset {config.preset} --seed {config.seed}"
        f" --trials {config.trials}`",
        "",
        f"Protocol: methods {', '.join(plan.methods)}; heights "
        f"{', '.join(f'{h * 100:g} cm' for h in plan.heights_m)}; labels "
        f"{', '.join(f'{f:g} Hz' for f in plan.labels_hz)}; {plan.trials} trial(s) per cell.",
        "",
        "## Success rates",
        "",
        table,
        "The paper (real CRANE-X7 arms, 8 × 200 LSTM): VFIL 34/40 (85 %), CFIL 29/40 (73 %).",
        "",
        "## Achieved against commanded frequency",
        "",
    ]
    for method in ("vfil", "cfil", "playback"):
        if (out / "eval" / f"frequencies_{method}.png").exists():
            lines.append(f"![{METHOD_TITLES[method]}](eval/frequencies_{method}.png)")
            lines.append("")
    lines += ["## Training", ""]
    lines += [
        "| method | epochs | best epoch | best loss (scaled MSE) | monitor | stop | wall s |",
        "|---|---|---|---|---|---|---|",
    ]
    for method, r in runs.items():
        lines.append(
            f"| {method} | {r.epochs_completed} | {r.best_epoch} | {r.best_loss:.4g} | "
            f"{r.monitor} | {r.stop_reason} | {r.wall_s:.0f} |"
        )
    lines += [
        "",
        "Loss curves: `runs/vfil/loss.png`, `runs/cfil/loss.png`; open-loop validation "
        "plots in `runs/<method>/validation/`.",
    ]
    lines += ["", "## Open-loop validation (held-out demonstrations)", ""]
    for method, report in validations.items():
        lines.append(f"**{method}**")
        lines.append("")
        lines += _validation_lines(report)
        lines.append("")
    lines += [
        "## Settings",
        "",
        f"- preset: `{config.preset}`; base seed: {config.seed} (every demonstration and trial "
        "seed is spawned from it and recorded in `demos/dataset.json`, `eval/results.json`)",
        f"- trials per cell: {plan.trials}; workers: {config.workers or os.cpu_count()}",
        f"- runtime (Algorithm 2's delivery): {_runtime_line(out / 'eval' / 'settings.json')}",
        f"- success criterion: {_criterion_line(trial_config or TrialConfig())}",
        f"- software: {json.dumps(_versions())}",
        f"- machine: {_machine()}",
        "",
        "## Wall time",
        "",
        "| stage | s |",
        "|---|---|",
    ]
    lines += [f"| {stage} | {seconds:.1f} |" for stage, seconds in walls.items()]
    return write_text_atomically(out / "report.md", "\n".join(lines) + "\n")
