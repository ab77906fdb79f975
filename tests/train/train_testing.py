"""Helpers for the training tests: small synthetic demonstrations and datasets on disk."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from vfil.data import DEFAULT_JOINT_NAMES, Episode, EpisodeMeta, GroundTruth, save_dataset
from vfil.train import TrainConfig

FS = 500.0
PAPER_GRID = tuple((f, h) for h in (0.10, 0.15) for f in (0.4, 0.6, 0.8) for _ in range(3))
"""(label Hz, height m) of the paper's 18 demonstrations, in collection order."""


def wiping_episode(
    f_label_hz: float,
    board_height_m: float = 0.10,
    seed: int = 0,
    duration_s: float = 2.0,
    tau_offset_nm: float = 0.0,
) -> Episode:
    """Returns a smooth, learnable demonstration: sinusoids at f_label with analytic ω.

    θ_j = a_j sin(2π f t + φ_j) + b_j, ω = dθ/dt, τ_j = c_j cos(2π f t + φ_j) + d_j(height);
    the leader tracks the follower with a small lag and the opposite torque.
    """
    base = np.random.default_rng(1234)  # the "robot": shared by every demonstration
    amp = base.uniform(0.05, 0.3, 7)
    phase = base.uniform(0, 2 * np.pi, 7)
    bias = base.uniform(-1.0, 1.0, 7)
    gain = base.uniform(0.2, 1.0, 7)
    rng = np.random.default_rng(seed)  # the "operator": a little variation per demonstration
    amp = amp * rng.uniform(0.95, 1.05, 7)
    phase = phase + rng.uniform(0, 2 * np.pi)
    n = round(duration_s * FS)
    t = np.arange(n) / FS
    w = 2 * np.pi * f_label_hz
    press = 5.0 * (0.2 - board_height_m) + tau_offset_nm
    arg = w * t[:, None] + phase
    theta = amp * np.sin(arg) + bias
    omega = amp * w * np.cos(arg)
    tau = gain * np.cos(arg) + press
    lag = 0.01
    arg_l = w * (t[:, None] + lag) + phase
    return Episode(
        sample_rate_hz=FS,
        joint_names=DEFAULT_JOINT_NAMES,
        follower_theta=theta,
        follower_omega=omega,
        follower_tau=tau,
        leader_theta=amp * np.sin(arg_l) + bias,
        leader_omega=amp * w * np.cos(arg_l),
        leader_tau=-(gain * np.cos(arg_l) + press),
        ground_truth=GroundTruth(contact=np.ones(n, dtype=bool), hand_position=np.zeros((n, 3))),
        meta=EpisodeMeta(
            f_label_hz=f_label_hz,
            board_height_m=board_height_m,
            seed=seed,
            phases={"wipe": (0, n)},
        ),
    )


def write_dataset(
    root: Path,
    grid: Sequence[tuple[float, float]] = PAPER_GRID,
    duration_s: float = 2.0,
    seed: int = 0,
) -> Path:
    """Writes one wiping_episode per (label, height) of grid to root and returns root."""
    episodes = [
        wiping_episode(f, h, seed=seed + i, duration_s=duration_s) for i, (f, h) in enumerate(grid)
    ]
    save_dataset(root, episodes, compression=None)
    return root


SMALL_GRID = ((0.4, 0.10), (0.6, 0.15), (0.8, 0.10), (0.4, 0.15), (0.6, 0.10), (0.8, 0.15))
"""Six demonstrations, one per (label, height): train on 3 ... 5 of them."""


def smoke_config(**overrides: object) -> TrainConfig:
    """Returns the smoke preset with overrides."""
    return TrainConfig.from_preset("smoke", **overrides)
