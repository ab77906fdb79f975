"""A dense frequency sweep: achieved against commanded wiping frequency, far beyond Table I.

Table I samples four labels; a user wants to know the whole range over which a method follows
the command. The sweep runs the protocol's trials over a dense grid of commanded frequencies at
one board height and draws the achieved frequency of every successful trial against the
command, shading the commanded range where a method's mean stays within ``band`` of it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import matplotlib.pyplot as plt
import numpy as np

from vfil.eval.report import METHOD_TITLES
from vfil.eval.trial import TrialResult
from vfil.plotting import save_figure_atomically

SWEEP_BAND = 0.05
"""Relative band (±) of the achieved mean around the command that counts as following it."""


def sweep_labels(start_hz: float, stop_hz: float, step_hz: float) -> tuple[float, ...]:
    """The commanded frequencies start, start + step, ..., stop (Hz), rounded to 1e-6 Hz."""
    if not (0 < start_hz <= stop_hz and step_hz > 0):
        raise ValueError(
            f"sweep {start_hz:g}..{stop_hz:g} Hz step {step_hz:g}: need 0 < start <= stop and "
            "step > 0"
        )
    n = int(np.floor((stop_hz - start_hz) / step_hz + 1e-9)) + 1
    if n > 200:
        raise ValueError(f"sweep of {n} frequencies: at most 200 (choose a larger step)")
    return tuple(round(start_hz + i * step_hz, 6) for i in range(n))


@dataclass(frozen=True)
class SweepPoint:
    """One commanded frequency of one method: counts and the achieved frequencies (Hz)."""

    method: str
    f_label_hz: float
    trials: int
    successes: int
    on_tempo: int
    achieved_hz: tuple[float, ...]

    @property
    def mean_error(self) -> float | None:
        """Relative error of the mean achieved frequency of the successes, or None."""
        if not self.achieved_hz:
            return None
        return float(np.mean(self.achieved_hz)) / self.f_label_hz - 1.0

    @property
    def within_band(self) -> bool:
        """Successes whose mean and every trial lie within ±SWEEP_BAND of the command."""
        if not self.achieved_hz:
            return False
        errors = np.asarray(self.achieved_hz) / self.f_label_hz - 1.0
        return bool(np.all(np.abs(errors) <= SWEEP_BAND + 1e-12))


def sweep_points(results: Sequence[TrialResult]) -> list[SweepPoint]:
    """Per method and commanded frequency: the trials' counts and achieved frequencies."""
    points = []
    for method in dict.fromkeys(r.method for r in results):
        rows = [r for r in results if r.method == method]
        for f in sorted({r.f_label for r in rows}):
            cell = [r for r in rows if r.f_label == f]
            ok = [r for r in cell if r.success and r.achieved_frequency_hz]
            points.append(
                SweepPoint(
                    method=method,
                    f_label_hz=f,
                    trials=len(cell),
                    successes=len(ok),
                    on_tempo=sum(r.on_tempo for r in cell),
                    achieved_hz=tuple(float(r.achieved_frequency_hz) for r in ok),
                )
            )
    return points


def following_ranges(points: Sequence[SweepPoint], method: str) -> list[tuple[float, float]]:
    """Contiguous runs of commanded frequencies (Hz) where ``method`` is within the band."""
    grid = sorted((p for p in points if p.method == method), key=lambda p: p.f_label_hz)
    ranges: list[tuple[float, float]] = []
    start = None
    previous = None
    for p in grid:
        if p.within_band:
            start = p.f_label_hz if start is None else start
            previous = p.f_label_hz
        elif start is not None:
            ranges.append((start, previous))
            start = None
    if start is not None:
        ranges.append((start, previous))
    return ranges


def sweep_table(points: Sequence[SweepPoint]) -> str:
    """Markdown: per commanded frequency, each method's successes and mean error."""
    methods = list(dict.fromkeys(p.method for p in points))
    labels = sorted({p.f_label_hz for p in points})
    by = {(p.method, p.f_label_hz): p for p in points}
    head = "| commanded (Hz) | " + " | ".join(
        f"{m} successes | {m} on tempo | {m} mean error" for m in methods
    )
    lines = [head + " |", "|---|" + "---|---|---|" * len(methods)]
    for f in labels:
        cells = []
        for m in methods:
            p = by.get((m, f))
            if p is None:
                cells += ["–", "–", "–"]
                continue
            err = p.mean_error
            cells += [
                f"{p.successes}/{p.trials}",
                f"{p.on_tempo}/{p.trials}",
                "–" if err is None else f"{100 * err:+.1f} %",
            ]
        lines.append(f"| {f:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def sweep_plot(points: Sequence[SweepPoint], path, height_cm: float, trained_hz=()) -> object:
    """Achieved against commanded frequency for each method, the ±band range shaded."""
    methods = list(dict.fromkeys(p.method for p in points))
    labels = sorted({p.f_label_hz for p in points})
    top = max(labels) * 1.1
    fig, axes = plt.subplots(1, len(methods), figsize=(5.4 * len(methods), 4.6), squeeze=False)
    for ax, method in zip(axes[0], methods, strict=True):
        mine = [p for p in points if p.method == method]
        ax.plot([0, top], [0, top], "k--", lw=0.9, label="y = x")
        grid = np.linspace(0, top, 50)
        ax.fill_between(
            grid,
            grid * (1 - SWEEP_BAND),
            grid * (1 + SWEEP_BAND),
            color="0.9",
            lw=0,
            label=f"±{100 * SWEEP_BAND:g} %",
        )
        for lo, hi in following_ranges(points, method):
            ax.axvspan(lo - 0.02, hi + 0.02, color="tab:green", alpha=0.12, lw=0)
        xs = [p.f_label_hz for p in mine for _ in p.achieved_hz]
        ys = [a for p in mine for a in p.achieved_hz]
        ax.scatter(xs, ys, s=14, alpha=0.7, label="successful trial")
        means = [(p.f_label_hz, np.mean(p.achieved_hz)) for p in mine if p.achieved_hz]
        if means:
            ax.plot(*zip(*means, strict=True), color="tab:red", lw=1.2, label="mean")
        failed = [p.f_label_hz for p in mine if not p.achieved_hz]
        if failed:
            ax.scatter(
                failed, np.zeros(len(failed)), marker="x", color="0.5", s=18, label="no success"
            )
        for f in trained_hz:
            ax.axvline(f, color="tab:blue", lw=0.6, ls=":")
        spans = ", ".join(f"{lo:g}–{hi:g}" for lo, hi in following_ranges(points, method))
        ax.set_title(
            f"{METHOD_TITLES.get(method, method)}\n{height_cm:g} cm board; within "
            f"±{100 * SWEEP_BAND:g} % (green): {f'{spans} Hz' if spans else 'nowhere'}",
            fontsize=8,
        )
        ax.set_xlim(0, top)
        ax.set_ylim(0, top)
        ax.set_xlabel("commanded frequency (Hz)")
        ax.set_ylabel("achieved wiping frequency (Hz)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    try:
        return save_figure_atomically(fig, path)
    finally:
        plt.close(fig)
