"""Inspecting and plotting a demonstration set: the task's measures per episode, and pictures."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from vfil.data import Episode
from vfil.data.normalization import NormalizationConfig
from vfil.plotting import save_figure_atomically
from vfil.tasks.wiping import WIPING_AXIS, WipingTask

PHASE_COLORS = {
    "settle": "0.85",
    "approach": "#dbe9f6",
    "press": "#fde0c5",
    "grasp": "#e5d8f0",
    "wipe": "#dcefdc",
}


@dataclass(frozen=True)
class EpisodeSummary:
    """One row of ``vfil inspect``: the episode and its measures by the paper's criterion."""

    index: int
    f_label_hz: float
    board_height_cm: float
    seed: int
    samples: int
    duration_s: float
    success: bool | None
    """Kept contact by the paper's criterion; None without ground truth (recorded on arms)."""
    first_loss_time_s: float | None
    measured_frequency_hz: float
    frequency_error_percent: float
    found_contact_height_m: float | None
    wipe_start_s: float | None = None
    """When the wipe phase begins (s), None without one."""
    wipe_start_normalized_s: float | None = None
    """The same in VFIL's normalized time (s × f_label / f0): equal across labels only when
    the operator paces the phases before the wipe by the beat (docs/demonstrations.md)."""


def summarize(index: int, episode: Episode, task: WipingTask | None = None) -> EpisodeSummary:
    """The measures of one episode, by the task's criterion and frequency measure."""
    task = task or WipingTask()
    result = task.episode_contact(episode)
    frequency = task.episode_frequency(episode)
    label = episode.meta.f_label_hz
    found = episode.meta.extra.get("operator_found_contact_height_m")
    wipe = episode.meta.phases.get("wipe")
    wipe_start = None if wipe is None else wipe[0] / episode.sample_rate_hz
    f0 = NormalizationConfig().base_frequency_hz
    return EpisodeSummary(
        index=index,
        f_label_hz=label,
        board_height_cm=round(episode.meta.board_height_m * 100, 3),
        seed=episode.meta.seed,
        samples=episode.n_samples,
        duration_s=episode.duration_s,
        success=None if result is None else result.kept,
        first_loss_time_s=None if result is None else result.first_loss_time_s,
        measured_frequency_hz=frequency,
        frequency_error_percent=100 * (frequency - label) / label,
        found_contact_height_m=None if found is None or float(found) < 0 else float(found),
        wipe_start_s=wipe_start,
        wipe_start_normalized_s=None if wipe_start is None else wipe_start * label / f0,
    )


def _seconds(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


def _verdict(success: bool | None) -> str:
    return "-" if success is None else ("yes" if success else "NO")


def summaries_table(rows: list[EpisodeSummary]) -> str:
    """A plain-text table of episode summaries."""
    head = (
        f"{'#':>3} {'label Hz':>8} {'height cm':>9} {'samples':>8} {'success':>8} "
        f"{'measured Hz':>11} {'error %':>8} {'seed':>11} {'wipe at s':>9} {'norm. s':>7}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r.index:>3} {r.f_label_hz:>8.3g} {r.board_height_cm:>9.3g} {r.samples:>8d} "
            f"{_verdict(r.success):>8} {r.measured_frequency_hz:>11.4f} "
            f"{r.frequency_error_percent:>+8.2f} {r.seed:>11d} "
            f"{_seconds(r.wipe_start_s):>9} {_seconds(r.wipe_start_normalized_s):>7}"
        )
    judged = [r for r in rows if r.success is not None]
    ok = sum(bool(r.success) for r in judged)
    unjudged = len(rows) - len(judged)
    lines.append(
        f"{ok}/{len(judged)} succeed"
        + (f" ({unjudged} recorded on arms, without ground truth: -)" if unjudged else "")
        + "; worst frequency error "
        f"{max((abs(r.frequency_error_percent) for r in rows), default=0):.2f} %"
    )
    return "\n".join(lines)


def summary_dicts(rows: list[EpisodeSummary]) -> list[dict[str, object]]:
    """JSON-able summaries (NaN becomes None)."""
    out = []
    for r in rows:
        d = asdict(r)
        for k, v in d.items():
            if isinstance(v, float) and not math.isfinite(v):
                d[k] = None
        out.append(d)
    return out


def _shade_phases(ax: plt.Axes, episode: Episode) -> None:
    t = 1.0 / episode.sample_rate_hz
    for name, (start, stop) in episode.meta.phases.items():
        ax.axvspan(start * t, stop * t, color=PHASE_COLORS.get(name, "0.9"), lw=0, zorder=0)


def plot_episode(episode: Episode, path: Path) -> Path:
    """Joint angles, torques (leader vs −follower), hand path and operator target, by phase."""
    time = episode.time_s
    names = episode.joint_names
    fig, axes = plt.subplots(4, 1, figsize=(12, 13), sharex=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    shown = [names.index(j) for j in ("j1", "j2", "j4", "j6", "gripper") if j in names]

    ax = axes[0]
    _shade_phases(ax, episode)
    for c, j in zip(colors, shown, strict=False):
        ax.plot(time, episode.leader_theta[:, j], color=c, lw=1.4, label=f"{names[j]} leader")
        ax.plot(
            time,
            episode.follower_theta[:, j],
            color=c,
            lw=0.9,
            ls="--",
            label=f"{names[j]} follower",
        )
    ax.set_ylabel("θ (rad)")
    ax.set_title(
        f"Demonstration: {episode.meta.f_label_hz:g} Hz, "
        f"board {episode.meta.board_height_m * 100:g} cm, seed {episode.meta.seed} — "
        "leader (solid) and follower (dashed) angles"
    )
    ax.legend(ncol=5, fontsize=7, loc="upper right")

    ax = axes[1]
    _shade_phases(ax, episode)
    for c, j in zip(colors, shown[:3], strict=False):
        ax.plot(time, episode.leader_tau[:, j], color=c, lw=1.3, label=f"{names[j]} τ_l")
        ax.plot(
            time, -episode.follower_tau[:, j], color="k", lw=0.6, ls=":", label=f"{names[j]} −τ_f"
        )
    ax.set_ylabel("τ (N·m)")
    ax.set_title("Action–reaction: the leader's torque mirrors the follower's (τ_l ≈ −τ_f)")
    ax.legend(ncol=3, fontsize=7, loc="upper right")

    ax = axes[2]
    _shade_phases(ax, episode)
    gt = episode.ground_truth
    hand = WipingTask().episode_hand_position(episode)
    target = None if gt is None else gt.operator_target
    board = episode.meta.board_height_m
    source = "" if gt is not None else " (forward kinematics of the encoders)"
    ax.plot(time, hand[:, 2], lw=1.3, label=f"follower hand (palm) height{source}")
    ax.axhline(board, color="k", lw=0.8, ls="-.", label="board surface")
    if target is not None:
        ax.plot(time, target[:, 2], lw=1.0, ls="--", label="operator's target height")
    found = episode.meta.extra.get("operator_found_contact_height_m")
    if found is not None and float(found) > 0:
        ax.axhline(
            float(found),
            color="tab:red",
            lw=0.7,
            ls=":",
            label="height where the operator felt contact",
        )
    ax.set_ylabel("z (m)")
    if target is not None:
        ax.set_title(
            f"Pressing: the operator's target sinks below the board ({board * 100:g} cm) while "
            f"the hand rests on the eraser (contact felt at {found and float(found) * 100:.1f} cm)"
        )
    else:
        ax.set_title(f"Pressing: the hand's height against the board ({board * 100:g} cm)")
    ax.legend(fontsize=7, loc="upper right")

    ax = axes[3]
    _shade_phases(ax, episode)
    ax.plot(time, hand[:, WIPING_AXIS], lw=1.2, label=f"follower hand y (wiping axis){source}")
    if target is not None:
        ax.plot(time, target[:, WIPING_AXIS], lw=0.8, ls="--", label="operator's target y")
    if gt is not None:
        ax.fill_between(
            time,
            -0.08,
            -0.075,
            where=gt.contact,
            color="tab:green",
            step="mid",
            label="eraser–board contact",
        )
    ax.set_ylabel("y (m)")
    ax.set_xlabel(f"time (s) — shading: {', '.join(episode.meta.phases) or 'no phases'}")
    ax.set_title("Wiping: hand motion along the wiping axis, in time with the metronome")
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    try:
        return save_figure_atomically(fig, path)
    finally:
        plt.close(fig)


def plot_frequencies(rows: list[EpisodeSummary], path: Path) -> Path:
    """Measured wiping frequency of every demonstration against its label, with y = x."""
    fig, ax = plt.subplots(figsize=(6, 5))
    labels = np.array([r.f_label_hz for r in rows])
    measured = np.array([r.measured_frequency_hz for r in rows])
    heights = np.array([r.board_height_cm for r in rows])
    lo, hi = 0.0, max(1.0, float(np.nanmax(np.r_[labels, measured])) * 1.15)
    ax.plot([lo, hi], [lo, hi], "k--", lw=0.8, label="y = x")
    rng = np.random.default_rng(0)  # horizontal jitter only, to separate repeats
    for h, marker in zip(sorted(set(heights)), "os^D", strict=False):
        sel = heights == h
        jitter = rng.uniform(-0.01, 0.01, sel.sum())
        ax.scatter(
            labels[sel] + jitter,
            measured[sel],
            marker=marker,
            s=30,
            label=f"board {h:g} cm",
            alpha=0.8,
        )
    ax.set_xlim(lo, hi)
    ax.set_ylim(lo, hi)
    ax.set_xlabel("frequency label (Hz)")
    ax.set_ylabel("measured wiping frequency (Hz)")
    ax.set_title("Demonstrations: measured frequency against label")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    try:
        return save_figure_atomically(fig, path)
    finally:
        plt.close(fig)
