"""``vfil reproduce``: demonstrations → two trained models → the paper's evaluation → report.md.

Presets: ``quick`` (the default) and ``paper`` run the full protocol — 18 demonstrations, 80
trials per learned method and 40 playback trials — with the small or the published model;
``smoke`` runs the same pipeline on a toy scale (3 short demonstrations, a tiny model, 2 short
trials per method) so that tests can check every file it writes.

``train_seeds`` K > 1 trains K seeds per method (base seed + i) into ``runs/<method>/seed_<s>/``,
evaluates each into ``eval/seed_<s>/`` with the same trial seeds (playback, which does not
depend on training, with the first only), and writes ``eval/table.md`` pooled over the seeds —
per-seed totals, and per cell the pooled rate with a 95 % Wilson interval over the pooled trials
and a seeded bootstrap over seeds × trials — plus ``eval/statistics.json``. K = 1 writes today's
layout (``runs/<method>/``, ``eval/``). ``select`` runs the closed-loop probe of
:mod:`vfil.eval.selection` on every trained run and evaluates ``RUN/selected`` instead of
``RUN/best``; its wall time is a row of the report's wall-time table. ``ensemble`` (K > 1)
also writes ``runs/<method>/ensemble/`` — the mean of that method's K evaluated checkpoints
(:mod:`vfil.model.ensemble`) — and evaluates both ensembles into ``eval/ensemble/`` on the same
trial seeds, in the report beside the pooled seeds.

On two or more cores VFIL and CFIL train at once, and when one has finished (CFIL, in about
half VFIL's time) its trials and playback's run on the core it freed while the other still
trains; the evaluation then runs the rest. Every trial is a pure function of its seed, so
``results.json`` and the traces are those of running all trials after training.
"""

from __future__ import annotations

import importlib.metadata
import json
import multiprocessing as mp
import os
import platform
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from vfil.atomic import write_json_atomically, write_text_atomically
from vfil.eval.protocol import EvaluationPlan, Sources
from vfil.eval.report import (
    METHOD_TITLES,
    frequency_plot,
    frequency_summary,
    pooled_success_table,
    reasons_table,
    seed_totals_table,
)
from vfil.eval.run import run_evaluation, run_trials_while
from vfil.eval.selection import SelectionResult, select_checkpoint
from vfil.eval.statistics import BOOTSTRAP_RESAMPLES, bootstrap_interval, wilson_interval
from vfil.eval.trial import TrialConfig, TrialResult
from vfil.model.ensemble import write_ensemble
from vfil.presets import PRESETS, Preset, preset
from vfil.processes import die_with_parent
from vfil.render import watch_evaluation
from vfil.teleop.collect import collect_to_directory
from vfil.teleop.operator import PACES
from vfil.train import TrainConfig, train, validate_run


@dataclass(frozen=True)
class ReproduceConfig:
    """What ``vfil reproduce`` runs."""

    out: Path
    preset: str = "quick"
    seed: int = 0
    trials: int = 5
    workers: int | None = None
    show_progress: bool = True
    train_seeds: int = 1
    """Training seeds per method (seed, seed + 1, …), each evaluated with the same trial seeds."""
    select: bool = False
    """Pick each run's checkpoint by the closed-loop probe (`vfil select`) instead of best."""
    bootstrap_resamples: int = BOOTSTRAP_RESAMPLES
    """Resamples of the seeds × trials bootstrap (train_seeds > 1)."""
    bootstrap_seed: int = 0
    """Seed of the bootstrap's resampling."""
    operator_pace: str = "natural"
    """How the operator model paces the phases before the wipe (:data:`PACES`)."""
    feedback_passes: int | None = None
    """Self-feedback passes for both methods' training; None keeps each method's recipe
    (:data:`vfil.train.config.METHOD_RECIPES`)."""
    feedback_prob: float | None = None
    """Probability per step that a feedback pass replaces a follower input; None: the preset's."""
    label_noise: float | None = None
    """Label-input noise std (scaled) for both methods' training; None keeps each method's
    recipe (quick: 3.0 for VFIL, 1.0 for CFIL; 1.0 for both is the recipe before that)."""
    ensemble: bool = False
    """Also evaluate each method's ensemble of its ``train_seeds`` runs (needs K >= 2)."""

    def __post_init__(self) -> None:
        if self.preset not in PRESETS:
            raise ValueError(f"preset {self.preset!r}: expected one of {', '.join(PRESETS)}")
        if self.trials < 1:
            raise ValueError(f"trials={self.trials}: must be >= 1")
        if isinstance(self.train_seeds, bool) or not isinstance(self.train_seeds, int):
            raise ValueError(f"train_seeds={self.train_seeds!r}: must be an integer >= 1")
        if self.train_seeds < 1:
            raise ValueError(f"train_seeds={self.train_seeds}: must be >= 1 (training seeds)")
        if self.ensemble and self.train_seeds < 2:
            raise ValueError(
                f"ensemble with train_seeds={self.train_seeds}: an ensemble needs at least 2 "
                "training seeds (--train-seeds K, K >= 2)"
            )
        if self.bootstrap_resamples < 1:
            raise ValueError(f"bootstrap_resamples={self.bootstrap_resamples}: must be >= 1")
        if self.operator_pace not in PACES:
            raise ValueError(
                f"operator_pace={self.operator_pace!r}: expected one of {', '.join(PACES)}"
            )
        pipeline_stages(self).training("vfil")  # a bad recipe option is refused here, not later

    @property
    def training_overrides(self) -> dict[str, Any]:
        """The training fields these options replace, for both methods alike."""
        given = {
            "feedback_passes": self.feedback_passes,
            "feedback_prob": self.feedback_prob,
            "label_noise_std": self.label_noise,
        }
        return {name: value for name, value in given.items() if value is not None}


def pipeline_stages(config: ReproduceConfig) -> Preset:
    """What each stage runs: the preset at the pipeline's seed and trials, with its options
    (the operator's pace, the training recipe's feedback and label noise) applied."""
    stages = preset(config.preset, config.seed, config.trials)
    operator = replace(stages.collection.operator, pace=config.operator_pace)
    return replace(
        stages,
        collection=replace(stages.collection, operator=operator),
        training_overrides={**stages.training_overrides, **config.training_overrides},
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


def _parallel_training(config: ReproduceConfig) -> bool:
    """Train VFIL and CFIL at once when two cores are there (each run uses one thread)."""
    return (config.workers or os.cpu_count() or 1) >= 2 and sys.platform.startswith("linux")


def _train_one(demos: Path, run_dir: Path, method: str, train_config: TrainConfig, progress: bool):
    """One training run of the pipeline (a process-pool job)."""
    return train(demos, run_dir, method, train_config, progress=progress)


@dataclass(frozen=True)
class _Ahead:
    """The evaluation that follows a seed's training, for the trials that can run before it
    ends: its directory, plan, sources without checkpoints, and trial settings."""

    out: Path
    plan: EvaluationPlan
    sources: Sources
    trial: TrialConfig


def _train_both(
    demos: Path,
    out: Path,
    seed: int,
    multi: bool,
    config: ReproduceConfig,
    ahead: _Ahead | None = None,
) -> tuple[dict, dict[str, TrialResult]]:
    """VFIL and CFIL at one training seed: in two processes on a multi-core machine.

    With ``ahead``, once one method has trained, its trials and playback's run one at a time
    on the core it left idle for as long as the other still trains (CFIL's run is about half
    of VFIL's); they come back by name, for :func:`run_evaluation`'s ``ahead``.
    """
    dirs = {
        m: out / "runs" / m / f"seed_{seed}" if multi else out / "runs" / m
        for m in ("vfil", "cfil")
    }
    stages = pipeline_stages(config)
    configs = {m: stages.training(m, seed=seed) for m in dirs}
    if not _parallel_training(config):
        trained = {
            m: _train_one(demos, d, m, configs[m], config.show_progress) for m, d in dirs.items()
        }
        return trained, {}
    context = mp.get_context("fork")
    with ProcessPoolExecutor(
        max_workers=2, mp_context=context, initializer=die_with_parent
    ) as pool:
        futures = {
            m: pool.submit(_train_one, demos, d, m, configs[m], False) for m, d in dirs.items()
        }
        early: dict[str, TrialResult] = {}
        if ahead is not None:
            wait(futures.values(), return_when=FIRST_COMPLETED)
            first = next(m for m, f in futures.items() if f.done())
            other = futures["cfil" if first == "vfil" else "vfil"]
            if futures[first].exception() is None:
                checkpoint = futures[first].result().best_checkpoint
                early = run_trials_while(
                    lambda: not other.done(),
                    pool.submit,
                    ahead.out,
                    [s for s in ahead.plan.specs() if s.method in (first, "playback")],
                    replace(ahead.sources, **{f"{first}_checkpoint": checkpoint}),
                    ahead.trial,
                    show_progress=config.show_progress,
                )
        return {m: f.result() for m, f in futures.items()}, early


def reproduce(config: ReproduceConfig) -> Path:
    """Runs the whole pipeline into ``config.out`` and returns the path of report.md."""
    out = config.out
    earlier = [p.name for p in (out / "demos" / "dataset.json", out / "runs") if p.exists()]
    if earlier:
        # Collecting again would replace the demonstrations the earlier runs were split on.
        raise ValueError(
            f"{out}: holds an earlier reproduction ({', '.join(earlier)}); nothing was changed: "
            "choose another --out"
        )
    out.mkdir(parents=True, exist_ok=True)
    stages = pipeline_stages(config)
    collection_plan, collection_config = stages.collection_plan, stages.collection
    evaluation_plan, trial_config = stages.evaluation_plan, stages.trial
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
    selections: dict[str, SelectionResult] = {}
    multi = config.train_seeds > 1
    seeds = [config.seed + i for i in range(config.train_seeds)]
    by_seed: dict[int, list[TrialResult]] = {}
    members: dict[str, list[Path]] = {"vfil": [], "cfil": []}
    lag_cache = out / "eval" / "tracking_lag.json"
    for seed in seeds:
        chosen = {}
        plan = evaluation_plan
        if multi and seed != seeds[0]:  # playback does not depend on the training seed
            plan = replace(plan, methods=tuple(m for m in plan.methods if m != "playback"))
        evaluation = out / "eval" / f"seed_{seed}" if multi else out / "eval"
        # Selection picks each run's checkpoint after both have trained: nothing can run ahead.
        ahead = (
            None
            if config.select
            else _Ahead(evaluation, plan, Sources(dataset=demos, lag_cache=lag_cache), trial_config)
        )
        t = time.perf_counter()
        trained, early = _train_both(demos, out, seed, multi, config, ahead)
        if len(trained) > 1 and _parallel_training(config):
            stage = f"train both seed {seed}" if multi else "train both"
            with_trials = f", with {len(early)} trials on the freed core" if early else ""
            walls[f"{stage} (in parallel{with_trials})"] = time.perf_counter() - t
        for method in ("vfil", "cfil"):
            key = f"{method} seed {seed}" if multi else method
            run_dir = out / "runs" / method / f"seed_{seed}" if multi else out / "runs" / method
            result = trained[method]
            walls[f"train {key}"] = result.wall_s
            runs[key] = result
            validations[key] = validate_run(run_dir, demos)
            chosen[method] = result.best_checkpoint
            if config.select:
                t = time.perf_counter()
                selections[key] = select_checkpoint(
                    run_dir,
                    demos,
                    stages.selection,
                    trial_config=trial_config,
                    lag_cache=lag_cache,
                    workers=config.workers,
                    show_progress=config.show_progress,
                )
                chosen[method] = selections[key].selected
                walls[f"select {key}"] = time.perf_counter() - t
        for method, checkpoint in chosen.items():
            members[method].append(checkpoint)
        t = time.perf_counter()
        results = _evaluate(evaluation, plan, chosen, demos, lag_cache, trial_config, config, early)
        by_seed[seed] = results
        stage = f"evaluate seed {seed}" if multi else "evaluate"
        rest = f" (the other {len(results) - len(early)} trials)" if early else ""
        walls[stage + rest] = time.perf_counter() - t
    if multi:
        write_pooled(out / "eval", by_seed, config)
    if config.ensemble:
        t = time.perf_counter()
        evaluate_ensembles(out, members, evaluation_plan, trial_config, config, demos, lag_cache)
        walls[f"evaluate the ensembles of {len(seeds)} seeds"] = time.perf_counter() - t
    t = time.perf_counter()
    first = out / "eval" / f"seed_{seeds[0]}" if multi else out / "eval"
    watched = watch_evaluation(first, by_seed[seeds[0]], trial_config)
    walls["render"] = time.perf_counter() - t
    walls["total"] = time.perf_counter() - t0
    return write_report(
        out, config, evaluation_plan, walls, runs, validations, trial_config, selections, watched
    )


def evaluate_ensembles(
    out: Path,
    members: dict[str, list[Path]],
    plan: EvaluationPlan,
    trial_config: TrialConfig,
    config: ReproduceConfig,
    demos: Path,
    lag_cache: Path,
) -> list[TrialResult]:
    """``runs/<method>/ensemble/`` of each method's evaluated checkpoints, both evaluated
    into ``eval/ensemble/`` on the plan's trial seeds with the per-seed evaluations' data and
    measured leads (playback, which has no model, left out)."""
    ensembles = {
        method: write_ensemble(out / "runs" / method / "ensemble", paths).parent
        for method, paths in members.items()
    }
    plan = replace(plan, methods=tuple(m for m in plan.methods if m in ensembles))
    return _evaluate(
        out / "eval" / "ensemble", plan, ensembles, demos, lag_cache, trial_config, config
    )


def _evaluate(
    evaluation: Path,
    plan: EvaluationPlan,
    checkpoints: dict[str, Path],
    demos: Path,
    lag_cache: Path,
    trial_config: TrialConfig,
    config: ReproduceConfig,
    ahead: dict[str, TrialResult] | None = None,
) -> list[TrialResult]:
    """Both methods' ``checkpoints`` (and playback, if planned) evaluated into ``evaluation``
    on ``demos`` with the cached measured leads; ``ahead``: trials already run."""
    sources = Sources(
        vfil_checkpoint=checkpoints["vfil"],
        cfil_checkpoint=checkpoints["cfil"],
        dataset=demos,
        lag_cache=lag_cache,
    )
    results, _ = run_evaluation(
        evaluation,
        plan,
        sources,
        trial_config,
        workers=config.workers,
        show_progress=config.show_progress,
        ahead=ahead,
    )
    return results


def reproduce_command(out: Path, config: ReproduceConfig) -> str:
    """The ``vfil reproduce`` command line that makes this run again (every option that
    changes a result; --workers and --quiet change none)."""
    flags = f" --train-seeds {config.train_seeds}" if config.train_seeds > 1 else ""
    flags += " --select" if config.select else ""
    flags += " --ensemble" if config.ensemble else ""
    if config.operator_pace != ReproduceConfig.operator_pace:
        flags += f" --operator-pace {config.operator_pace}"
    if config.feedback_passes is not None:
        flags += f" --feedback-passes {config.feedback_passes}"
    if config.feedback_prob is not None:
        flags += f" --feedback-prob {config.feedback_prob:g}"
    if config.label_noise is not None:
        flags += f" --label-noise {config.label_noise:g}"
    return (
        f"vfil reproduce --out {out} --preset {config.preset} --seed {config.seed}"
        f" --trials {config.trials}{flags}"
    )


def write_pooled(out: Path, by_seed: dict[int, list[TrialResult]], config: ReproduceConfig) -> Path:
    """eval/table.md, eval/statistics.json and eval/frequencies_*.png pooled over the seeds."""
    boot = {"resamples": config.bootstrap_resamples, "seed": config.bootstrap_seed}
    methods = [
        m
        for m in ("vfil", "cfil", "playback")
        if any(r.method == m for rs in by_seed.values() for r in rs)
    ]
    pooled = [r for rows in by_seed.values() for r in rows]
    parts = [
        f"# Success rates pooled over {len(by_seed)} training seeds "
        f"({', '.join(map(str, by_seed))})",
        "",
        "Every training seed is evaluated on the same trial seeds; per-seed tables in "
        "`eval/seed_<s>/table.md`. Playback does not depend on training: it ran once, with the "
        f"first seed. Bootstrap: {boot['resamples']} resamples, seed {boot['seed']}.",
        "",
        "**Totals per training seed**",
        "",
        seed_totals_table(by_seed, methods),
    ]
    stats: dict[str, object] = {
        "train_seeds": list(by_seed),
        "bootstrap": {**boot, "level": 0.95, "over": "training seeds x trials"},
        "wilson": "over pooled trials",
        "methods": {},
    }
    for method in methods:
        for on_tempo in (False, True):
            parts += [pooled_success_table(by_seed, method, on_tempo, **boot), ""]
        parts += [
            "Achieved wiping frequency, successful trials of all seeds:",
            "",
            frequency_summary(pooled, method),
            "",
            reasons_table(pooled, method),
        ]
        frequency_plot(pooled, method, out / f"frequencies_{method}.png")
        stats["methods"][method] = _method_statistics(by_seed, method, boot)
    write_json_atomically(out / "statistics.json", stats)
    return write_text_atomically(out / "table.md", "\n".join(parts))


def _method_statistics(
    by_seed: dict[int, list[TrialResult]], method: str, boot: dict[str, int]
) -> dict[str, object]:
    """Per seed totals and, per cell and in all, pooled counts with both intervals."""
    runs = {s: [r for r in rows if r.method == method] for s, rows in by_seed.items()}
    runs = {s: rows for s, rows in runs.items() if rows}
    cells = sorted(
        {(r.height_cm, r.f_label) for rows in runs.values() for r in rows},
        key=lambda c: (-c[0], c[1]),
    )

    def pooled(keep) -> dict[str, object]:
        out: dict[str, object] = {}
        for name in ("success", "on_tempo"):
            groups = [[int(getattr(r, name)) for r in rows if keep(r)] for rows in runs.values()]
            k, n = sum(map(sum, groups)), sum(map(len, groups))
            out[name] = {
                "k": k,
                "n": n,
                "wilson_95": list(wilson_interval(k, n)),
                "bootstrap_95": list(bootstrap_interval([g for g in groups if g], **boot)),
            }
        return out

    return {
        "per_seed": {
            str(s): {
                "trials": len(rows),
                "successes": sum(r.success for r in rows),
                "on_tempo": sum(r.on_tempo for r in rows),
            }
            for s, rows in runs.items()
        },
        "total": pooled(lambda r: True),
        "cells": [
            {
                "height_cm": h,
                "f_label_hz": f,
                **pooled(lambda r, h=h, f=f: (r.height_cm, r.f_label) == (h, f)),
            }
            for h, f in cells
        ],
    }


def _criterion_line(trial: TrialConfig) -> str:
    """The numbers behind a verdict, in words (see docs/task.md for their reasons)."""
    task = trial.task
    c = task.contact
    scene = trial.rig.sim.scene
    return (
        f"contact lost when the normal force is below {c.min_normal_force_n:g} N or the felt is "
        f"lifted over {c.max_lift_m * 1000:g} mm for longer than {c.window_s * 1000:g} ms after "
        f"the grasp; at least max({task.min_wipe_s:g} s, {task.min_wipe_cycles:g} periods) of "
        f"wiping after the grasp; on tempo within ±{task.tempo_tolerance * 100:g} % of the "
        f"label; eraser contact model `{scene.eraser_contact}`"
    )


def _recipe_line(config: ReproduceConfig) -> str:
    """Each method's training recipe in a phrase: what the runs were trained with."""
    stages = pipeline_stages(config)
    parts = []
    for method in ("vfil", "cfil"):
        c = stages.training(method)
        feedback = (
            f"{c.feedback_passes} self-feedback pass(es) at p = {c.feedback_prob:g}"
            if c.feedback_passes
            else "teacher forcing"
        )
        observations = "averaged" if c.normalization.average_observations else "sampled"
        parts.append(
            f"{method.upper()} {feedback}, {observations} observations, torque noise "
            f"{c.torque_noise_std:g}, label noise {c.label_noise_std:g}, {c.max_epochs} epochs"
        )
    return "; ".join(parts)


def _settings_file(evaluation: Path) -> Path:
    """The evaluation's settings.json: DIR/eval's own, or its first seed's (--train-seeds K)."""
    own = evaluation / "settings.json"
    if own.exists():
        return own
    seeds = sorted(evaluation.glob("seed_*/settings.json"))
    return seeds[0] if seeds else own


def _runtime_line(settings: Path) -> str:
    """Interpolation, lead setting and the measured leads, from an evaluation's settings."""
    try:
        sources = json.loads(settings.read_text())["sources"]
    except (OSError, ValueError, KeyError):
        return "not recorded"
    runtime = sources.get("runtime", {})
    leads = sources.get("leads_s") or []
    measured = ", ".join(f"{h * 100:g} cm {f:g} Hz: {lead * 1e3:+.1f} ms" for h, f, lead in leads)
    label = runtime.get("label_input", "commanded")
    periods = runtime.get("adapt_lead")
    adapted = f" adapted in each trial over {periods:g} periods" if periods else ""
    gain, joint = runtime.get("tempo_gain"), runtime.get("tempo_joint")
    limit = runtime.get("tempo_limit")
    within = f" within [1/{limit:g}, {limit:g}]" if limit else ""
    tempo = f", VFIL's tempo servo at gain {gain:g} on joint {joint}{within}" if gain else ""
    guard = runtime.get("offset_guard")
    scaled = {
        "speed": ", VFIL's scaled by its speed beyond the fastest demonstration",
        "slow": ", VFIL's scaled by its speed below the slowest demonstration",
    }.get(runtime.get("guard_scaling"), "")
    release = runtime.get("guard_release_s")
    approach = runtime.get("guard_release_scope") == "approach"
    released = (
        ", VFIL's released below the slowest demonstration"
        + (" (and above it until the stroke starts)" if approach else "")
        + f" where a joint was beyond it for most of the last {release:g} s"
        if release
        else ""
    )
    bound = (
        f", offset guard {guard:g} x the demonstrated leader-follower offsets{scaled}{released}"
        if guard
        else ", no offset guard"
    )
    return (
        f"interpolation `{runtime.get('interpolation')}`, lead `{runtime.get('lead')}`{adapted}, "
        f"label input `{label}`{tempo}{bound}"
        + (f" (measured tracking lags: {measured})" if measured else "")
    )


def _validation_lines(report: object) -> list[str]:
    summary = getattr(report, "summary", None)
    text = summary() if callable(summary) else str(report)
    return ["```", text.rstrip(), "```"]


def _ensemble_lines(out: Path, config: ReproduceConfig) -> list[str]:
    """The report's section on the ensembles (``--ensemble``): their table and plots."""
    evaluation = out / "eval" / "ensemble"
    if not (config.ensemble and (evaluation / "table.md").is_file()):
        return []
    lines = [
        f"## The ensembles of the {config.train_seeds} training seeds",
        "",
        f"Each method's {config.train_seeds} evaluated checkpoints run as one policy (the mean "
        "of their outputs; `runs/<method>/ensemble/`), on the same trial seeds as the table "
        "above (`eval/ensemble/`).",
        "",
        (evaluation / "table.md").read_text(),
        "",
    ]
    for method in ("vfil", "cfil"):
        if (evaluation / f"frequencies_{method}.png").exists():
            title = METHOD_TITLES[method]
            lines += [f"![{title}, ensemble](eval/ensemble/frequencies_{method}.png)", ""]
    return lines


def _watch_lines(out: Path, watched: dict | None) -> list[str]:
    """The report's section of contact sheets (one success and one failure per method)."""
    if not watched:
        return []
    lines = ["## What the trials looked like", ""]
    if watched.get("note"):
        lines += [f"No contact sheets: {watched['note']}.", ""]
    for key, path in watched.get("sheets", {}).items():
        method, kind = key.split("_", 1)
        title = METHOD_TITLES.get(method, method)
        lines += [f"![{title}: a {kind}]({Path(path).relative_to(out)})", ""]
    if watched.get("video") is not None:
        rel = Path(watched["video"]).relative_to(out)
        lines += [f"A whole trial, replayed from its trace: [{rel}]({rel}) (`vfil render`).", ""]
    return lines


def write_report(
    out: Path,
    config: ReproduceConfig,
    plan: EvaluationPlan,
    walls: dict[str, float],
    runs: dict,
    validations: dict,
    trial_config: TrialConfig | None = None,
    selections: dict | None = None,
    watched: dict | None = None,
) -> Path:
    """DIR/report.md: Table I per method, the frequency plots, what the trials looked like,
    settings and timings."""
    table = (out / "eval" / "table.md").read_text()
    seeds_line = ""
    if config.train_seeds > 1:
        seeds_line = (
            f" {config.train_seeds} training seeds per method "
            f"({config.seed}–{config.seed + config.train_seeds - 1}), the same trial seeds "
            "for each."
        )
    lines = [
        "# vfil reproduce — report",
        "",
        f"Command: `{reproduce_command(out, config)}`",
        "",
        f"Protocol: methods {', '.join(plan.methods)}; heights "
        f"{', '.join(f'{h * 100:g} cm' for h in plan.heights_m)}; labels "
        f"{', '.join(f'{f:g} Hz' for f in plan.labels_hz)}; {plan.trials} trial(s) per cell."
        + seeds_line,
        "",
        "## Success rates",
        "",
        table,
        "The paper (real CRANE-X7 arms, 8 × 200 LSTM): VFIL 34/40 (85 %), CFIL 29/40 (73 %).",
        "",
        *_ensemble_lines(out, config),
        "## Achieved against commanded frequency",
        "",
    ]
    for method in ("vfil", "cfil", "playback"):
        if (out / "eval" / f"frequencies_{method}.png").exists():
            lines.append(f"![{METHOD_TITLES[method]}](eval/frequencies_{method}.png)")
            lines.append("")
    lines += _watch_lines(out, watched)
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
        "plots in `runs/<method>/validation/`."
        if config.train_seeds == 1
        else "Loss curves: `runs/<method>/seed_<s>/loss.png`; open-loop validation plots in "
        "`runs/<method>/seed_<s>/validation/`.",
    ]
    if selections:
        lines += [
            "",
            "## Closed-loop model selection",
            "",
            "Each run's checkpoint was chosen by `vfil select` (training labels only, trial "
            "seeds disjoint from the evaluation's; `RUN/selection.json`) and `RUN/selected` "
            "was evaluated instead of `RUN/best`.",
            "",
            "| run | selected | epoch | best epoch (val loss) | on tempo | successes | probe s |",
            "|---|---|---|---|---|---|---|",
        ]
        for key, sel in selections.items():
            top = sel.ranking[0]
            lines.append(
                f"| {key} | {sel.winner.name} | {sel.winner.epoch} | {runs[key].best_epoch} | "
                f"{top['score']['on_tempo']}/{top['trials']} | "
                f"{top['score']['successes']}/{top['trials']} | {sel.wall_s:.0f} |"
            )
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
        f"- demonstrations: operator pace `{config.operator_pace}` before the wipe "
        "(docs/demonstrations.md)",
        f"- training recipes (docs/training.md): {_recipe_line(config)}",
        f"- runtime (Algorithm 2's delivery): {_runtime_line(_settings_file(out / 'eval'))}",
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
