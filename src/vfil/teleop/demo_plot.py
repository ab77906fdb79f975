"""The bilateral demo's picture: synchronisation, observer accuracy and action–reaction."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from vfil.plotting import save_figure_atomically
from vfil.robot.crane_x7 import CONTROLLED_JOINTS
from vfil.teleop.scripted import DemoLog

_SHOWN = (0, 1, 2, 4)  # j1 j2 j4 j6: the joints the script moves and presses with


def plot_bilateral_demo(log: DemoLog, path: Path) -> Path:
    """Four panels: θ_l vs θ_f; τ̂ (RFOB) vs ground truth; τ_f + τ_l vs |τ_f|; tool heights."""
    t = log["t"]
    fig, axes = plt.subplots(4, 1, figsize=(11, 13), sharex=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]

    ax = axes[0]
    for c, j in zip(colors, _SHOWN, strict=False):
        ax.plot(
            t, log["theta_leader"][:, j], color=c, lw=1.6, label=f"{CONTROLLED_JOINTS[j]} leader"
        )
        ax.plot(
            t,
            log["theta_follower"][:, j],
            color=c,
            lw=1.0,
            ls="--",
            label=f"{CONTROLLED_JOINTS[j]} follower",
        )
    ax.set_ylabel("joint angle θ (rad)")
    ax.set_title("Position synchronisation: leader (solid) and follower (dashed) encoder angles")
    ax.legend(ncol=4, fontsize=8, loc="best")

    ax = axes[1]
    for c, j in zip(colors, (1, 2), strict=False):
        name = CONTROLLED_JOINTS[j]
        ax.plot(t, log["tau_follower"][:, j], color=c, lw=1.4, label=f"{name} follower RFOB τ̂")
        ax.plot(
            t,
            log["true_reaction_follower"][:, j],
            color="k",
            lw=0.8,
            ls=":",
            label=f"{name} follower true",
        )
        ax.plot(
            t, log["tau_leader"][:, j], color=c, lw=1.0, alpha=0.6, label=f"{name} leader RFOB τ̂"
        )
        ax.plot(
            t,
            log["true_reaction_leader"][:, j],
            color="0.4",
            lw=0.8,
            ls="-.",
            label=f"{name} leader true",
        )
    ax.set_ylabel("reaction torque (N·m)")
    ax.set_title("Reaction force observers against ground truth (true = −external torque)")
    ax.legend(ncol=4, fontsize=8, loc="best")

    ax = axes[2]
    for c, j in zip(colors, _SHOWN, strict=False):
        s = log["tau_follower"][:, j] + log["tau_leader"][:, j]
        ax.plot(t, s, color=c, lw=1.2, label=f"{CONTROLLED_JOINTS[j]} τ_f + τ_l")
        ax.plot(
            t,
            np.abs(log["tau_follower"][:, j]),
            color=c,
            lw=0.7,
            alpha=0.5,
            label=f"{CONTROLLED_JOINTS[j]} |τ_f|",
        )
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_ylabel("torque (N·m)")
    ax.set_title("Action–reaction: τ_f + τ_l stays near 0 while |τ_f| carries the press")
    ax.legend(ncol=4, fontsize=8, loc="best")

    ax = axes[3]
    board = float(log["board_height"])
    ax.plot(t, log["tip_leader"], lw=1.6, label="leader fingertip height")
    ax.plot(t, log["tip_follower"], lw=1.0, ls="--", label="follower fingertip height")
    ax.axhline(board, color="k", lw=0.8, ls=":", label=f"board surface ({board * 100:.0f} cm)")
    ax.set_ylabel("height (m)")
    ax.set_xlabel("time (s)")
    ax2 = ax.twinx()
    ax2.plot(
        t,
        log["press_force"],
        color="tab:red",
        lw=0.8,
        alpha=0.7,
        label="operator push on leader (N)",
    )
    ax2.plot(
        t,
        log["board_force"],
        color="tab:purple",
        lw=0.8,
        alpha=0.7,
        label="follower force on board (N, true)",
    )
    ax2.set_ylabel("force (N)")
    lines = ax.get_legend_handles_labels()
    lines2 = ax2.get_legend_handles_labels()
    ax.legend(lines[0] + lines2[0], lines[1] + lines2[1], fontsize=8, loc="center left")
    ax.set_title("The leader stops where the follower meets the board")

    fig.tight_layout()
    try:
        return save_figure_atomically(fig, path)
    finally:
        plt.close(fig)
