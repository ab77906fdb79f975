"""Collecting a demonstration set in parallel: the paper's 18 by default.

3 demonstrations at each of 0.4, 0.6, 0.8 Hz and each of 10 and 15 cm. Every episode's seed is
spawned from one base seed (``numpy.random.SeedSequence``), recorded in the episode and in the
dataset manifest, so the whole set is reproducible from that one number.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import platform
import shutil
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import vfil
from vfil.arguments import check_range
from vfil.data import Episode, append_episode, open_dataset, save_dataset
from vfil.processes import die_with_parent
from vfil.tasks.wiping import BOARD_HEIGHT_RANGE_M
from vfil.teleop.demonstration import (
    CollectionConfig,
    DemonstrationSpec,
    demonstration_fields,
    episode_from_fields,
)

PAPER_FREQUENCIES_HZ: tuple[float, ...] = (0.4, 0.6, 0.8)
PAPER_HEIGHTS_M: tuple[float, ...] = (0.10, 0.15)
PAPER_REPEATS = 3


#: Wiping frequencies a demonstration may be asked for (Hz): the operator model wipes in time
#: with a metronome; the paper's 0.4–0.8 Hz lie well inside, a 40 s demonstration still holds
#: several strokes at the slowest.
DEMO_FREQUENCY_RANGE_HZ: tuple[float, float] = (0.1, 2.0)
MAX_REPEATS = 100


@dataclass(frozen=True)
class CollectionPlan:
    """Which demonstrations to record: every (frequency, height, repeat) with a spawned seed."""

    frequencies_hz: tuple[float, ...] = PAPER_FREQUENCIES_HZ
    heights_m: tuple[float, ...] = PAPER_HEIGHTS_M
    repeats: int = PAPER_REPEATS
    seed: int = 0

    def __post_init__(self) -> None:
        check_range("frequency", self.frequencies_hz, DEMO_FREQUENCY_RANGE_HZ, "Hz")
        check_range("board height", self.heights_m, BOARD_HEIGHT_RANGE_M, "cm", scale=100.0)
        if not 1 <= self.repeats <= MAX_REPEATS:
            raise ValueError(f"repeats={self.repeats}: must lie in 1–{MAX_REPEATS}")
        if self.seed < 0:
            raise ValueError(f"seed={self.seed}: must be >= 0")

    def specs(self) -> list[DemonstrationSpec]:
        """The demonstrations in a fixed order, each with its own seed."""
        combos = [
            (f, h) for h in self.heights_m for f in self.frequencies_hz for _ in range(self.repeats)
        ]
        children = np.random.SeedSequence(self.seed).spawn(len(combos))
        return [
            DemonstrationSpec(
                f_label_hz=f,
                board_height_m=h,
                seed=int(child.generate_state(1, dtype=np.uint32)[0]),
            )
            for (f, h), child in zip(combos, children, strict=True)
        ]


def _pool_context() -> mp.context.BaseContext:
    # fork is cheap on Linux and nothing in the collection path holds threads; spawn elsewhere.
    return mp.get_context("fork" if sys.platform.startswith("linux") else "spawn")


def collect(
    plan: CollectionPlan,
    config: CollectionConfig | None = None,
    workers: int | None = None,
    progress: Callable[[int, int, DemonstrationSpec], None] | None = None,
    done: Mapping[int, Episode] | None = None,
    on_episode: Callable[[int, Episode], None] | None = None,
) -> list[Episode]:
    """Simulates every planned demonstration, in parallel over ``workers`` processes.

    Demonstrations in ``done`` (by plan index) are kept, not simulated again; ``on_episode``
    sees each new one as it finishes (to keep it on disk before the next ends).
    """
    config = config or CollectionConfig()
    specs = plan.specs()
    done = done or {}
    todo = [i for i in range(len(specs)) if i not in done]
    results: list[Episode | None] = [done.get(i) for i in range(len(specs))]
    workers = max(1, min(workers or os.cpu_count() or 1, max(len(todo), 1)))

    def finish(count: int, i: int, episode: Episode) -> None:
        results[i] = episode
        if on_episode:
            on_episode(i, episode)
        if progress:
            progress(count, len(todo), specs[i])

    if workers == 1:
        for count, i in enumerate(todo, start=1):
            finish(count, i, episode_from_fields(demonstration_fields(specs[i], config)))
    else:
        with ProcessPoolExecutor(
            max_workers=workers, mp_context=_pool_context(), initializer=die_with_parent
        ) as pool:
            futures = {pool.submit(demonstration_fields, specs[i], config): i for i in todo}
            for count, future in enumerate(as_completed(futures), start=1):
                finish(count, futures[future], episode_from_fields(future.result()))
    return [r for r in results if r is not None]


def collect_to_directory(
    out: str | os.PathLike[str],
    plan: CollectionPlan,
    config: CollectionConfig | None = None,
    workers: int | None = None,
    show_progress: bool = True,
    resume: bool = False,
) -> tuple[list[Episode], float]:
    """Collects the plan and writes it atomically as a dataset directory; returns (episodes, s).

    Each demonstration is kept in ``OUT/.partial`` (a dataset of its own) as soon as it
    finishes, so a crash or a kill loses none; ``resume`` keeps those of the same plan and
    collects only the others. The dataset itself is written at the end, in plan order, and
    ``.partial`` removed.
    """
    start = time.perf_counter()
    partial = Path(out) / PARTIAL_DIR
    config = config or CollectionConfig()
    if resume:
        done = _partial_demonstrations(partial, plan, config)
    else:
        done = {}
        _refuse_over_kept_work(partial)
    if not done:
        shutil.rmtree(partial, ignore_errors=True)
        save_dataset(partial, [], manifest_extra={"plan": _plan_record(plan, config)})
    bar = None
    if show_progress:
        from tqdm import tqdm

        todo = len(plan.specs()) - len(done)
        bar = tqdm(total=todo, desc="demonstrations", unit="demo", file=sys.stderr)

    def tick(done: int, total: int, spec: DemonstrationSpec) -> None:
        if bar is not None:
            bar.set_postfix_str(f"{spec.f_label_hz:g} Hz, {spec.board_height_m * 100:g} cm")
            bar.update(1)

    def keep(i: int, episode: Episode) -> None:
        append_episode(partial, episode)

    try:
        episodes = collect(plan, config, workers, tick, done=done, on_episode=keep)
    finally:
        if bar is not None:
            bar.close()
    elapsed = time.perf_counter() - start
    save_dataset(
        out,
        episodes,
        manifest_extra={
            "seed": plan.seed,
            "frequencies_hz": list(plan.frequencies_hz),
            "heights_m": list(plan.heights_m),
            "repeats": plan.repeats,
            "operator_pace": config.operator.pace,
            "collection_wall_time_s": round(elapsed, 3),
            "vfil_version": vfil.__version__,
            "python": platform.python_version(),
        },
    )
    shutil.rmtree(partial, ignore_errors=True)
    return episodes, elapsed


PARTIAL_DIR = ".partial"


def _plan_record(plan: CollectionPlan, config: CollectionConfig) -> dict[str, object]:
    """What must agree for kept demonstrations to join a resumed collection."""
    return {
        "frequencies_hz": list(plan.frequencies_hz),
        "heights_m": list(plan.heights_m),
        "repeats": plan.repeats,
        "seed": plan.seed,
        "operator_pace": config.operator.pace,
    }


def _refuse_over_kept_work(partial: Path) -> None:
    """A fresh collection must not delete the demonstrations an interrupted one kept."""
    if not (partial / "dataset.json").is_file():
        return
    try:
        kept = len(open_dataset(partial))
    except (OSError, ValueError):
        return  # unreadable leftovers hold nothing to keep
    if kept:
        raise ValueError(
            f"{partial.parent}: an interrupted collection kept {kept} finished "
            f"demonstration{'s' if kept != 1 else ''} in {partial}; pass --resume to keep them "
            f"and collect only the others, or remove {partial} to start over"
        )


def _partial_demonstrations(
    partial: Path, plan: CollectionPlan, config: CollectionConfig
) -> dict[int, Episode]:
    """The demonstrations of ``plan`` an interrupted collection kept, by plan index."""
    if not (partial / "dataset.json").is_file():
        return {}
    index = open_dataset(partial)
    if dict(index.extra).get("plan") != _plan_record(plan, config):
        raise ValueError(
            f"{partial}: an interrupted collection of another plan; remove {partial} to start "
            "over (its demonstrations are then lost)"
        )
    by_seed = {spec.seed: i for i, spec in enumerate(plan.specs())}
    done: dict[int, Episode] = {}
    for k, entry in enumerate(index):
        i = by_seed.get(entry.seed)
        if i is not None:
            done[i] = index.load(k)
    return done


def parse_list(text: str, name: str, scale: float = 1.0) -> tuple[float, ...]:
    """Parses a comma-separated list of numbers for the CLI (scaled, e.g. cm → m)."""
    try:
        values = tuple(float(v) * scale for v in text.split(",") if v.strip())
    except ValueError as exc:
        raise ValueError(f"--{name} {text!r}: expected comma-separated numbers") from exc
    if not values:
        raise ValueError(f"--{name} {text!r}: expected at least one number")
    return values


__all__: Sequence[str] = [
    "BOARD_HEIGHT_RANGE_M",
    "DEMO_FREQUENCY_RANGE_HZ",
    "PAPER_FREQUENCIES_HZ",
    "PAPER_HEIGHTS_M",
    "PAPER_REPEATS",
    "CollectionPlan",
    "check_range",
    "collect",
    "collect_to_directory",
    "parse_list",
]
