"""``vfil evaluate``: the protocol end to end, writing results.json, table.md and the figures."""

from __future__ import annotations

import hashlib
import json
import platform
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future
from dataclasses import asdict
from pathlib import Path

import numpy as np

import vfil
from vfil.atomic import write_json_atomically, write_text_atomically
from vfil.eval.executor import make_executor
from vfil.eval.protocol import EvaluationPlan, Sources, check_cells, evaluate, run_one_trial
from vfil.eval.report import frequency_plot, frequency_summary, reasons_table, success_table
from vfil.eval.trial import TrialConfig, TrialResult, TrialSpec
from vfil.model.ensemble import ENSEMBLE_FILE
from vfil.tasks.wiping import TrialTrace


def run_evaluation(
    out: Path,
    plan: EvaluationPlan,
    sources: Sources,
    config: TrialConfig | None = None,
    workers: int | None = None,
    show_progress: bool = True,
    ray_address: str | None = None,
    resume: bool = False,
    ahead: Mapping[str, TrialResult] | None = None,
) -> tuple[list[TrialResult], float]:
    """Runs the plan and writes results.json, settings.json, table.md, frequencies_*.png; on
    the Ray cluster at ``ray_address`` when one is given, else in local processes.

    Every source and cell is checked before anything in ``out`` changes. results.json is
    rewritten (atomically) as each trial finishes, so a crash or a kill keeps every finished
    trial; ``resume`` keeps the trials an earlier run of the same plan recorded (with their
    traces) and runs only the others. ``ahead``: trials of this plan the caller already ran
    into ``out/traces`` (:func:`run_trials_while`), kept the same way.
    """
    config = config or TrialConfig()
    sources.check(plan.methods)
    if sources.dataset is not None and not (sources.dataset / "dataset.json").is_file():
        raise FileNotFoundError(f"{sources.dataset}: no dataset here (expected dataset.json)")
    check_cells(plan.specs(), sources)
    planned = {spec.name for spec in plan.specs()}
    strays = sorted(set(ahead or {}) - planned)
    missing = sorted(n for n in ahead or {} if not (out / "traces" / f"{n}.npz").is_file())
    if strays or missing:
        raise ValueError(
            f"trials run ahead that this plan cannot keep: {', '.join(strays + missing)} "
            "(not in the plan, or no trace in " + str(out / "traces") + ")"
        )
    if resume:
        done = _finished_trials(out, plan, _setup(sources, config))
    else:
        done = {}
        _refuse_over_kept_work(out)
    done.update(ahead or {})
    sources = sources.with_measured_leads(plan.specs(), config)  # recorded in settings.json
    out.mkdir(parents=True, exist_ok=True)
    if not resume:  # a fresh run supersedes an earlier one: its records go before its traces
        (out / "results.json").unlink(missing_ok=True)
    keep = {f"{name}.npz" for name in done}
    for stale in (out / "traces").glob("*.npz"):  # traces of an earlier plan would mix in
        if stale.name not in keep:
            stale.unlink()
    write_json_atomically(
        out / "settings.json",
        {"plan": asdict(plan), "setup": _setup(sources, config), "complete": False},
    )
    finished: dict[str, TrialResult] = dict(done)
    order = {spec.name: i for i, spec in enumerate(plan.specs())}
    bar = None
    if show_progress:
        from tqdm import tqdm

        bar = tqdm(
            total=len(plan.specs()), initial=len(done), desc="trials", unit="trial", file=sys.stderr
        )

    def tick(count: int, total: int, result: TrialResult) -> None:
        finished[_name(result)] = result
        _write_partial(out, sorted(finished.values(), key=lambda r: order[_name(r)]))
        if bar is not None:
            mark = "ok" if result.success else "fail"
            bar.set_postfix_str(
                f"{result.method} {result.height_cm:g} cm {result.f_label:g} Hz {mark}"
            )
            bar.update(1)

    start = time.perf_counter()
    try:
        executor = make_executor(workers, ray_address, len(plan.specs()))
        results = evaluate(
            plan,
            sources,
            config,
            traces=out / "traces",
            progress=tick,
            executor=executor,
            done=done,
        )
    finally:
        if bar is not None:
            bar.close()
    elapsed = time.perf_counter() - start
    write_results(out, results)
    write_json_atomically(
        out / "settings.json",
        {
            "plan": asdict(plan),
            "sources": {
                k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(sources).items()
            },
            **_trial_settings(config),
            "setup": _setup(sources, config),
            "wall_time_s": round(elapsed, 2),
            "executor": f"ray {ray_address}" if ray_address else f"local, {workers or 'cores'}",
            "vfil": vfil.__version__,
            "python": platform.python_version(),
            "numpy": np.__version__,
            "machine": f"{platform.machine()} {platform.processor()}".strip(),
        },
    )
    return results, elapsed


def run_trials_while(
    keep_going: Callable[[], bool],
    submit: Callable[..., Future],
    out: Path,
    specs: Sequence[TrialSpec],
    sources: Sources,
    config: TrialConfig,
    show_progress: bool = False,
) -> dict[str, TrialResult]:
    """Runs ``specs`` in order, one at a time through ``submit`` (a process pool's), into
    ``out/traces`` for as long as ``keep_going()``; returns those that finished, by name, for
    :func:`run_evaluation`'s ``ahead``.

    ``vfil reproduce`` runs the trials of the model that finished training first on the core
    the other's training leaves idle. Every trial is a pure function of its spec, sources and
    config (the measured leads come from the same cache), so the records are those
    :func:`run_evaluation` would have made.
    """
    traces = out / "traces"
    traces.mkdir(parents=True, exist_ok=True)
    finished: dict[str, TrialResult] = {}
    if not specs or not keep_going():
        return finished
    sources = submit(Sources.with_measured_leads, sources, list(specs), config).result()
    bar = None
    if show_progress:
        from tqdm import tqdm

        bar = tqdm(total=len(specs), desc="trials ahead", unit="trial", file=sys.stderr)
    try:
        for spec in specs:
            if not keep_going():
                break
            record = submit(run_one_trial, spec, sources, config, traces).result()
            finished[spec.name] = TrialResult(**record)
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return finished


def _name(result: TrialResult) -> str:
    """The trial's :attr:`TrialSpec.name` from its record."""
    return TrialSpec(
        result.method, result.height_cm / 100, result.f_label, result.trial, result.seed
    ).name


def _write_partial(out: Path, results: list[TrialResult]) -> None:
    """results.json of the trials finished so far (the tables come at the end)."""
    write_json_atomically(out / "results.json", [r.to_dict() for r in results])


def _trial_settings(config: TrialConfig) -> dict[str, object]:
    """The trial's duration, placement scatter, success criterion and eraser, as recorded."""
    return {
        "trial": {
            "duration_s": config.duration_s,
            "start_pose_std_rad": config.placement.start_pose_std_rad,
            "eraser_xy_scatter_m": config.placement.eraser_xy_scatter_m,
            "board_height_jitter_m": config.placement.board_height_jitter_m,
            **config.task.criterion_settings(),
        },
        "scene": {
            k: v
            for k, v in asdict(config.rig.sim.scene).items()
            if k.startswith(("eraser", "felt", "board_friction"))
        },
    }


def _setup(sources: Sources, config: TrialConfig) -> dict[str, object]:
    """What must agree for an earlier run's trials to join a resumed one: the checkpoints (path
    and the SHA-256 of their manifest), the dataset, the runtime, the trial and the scene."""
    out: dict[str, object] = {}
    for key, value in asdict(sources).items():
        # Measured from the rest, where they are kept, and where the model runs: the same
        # records either way.
        if key in ("leads_s", "lag_cache", "model_process"):
            continue
        if isinstance(value, Path):
            manifest = value / "checkpoint.json"
            if not manifest.is_file():  # an ensemble: its file names each member's digest
                manifest = value / ENSEMBLE_FILE
            if manifest.is_file():
                digest = hashlib.sha256(manifest.read_bytes()).hexdigest()
                out[f"{key}_sha256"] = digest
            value = str(value)
        out[key] = value
    return json.loads(json.dumps({"sources": out, **_trial_settings(config)}))


def _refuse_over_kept_work(out: Path) -> None:
    """A fresh evaluation must not delete the trials an interrupted one (settings.json still
    "complete": false) recorded; over a finished evaluation it runs and supersedes it."""
    try:
        settings = json.loads((out / "settings.json").read_text())
        kept = len(json.loads((out / "results.json").read_text()))
    except (OSError, ValueError):
        return  # nothing readable to keep
    if isinstance(settings, dict) and settings.get("complete") is False and kept:
        raise ValueError(
            f"{out}: an interrupted evaluation recorded {kept} finished "
            f"trial{'s' if kept != 1 else ''} there; pass --resume to keep them and run only "
            f"the others, or remove {out / 'results.json'} to start over"
        )


def _finished_trials(
    out: Path, plan: EvaluationPlan, setup: dict[str, object]
) -> dict[str, TrialResult]:
    """The trials of ``plan`` an earlier run into ``out`` recorded, with their traces.

    Refuses to resume another plan's evaluation, or one run with other checkpoints, runtime,
    trial or scene settings (settings.json records them).
    """
    results_path, settings_path = out / "results.json", out / "settings.json"
    if not results_path.is_file():
        return {}
    if settings_path.is_file():
        try:
            recorded = json.loads(settings_path.read_text()).get("plan")
        except (ValueError, AttributeError) as exc:
            raise ValueError(f"{settings_path}: unreadable ({exc}); cannot resume") from None
        if recorded is not None and recorded != json.loads(json.dumps(asdict(plan))):
            raise ValueError(
                f"{settings_path}: the evaluation in {out} ran another plan; cannot resume it "
                "with this one (choose another --out)"
            )
        earlier = json.loads(settings_path.read_text()).get("setup")
        if earlier is not None and earlier != setup:
            differ = sorted(
                f"{part}.{k}"
                for part in ("sources", "trial", "scene")
                for k in set(earlier.get(part, {})) | set(setup.get(part, {}))  # type: ignore[union-attr]
                if earlier.get(part, {}).get(k) != setup.get(part, {}).get(k)  # type: ignore[union-attr]
            )
            raise ValueError(
                f"{settings_path}: the evaluation in {out} ran with other settings "
                f"({', '.join(differ) or 'setup'}); cannot resume it with these (choose "
                "another --out)"
            )
    try:
        records = json.loads(results_path.read_text())
        results = [TrialResult(**r) for r in records]
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{results_path}: not a results file ({exc}); cannot resume") from None
    wanted = {spec.name: spec for spec in plan.specs()}
    done = {}
    for result in results:
        name = _name(result)
        spec = wanted.get(name)
        if (
            spec is not None
            and spec.seed == result.seed
            and (out / "traces" / f"{name}.npz").is_file()
        ):
            done[name] = result
    return done


def write_results(out: Path, results: list[TrialResult]) -> None:
    """results.json, table.md (one Table I per method) and one frequency plot per method."""
    write_json_atomically(out / "results.json", [r.to_dict() for r in results])
    methods = [m for m in ("vfil", "cfil", "playback") if any(r.method == m for r in results)]
    parts = ["# Success rates (Table I layout)", ""]
    for method in methods:
        parts += [
            success_table(results, method),
            "On tempo (beyond the paper): a success whose achieved frequency is within the "
            "tolerance of the label.",
            "",
            success_table(results, method, on_tempo=True),
            "Achieved wiping frequency, successful trials:",
            "",
            frequency_summary(results, method),
            "",
            reasons_table(results, method),
        ]
        frequency_plot(results, method, out / f"frequencies_{method}.png")
    write_text_atomically(out / "table.md", "\n".join(parts))


def recompute_from_traces(out: Path, config: TrialConfig | None = None) -> list[dict[str, object]]:
    """Success and frequency of every trial recomputed from its saved trace (a check on results)."""
    config = config or TrialConfig()
    rows = []
    for path in sorted((out / "traces").glob("*.npz")):
        measured = config.task.measure(TrialTrace.load(path))
        rows.append({"trace": path.name, **measured})
    return rows
