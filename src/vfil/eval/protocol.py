"""The paper's evaluation protocol: trials over methods × heights × labels, in parallel.

Default: VFIL, CFIL and playback; 5 trials at each commanded frequency 0.2, 0.6, 1.0, 1.4 Hz and
each board height 15 and 10 cm. Trial (height, label, k) gets the same variation seed for every
method, so methods are compared on the same scenes.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from vfil.arguments import check_range
from vfil.channels import N_JOINTS
from vfil.data.dataset import iter_dataset
from vfil.eval.executor import TrialExecutor, make_executor
from vfil.eval.latency import follower_tracking_lag
from vfil.eval.playback import playback_demonstration
from vfil.eval.trial import METHODS, TrialConfig, TrialResult, TrialSpec, run_trial
from vfil.model import Checkpoint, StepPolicy
from vfil.model.ensemble import EnsemblePolicy, load_policy
from vfil.runtime.interpolation import RuntimeConfig
from vfil.runtime.latency import LagCache
from vfil.runtime.leaders import LeaderSource, ModelLeader, PlaybackLeader
from vfil.tasks.wiping import BOARD_HEIGHT_RANGE_M
from vfil.timebase import BASE_FREQUENCY_HZ
from vfil.train.run_dir import training_labels_hz

PAPER_LABELS_HZ: tuple[float, ...] = (0.2, 0.6, 1.0, 1.4)
PAPER_HEIGHTS_M: tuple[float, ...] = (0.15, 0.10)
PAPER_TRIALS = 5
#: Commanded frequencies a trial may be asked for (Hz): the paper's 0.2–1.4 Hz and the sweep's
#: 0.1–2.0 Hz inside; beyond 3 Hz the arm cannot wipe and the model period nears the control
#: period.
LABEL_RANGE_HZ: tuple[float, float] = (0.05, 3.0)
MAX_TRIALS = 1000


@dataclass(frozen=True)
class EvaluationPlan:
    """Which trials to run; seeds are spawned from ``seed`` per (height, label, trial)."""

    methods: tuple[str, ...] = METHODS
    heights_m: tuple[float, ...] = PAPER_HEIGHTS_M
    labels_hz: tuple[float, ...] = PAPER_LABELS_HZ
    trials: int = PAPER_TRIALS
    seed: int = 0

    def __post_init__(self) -> None:
        bad = [m for m in self.methods if m not in METHODS]
        if bad or not self.methods:
            raise ValueError(f"methods {self.methods}: each must be one of {METHODS}")
        check_range("label", self.labels_hz, LABEL_RANGE_HZ, "Hz")
        check_range("board height", self.heights_m, BOARD_HEIGHT_RANGE_M, "cm", scale=100.0)
        for name, values in (("label", self.labels_hz), ("board height", self.heights_m)):
            if len(set(values)) != len(values):
                raise ValueError(f"{name}s {values}: each may be given once")
        if not 1 <= self.trials <= MAX_TRIALS:
            raise ValueError(f"trials={self.trials}: must lie in 1–{MAX_TRIALS}")

    def specs(self) -> list[TrialSpec]:
        """Every trial, methods outermost, with per-scene seeds shared across methods."""
        scenes = [
            (h, f, k) for h in self.heights_m for f in self.labels_hz for k in range(self.trials)
        ]
        children = np.random.SeedSequence(self.seed).spawn(len(scenes))
        seeds = [int(c.generate_state(1, dtype=np.uint32)[0]) for c in children]
        return [
            TrialSpec(m, h, f, k, s)
            for m in self.methods
            for (h, f, k), s in zip(scenes, seeds, strict=True)
        ]


@dataclass(frozen=True)
class Sources:
    """Where each method's leader comes from, and how the runtime delivers a model's output.

    ``runtime``: interpolation and lead (:class:`RuntimeConfig`). A measured lead replays the
    dataset's 0.6 Hz demonstration per (height, label) (:mod:`vfil.eval.latency`), cached in
    ``lag_cache``; ``leads_s`` holds the measured (height m, label Hz, lead s) triples.
    """

    vfil_checkpoint: Path | None = None
    cfil_checkpoint: Path | None = None
    dataset: Path | None = None
    playback_base_frequency_hz: float = BASE_FREQUENCY_HZ
    threaded_model: bool = False
    model_process: bool = False
    """Each trial's model steps in its own process (:mod:`vfil.runtime.model_process`): the same
    records, another core's time; for one trial at a time (``--workers 1``) on a small machine."""
    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)
    lag_cache: Path | None = None
    leads_s: tuple[tuple[float, float, float], ...] = ()

    def check(self, methods: tuple[str, ...]) -> None:
        """Refuses a plan whose methods lack their source, naming what is missing."""
        need = {
            "vfil": self.vfil_checkpoint,
            "cfil": self.cfil_checkpoint,
            "playback": self.dataset,
        }
        missing = [m for m in methods if need[m] is None]
        if missing:
            flags = {"vfil": "--vfil RUN", "cfil": "--cfil RUN", "playback": "--data DIR"}
            raise ValueError("no source for " + ", ".join(f"{m} ({flags[m]})" for m in missing))
        models = [m for m in methods if m in ("vfil", "cfil")]
        if models and self.runtime.measured_lead and self.dataset is None:
            raise ValueError(
                "the measured lead replays a demonstration: give --data DIR, or --lead none"
            )
        for method in models:  # every checkpoint loads, and was trained for its method
            path = self.vfil_checkpoint if method == "vfil" else self.cfil_checkpoint
            assert path is not None
            check_method(path, _policy(path)[1], method)

    def lead_for(self, height_m: float, f_label_hz: float) -> float | None:
        """The lead (s) of trials at this height and label: fixed, measured, or None if unknown."""
        if not self.runtime.measured_lead:
            return float(self.runtime.lead)
        for h, f, lead in self.leads_s:
            if abs(h - height_m) < 1e-9 and abs(f - f_label_hz) < 1e-12:
                return lead
        return None

    def with_measured_leads(self, specs: list[TrialSpec], config: TrialConfig) -> Sources:
        """These sources with the lead of every model trial's (height, label) measured."""
        if not self.runtime.measured_lead:
            return self
        pairs = sorted({(s.height_m, s.f_label_hz) for s in specs if s.method != "playback"})
        missing = [(h, f) for h, f in pairs if self.lead_for(h, f) is None]
        if not missing:
            return self
        measured = [(h, f, _measure_lead(self, h, f, config)) for h, f in missing]
        return replace(self, leads_s=self.leads_s + tuple(measured))


def _measure_lead(
    sources: Sources, height_m: float, f_label_hz: float, config: TrialConfig
) -> float:
    if sources.dataset is None:
        raise ValueError("the measured lead replays a demonstration: give --data DIR")
    record = follower_tracking_lag(
        sources.dataset,
        height_m,
        f_label_hz,
        config,
        base_frequency_hz=sources.playback_base_frequency_hz,
        cache=LagCache(sources.lag_cache) if sources.lag_cache is not None else None,
    )
    return float(record["lag_s"])


_POLICIES: dict[str, tuple[StepPolicy | EnsemblePolicy, Checkpoint]] = {}
_DEMONSTRATED: dict[str, tuple[np.ndarray, float, float]] = {}


def _demonstrated(dataset: Path) -> tuple[np.ndarray, float, float]:
    """The largest |θ_leader − θ_follower| (rad) per joint over every demonstration of
    ``dataset`` and the fastest and slowest demonstrations' labels (Hz), read in one pass
    (cached per process)."""
    key = str(dataset)
    if key not in _DEMONSTRATED:
        largest = np.zeros(N_JOINTS)
        fastest, slowest = 0.0, math.inf
        for episode in iter_dataset(dataset):
            offset = np.abs(np.asarray(episode.leader_theta) - np.asarray(episode.follower_theta))
            np.maximum(largest, offset.max(axis=0), out=largest)
            fastest = max(fastest, episode.meta.f_label_hz)
            slowest = min(slowest, episode.meta.f_label_hz)
        if not (largest > 0).all():
            raise ValueError(f"{dataset}: a joint's leader never left its follower: no bound")
        _DEMONSTRATED[key] = (largest, fastest, slowest)
    return _DEMONSTRATED[key]


def demonstrated_offset_rad(dataset: Path) -> np.ndarray:
    """The largest |θ_leader − θ_follower| (rad) per joint over every demonstration of
    ``dataset``: how far ahead of the follower a leader ever was (cached per process)."""
    return _demonstrated(dataset)[0]


def guard_speed_factor(f_label_hz: float, dataset: Path) -> float:
    """max(1, f / f_fastest): how much faster than the fastest demonstration of ``dataset``
    VFIL's motion runs at the label f (Hz), the factor of the ``speed`` guard scaling."""
    return max(1.0, f_label_hz / _demonstrated(dataset)[1])


def guard_slow_factor(f_label_hz: float, dataset: Path) -> float:
    """min(1, f / f_slowest): how much slower than the slowest demonstration of ``dataset``
    VFIL's motion runs at the label f (Hz), the factor of the ``slow`` guard scaling."""
    return min(1.0, f_label_hz / _demonstrated(dataset)[2])


def guard_factor(scaling: str, method: str, f_label_hz: float, dataset: Path) -> float:
    """The factor on the offset guard's bound of ``scaling`` for ``method`` at the label f
    (Hz): 1 for ``fixed`` and for CFIL, whose motion keeps the demonstrations' speed."""
    if method != "vfil" or scaling == "fixed":
        return 1.0
    if scaling == "speed":
        return guard_speed_factor(f_label_hz, dataset)
    if scaling == "slow":
        return guard_slow_factor(f_label_hz, dataset)
    raise ValueError(f"guard scaling {scaling!r}: expected fixed, speed or slow")


def guard_release(
    runtime: RuntimeConfig, method: str, f_label_hz: float, dataset: Path
) -> tuple[float, bool]:
    """The guard's release for ``method`` at the label f (Hz): its time constant (s; 0 = none)
    and whether it ends at the stroke's start. VFIL below the slowest demonstration of
    ``dataset`` (the evaluation's ``--data``, as for the slow guard), where its motion runs
    slower than any leader's did and stalls at the stroke's ends: throughout. Elsewhere, with
    ``guard_release_scope`` ``approach``: until the tempo servo's first turning point; with
    ``slow``, none. None for CFIL and with the guard off. A probe kept the release off the
    strokes above the labels: at 2.5 x beyond them it cost successes within ±5 %
    (docs/runtime.md)."""
    if method != "vfil" or not runtime.offset_guard or not runtime.guard_release_s:
        return 0.0, False
    if f_label_hz < _demonstrated(dataset)[2]:
        return runtime.guard_release_s, False
    if runtime.guard_release_scope == "approach" and runtime.tempo_gain:
        return runtime.guard_release_s, True
    return 0.0, False


def _policy(path: Path) -> tuple[StepPolicy | EnsemblePolicy, Checkpoint]:
    """The step policy of the checkpoint (or ensemble) at ``path`` and the checkpoint whose
    method and normalization it runs with (cached per process)."""
    key = str(path)
    if key not in _POLICIES:
        _POLICIES[key] = load_policy(path)
    return _POLICIES[key]


def check_method(path: Path, checkpoint: Checkpoint, method: str) -> None:
    """Refuses a checkpoint trained with another method (format 2 records it, typed)."""
    if checkpoint.method != method:
        raise ValueError(
            f"{path}: checkpoint was trained with method {checkpoint.method!r}, not {method!r}"
        )


def make_leader(
    spec: TrialSpec,
    sources: Sources,
    control_period_s: float,
    config: TrialConfig | None = None,
) -> LeaderSource:
    """The leader source of one trial's method (a missing measured lead is measured now)."""
    if spec.method == "playback":
        assert sources.dataset is not None
        demo, loop = playback_demonstration(
            sources.dataset, spec.height_m, sources.playback_base_frequency_hz
        )
        return PlaybackLeader(
            demo.leader_theta,
            demo.leader_omega,
            demo.leader_tau,
            demo.sample_rate_hz,
            spec.f_label_hz,
            base_frequency_hz=sources.playback_base_frequency_hz,
            control_period_s=control_period_s,
            loop_s=loop,
        )
    path = sources.vfil_checkpoint if spec.method == "vfil" else sources.cfil_checkpoint
    assert path is not None
    policy, checkpoint = _policy(path)
    check_method(path, checkpoint, spec.method)
    norm = checkpoint.normalization
    lead = sources.lead_for(spec.height_m, spec.f_label_hz)
    if lead is None:
        lead = _measure_lead(sources, spec.height_m, spec.f_label_hz, config or TrialConfig())
    offset_limit = None
    if sources.runtime.offset_guard:
        if sources.dataset is None:
            raise ValueError("the offset guard is bounded by the demonstrations: give --data DIR")
        offset_limit = sources.runtime.offset_guard * demonstrated_offset_rad(sources.dataset)
        # × 1.0 is exact: at a factor of 1 the bound is the fixed one bit for bit.
        offset_limit = offset_limit * guard_factor(
            sources.runtime.guard_scaling, spec.method, spec.f_label_hz, sources.dataset
        )
    release_s, until_stroke = (
        (0.0, False)
        if sources.dataset is None
        else guard_release(sources.runtime, spec.method, spec.f_label_hz, sources.dataset)
    )
    label_range = None
    if sources.runtime.label_input == "clamped":
        labels = training_labels_hz(checkpoint)
        label_range = (labels[0], labels[-1])
    return ModelLeader(
        policy,
        spec.method,
        spec.f_label_hz,
        base_frequency_hz=norm.base_frequency_hz,
        model_rate_hz=norm.model_rate_hz,
        control_period_s=control_period_s,
        threaded=sources.threaded_model,
        model_process=sources.model_process,
        interpolation=sources.runtime.interpolation,
        lead_s=lead,
        adapt_lead=sources.runtime.adapt_lead,
        tempo_gain=sources.runtime.tempo_gain if spec.method == "vfil" else 0.0,
        tempo_joint=sources.runtime.tempo_joint,
        tempo_hysteresis_rad=sources.runtime.tempo_hysteresis_rad,
        tempo_limit=sources.runtime.tempo_limit,
        tempo_first_gain=sources.runtime.tempo_first_gain or None,
        offset_limit_rad=offset_limit,
        guard_release_s=release_s,
        release_until_stroke=until_stroke,
        velocity_reference=sources.runtime.velocity_reference,
        average_observations=norm.average_observations,
        label_range_hz=label_range,
    )


def run_one_trial(
    spec: TrialSpec, sources: Sources, config: TrialConfig, traces: Path | None
) -> dict[str, object]:
    """One trial, as a pool job: its record (``TrialResult.to_dict``), its trace saved into
    ``traces`` as ``<spec.name>.npz``; one torch thread, as every trial runs."""
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass
    leader = make_leader(spec, sources, config.rig.sim.control_period_s, config)
    result, trace = run_trial(spec, leader, config)
    if traces is not None:
        trace.save(traces / f"{spec.name}.npz")
    return result.to_dict()


def evaluate(
    plan: EvaluationPlan,
    sources: Sources,
    config: TrialConfig | None = None,
    traces: Path | None = None,
    workers: int | None = None,
    progress: Callable[[int, int, TrialResult], None] | None = None,
    executor: TrialExecutor | None = None,
    done: Mapping[str, TrialResult] | None = None,
) -> list[TrialResult]:
    """Runs every planned trial (in parallel: ``executor``, by default a local process pool of
    ``workers``) and returns the results in plan order; trials in ``done`` (by
    :attr:`TrialSpec.name`) are not run again, their results are kept."""
    config = config or TrialConfig()
    sources.check(plan.methods)
    specs = plan.specs()
    check_cells(specs, sources)
    done = done or {}
    todo = [i for i, spec in enumerate(specs) if spec.name not in done]
    sources = sources.with_measured_leads([specs[i] for i in todo], config)  # before the fork
    results: list[TrialResult | None] = [done.get(spec.name) for spec in specs]
    if todo:
        executor = executor or make_executor(workers, None, len(todo))
        jobs = [(specs[i], sources, config, traces) for i in todo]
        for count, (j, record) in enumerate(executor.map_unordered(run_one_trial, jobs), start=1):
            result = results[todo[j]] = TrialResult(**record)
            if progress:
                progress(count, len(todo), result)
    return [r for r in results if r is not None]


def check_cells(specs: list[TrialSpec], sources: Sources) -> None:
    """Refuses, before the first trial, a plan one of whose cells cannot run: a playback height
    without its demonstration (or one with no wipe phase)."""
    heights = sorted({spec.height_m for spec in specs if spec.method == "playback"})
    for height in heights:
        assert sources.dataset is not None
        playback_demonstration(sources.dataset, height, sources.playback_base_frequency_hz)


@dataclass
class EvaluationOutput:
    """Paths of what an evaluation wrote."""

    results_json: Path
    tables: dict[str, Path] = field(default_factory=dict)
    plots: dict[str, Path] = field(default_factory=dict)
