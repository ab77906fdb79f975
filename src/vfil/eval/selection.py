"""Closed-loop model selection: a short seeded probe of every snapshot of a run (and ``best``).

The open-loop validation loss rewards copying the follower's torque into the leader's and picks
epochs that never press in closed loop, so ``vfil select`` runs each candidate as the leader for a
few short trials — at the run's *training* labels (0.4, 0.6, 0.8 Hz for the paper's data) and
heights, never the evaluation's 0.2/1.0/1.4 Hz, and with trial seeds spawned from ``probe_seed``
(1 000 003 by default), which are checked to be disjoint from the evaluation plan's. Candidates
are ranked by the tuple

    (on-tempo successes, successes, −mean |achieved / label − 1| over the successes)

compared lexicographically; ties go to the lower open-loop validation loss, then the earlier
epoch. ``RUN/selection.json`` records every candidate's score, per-cell counts, trials, the
probe's settings and seeds, and its open-loop validation loss (as a diagnostic only); the winner
is re-saved (same tensors, ``extra`` saying where it came from) to ``RUN/selected/``, written in
a temporary directory and renamed into place.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from vfil.atomic import replace_directory, write_json_atomically
from vfil.eval.protocol import EvaluationPlan, Sources, evaluate
from vfil.eval.trial import TrialConfig, TrialResult
from vfil.model import CheckpointError, load_checkpoint, save_checkpoint
from vfil.runtime.interpolation import RuntimeConfig
from vfil.train import read_run_info
from vfil.train.run_dir import BEST_DIR, SNAPSHOTS_DIR, snapshot_dirs
from vfil.train.storage import dataset_digest, open_training_dataset

SELECTED_DIR = "selected"
SELECTION_FILE = "selection.json"
SELECTION_FORMAT = "vfil.eval.selection"
DEFAULT_PROBE_SEED = 1_000_003

__all__ = [
    "DEFAULT_PROBE_SEED",
    "SELECTED_DIR",
    "SELECTION_FILE",
    "Candidate",
    "SelectionConfig",
    "SelectionResult",
    "probe_plan",
    "score",
    "select_checkpoint",
]


@dataclass(frozen=True)
class SelectionConfig:
    """How the probe runs: labels (Hz) and heights (m) — None takes the run's dataset's —,
    trials per cell, seed, trial length (s), and the evaluation seed whose trials it must avoid."""

    labels_hz: tuple[float, ...] | None = None
    """Commanded frequencies of the probe, Hz; each must be a training label (None: all of them)."""
    heights_m: tuple[float, ...] | None = None
    """Board heights, m; each must be a demonstrated height (None: all of them)."""
    trials: int = 2
    """Trials per (height, label) cell."""
    probe_seed: int = DEFAULT_PROBE_SEED
    """Base seed of the probe's trial variation (spawned per cell and trial, as in the protocol)."""
    duration_s: float = 30.0
    """Length of one probe trial, s (the protocol's are 40 s)."""
    evaluation_seed: int = 0
    """Base seed of the evaluation whose trial seeds the probe must not reuse."""
    include_best: bool = True
    """Probe ``RUN/best`` too (skipped when a snapshot of the same epoch is probed)."""

    def __post_init__(self) -> None:
        """Validates every field, naming it, its value and what is allowed."""
        if isinstance(self.trials, bool) or not isinstance(self.trials, int) or self.trials < 1:
            raise ValueError(f"SelectionConfig.trials must be an integer ≥ 1, got {self.trials!r}")
        if not isinstance(self.probe_seed, int) or self.probe_seed < 0:
            raise ValueError(
                f"SelectionConfig.probe_seed must be an integer ≥ 0, got {self.probe_seed!r}"
            )
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(
                f"SelectionConfig.duration_s must be a finite number > 0 s, got {self.duration_s!r}"
            )
        for name in ("labels_hz", "heights_m"):
            value = getattr(self, name)
            if value is not None and not value:
                raise ValueError(f"SelectionConfig.{name} must be None or non-empty, got {value!r}")


@dataclass(frozen=True)
class Candidate:
    """One checkpoint probed: its name in RUN, directory, epoch and open-loop val loss."""

    name: str
    """``snapshots/epoch_NNN`` or ``best``."""
    path: Path
    """Checkpoint directory."""
    epoch: int
    """Training epoch (1-based) the weights are from."""
    val_loss: float | None
    """Open-loop validation MSE at that epoch (scaled units²), a diagnostic; None if no split."""
    also: tuple[str, ...] = ()
    """Other names of the same weights (``best`` when it is a probed snapshot's epoch)."""


@dataclass(frozen=True)
class SelectionResult:
    """What :func:`select_checkpoint` found and wrote."""

    winner: Candidate
    """The chosen candidate."""
    selected: Path
    """RUN/selected."""
    report: Path
    """RUN/selection.json."""
    ranking: tuple[dict[str, Any], ...]
    """Every candidate's row of selection.json, best first."""
    wall_s: float
    """Wall time of the whole selection, s."""


def score(results: Sequence[TrialResult]) -> tuple[int, int, float]:
    """Returns (on-tempo successes, successes, −mean |achieved/label − 1| of the successes).

    Without a success the tempo term is −inf, so it never beats a candidate that has one."""
    ok = [r for r in results if r.success and r.achieved_frequency_hz]
    tempo = (
        -sum(abs(r.achieved_frequency_hz / r.f_label - 1.0) for r in ok) / len(ok)
        if ok
        else -math.inf
    )
    return (sum(r.on_tempo for r in results), sum(r.success for r in results), tempo)


def _training_grid(run_dir: Path) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Returns the run dataset's labels (Hz, ascending) and heights (m, descending)."""
    info = read_run_info(run_dir)
    labels = sorted({round(float(d["f_label_hz"]), 9) for d in info.demos})
    heights = sorted({round(float(d["board_height_m"]), 9) for d in info.demos}, reverse=True)
    if not labels:
        raise ValueError(f"{run_dir}/run.json lists no demonstrations to take training labels from")
    return tuple(labels), tuple(heights)


def probe_plan(run_dir: str | Path, method: str, config: SelectionConfig) -> EvaluationPlan:
    """Returns the probe's plan: training labels and heights only, seeds from probe_seed."""
    labels, heights = _training_grid(Path(run_dir))
    chosen_labels = labels if config.labels_hz is None else tuple(config.labels_hz)
    chosen_heights = heights if config.heights_m is None else tuple(config.heights_m)
    unseen = [f for f in chosen_labels if all(abs(f - g) > 1e-9 for g in labels)]
    if unseen:
        raise ValueError(
            f"probe labels {unseen} Hz are not training labels of {run_dir} "
            f"({', '.join(f'{g:g}' for g in labels)} Hz): selection must never look at the "
            "evaluation's unseen labels"
        )
    off = [h for h in chosen_heights if all(abs(h - g) > 1e-9 for g in heights)]
    if off:
        raise ValueError(
            f"probe heights {off} m are not demonstrated heights of {run_dir} ({list(heights)} m)"
        )
    plan = EvaluationPlan(
        methods=(method,),
        heights_m=chosen_heights,
        labels_hz=chosen_labels,
        trials=config.trials,
        seed=config.probe_seed,
    )
    evaluation = {s.seed for s in EvaluationPlan(seed=config.evaluation_seed).specs()}
    shared = sorted({s.seed for s in plan.specs()} & evaluation)
    if shared:
        raise ValueError(
            f"probe seed {config.probe_seed} spawns trial seeds {shared[:3]} that the evaluation "
            f"(seed {config.evaluation_seed}) uses; choose another --probe-seed"
        )
    return plan


def _candidates(run_dir: Path, include_best: bool) -> list[Candidate]:
    """Returns the snapshots by epoch, then ``best`` unless a snapshot has its epoch."""
    snaps = snapshot_dirs(run_dir)
    if not snaps:
        raise ValueError(
            f"{run_dir} has no snapshots ({SNAPSHOTS_DIR}/epoch_NNN): train it with "
            "--snapshot-every N (the quick preset keeps every 5th epoch)"
        )
    found: list[Candidate] = []
    for d in snaps:
        extra = load_checkpoint(d).extra
        found.append(Candidate(f"{SNAPSHOTS_DIR}/{d.name}", d, int(extra["epoch"]), _loss(extra)))
    best = run_dir / BEST_DIR
    if include_best and (best / "checkpoint.json").is_file():
        extra = load_checkpoint(best).extra
        epoch = int(extra["epoch"])
        same = [i for i, c in enumerate(found) if c.epoch == epoch]
        if same:  # the same epoch's weights: probe them once, under both names
            found[same[0]] = Candidate(**{**asdict(found[same[0]]), "also": (BEST_DIR,)})
        else:
            found.append(Candidate(BEST_DIR, best, epoch, _loss(extra)))
    return found


def _loss(extra: dict[str, Any]) -> float | None:
    """Returns a checkpoint's recorded open-loop validation loss, or None."""
    value = extra.get("val_loss")
    return None if value is None else float(value)


def _cells(results: Sequence[TrialResult]) -> list[dict[str, Any]]:
    """Returns per (height, label) counts: trials, successes, on tempo."""
    keys = sorted({(r.height_cm, r.f_label) for r in results}, key=lambda k: (-k[0], k[1]))
    return [
        {
            "height_cm": h,
            "f_label_hz": f,
            "trials": sum(1 for r in results if (r.height_cm, r.f_label) == (h, f)),
            "successes": sum(r.success for r in results if (r.height_cm, r.f_label) == (h, f)),
            "on_tempo": sum(r.on_tempo for r in results if (r.height_cm, r.f_label) == (h, f)),
        }
        for h, f in keys
    ]


def _install(source: Path, run_dir: Path, extra: dict[str, Any]) -> Path:
    """Re-saves ``source`` with ``extra`` into RUN/selected via a temporary directory."""
    ckpt = load_checkpoint(source)
    return replace_directory(
        run_dir / SELECTED_DIR,
        lambda tmp: save_checkpoint(
            tmp,
            ckpt.model,
            ckpt.scaler,
            {**ckpt.extra, **extra, "kind": "selected"},
            method=ckpt.method,
            normalization=ckpt.normalization,
        ),
    )


def select_checkpoint(
    run_dir: str | Path,
    data_dir: str | Path,
    config: SelectionConfig | None = None,
    *,
    trial_config: TrialConfig | None = None,
    runtime: RuntimeConfig | None = None,
    lag_cache: Path | None = None,
    workers: int | None = None,
    show_progress: bool = True,
) -> SelectionResult:
    """Probes every snapshot (and best) of ``run_dir`` in closed loop; writes the winner.

    ``data_dir`` must be the dataset the run was trained on (its manifest digest is checked):
    the probe's labels and heights come from it. ``trial_config`` overrides everything of a
    trial but its length, which is ``config.duration_s``."""
    t0 = time.perf_counter()
    config = config or SelectionConfig()
    run = Path(run_dir)
    if not run.is_dir():
        raise FileNotFoundError(f"{run}: no such training run directory")
    info = read_run_info(run)
    open_training_dataset(data_dir)
    if dataset_digest(data_dir) != info.dataset_sha256:
        raise ValueError(
            f"--data {data_dir} is not the dataset {run} was trained on "
            f"({info.dataset_path}, manifest sha256 {info.dataset_sha256[:12]}…)"
        )
    plan = probe_plan(run, info.method, config)
    try:
        candidates = _candidates(run, config.include_best)
    except CheckpointError as e:
        raise ValueError(f"cannot read the checkpoints of {run}: {e}") from e
    trial = replace(trial_config or TrialConfig(), duration_s=config.duration_s)
    n_trials = len(plan.specs())
    bar = None
    if show_progress:
        from tqdm import tqdm

        bar = tqdm(
            total=n_trials * len(candidates),
            desc=f"select {info.method}",
            unit="trial",
            file=sys.stderr,
            dynamic_ncols=True,
        )
    rows: list[dict[str, Any]] = []
    keys: list[tuple[tuple[int, int, float], float, int]] = []
    try:
        for cand in candidates:
            if bar is not None:
                bar.set_postfix_str(f"epoch {cand.epoch}")

            def tick(done: int, total: int, result: TrialResult) -> None:
                if bar is not None:
                    bar.update(1)

            # The probe runs the runtime the evaluation runs (interpolation, measured lead).
            sources = Sources(
                **{f"{info.method}_checkpoint": cand.path},
                dataset=Path(data_dir),
                runtime=runtime or RuntimeConfig(),
                lag_cache=lag_cache,
            )
            t = time.perf_counter()
            results = evaluate(plan, sources, trial, workers=workers, progress=tick)
            s = score(results)
            val = math.inf if cand.val_loss is None else cand.val_loss
            keys.append((s, -val, -cand.epoch))
            rows.append(
                {
                    "name": cand.name,
                    "also": list(cand.also),
                    "epoch": cand.epoch,
                    "score": {
                        "on_tempo": s[0],
                        "successes": s[1],
                        "neg_mean_tempo_error": None if math.isinf(s[2]) else s[2],
                    },
                    "trials": len(results),
                    "val_loss": cand.val_loss,
                    "cells": _cells(results),
                    "results": [
                        {
                            "height_cm": r.height_cm,
                            "f_label_hz": r.f_label,
                            "trial": r.trial,
                            "seed": r.seed,
                            "success": r.success,
                            "on_tempo": r.on_tempo,
                            "achieved_frequency_hz": r.achieved_frequency_hz,
                            "reason": r.reason,
                        }
                        for r in results
                    ],
                    "wall_s": round(time.perf_counter() - t, 2),
                }
            )
    finally:
        if bar is not None:
            bar.close()
    order = sorted(range(len(candidates)), key=lambda i: keys[i], reverse=True)
    winner = candidates[order[0]]
    ranking = tuple({**rows[i], "rank": rank + 1} for rank, i in enumerate(order))
    summary = {
        "selected_from": winner.name,
        "selected_epoch": winner.epoch,
        "probe_seed": config.probe_seed,
    }
    selected = _install(winner.path, run, {"selection": summary})
    wall = time.perf_counter() - t0
    doc = {
        "format": SELECTION_FORMAT,
        "format_version": 1,
        "run": str(run),
        "method": info.method,
        "dataset": str(Path(data_dir).resolve()),
        "selected": {**summary, "path": SELECTED_DIR, "val_loss": winner.val_loss},
        "score_order": "on_tempo, successes, neg_mean_tempo_error (lexicographic, higher wins); "
        "ties: lower val_loss, then earlier epoch",
        "probe": {
            "labels_hz": list(plan.labels_hz),
            "heights_m": list(plan.heights_m),
            "trials_per_cell": plan.trials,
            "probe_seed": plan.seed,
            "trial_seeds": sorted({s.seed for s in plan.specs()}),
            "evaluation_seed_avoided": config.evaluation_seed,
            "duration_s": config.duration_s,
            "criterion": trial.task.criterion_settings(),
        },
        "candidates": list(ranking),
        "wall_s": round(wall, 2),
    }
    report = write_json_atomically(run / SELECTION_FILE, doc)
    return SelectionResult(winner, selected, report, ranking, wall)
