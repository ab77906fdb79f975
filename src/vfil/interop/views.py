"""What an export holds: one demonstration as recorded, or its 25 Hz training pieces.

Every exported episode is a pair of (n, 21) arrays in the F2FL's channel order,

    observation.state = [follower θ (7) | follower ω (7) | follower τ (7)]   rad, rad/s, N·m
    action            = [leader θ (7)   | leader ω (7)   | leader τ (7)]     rad, rad/s, N·m

row for row: the action of frame k is the leader state the follower's 4-channel law tracks at
frame k (the F2FL target is the *next* frame's leader, which a LeRobot user gets with
``delta_timestamps={"action": [1 / fps]}``). Three views:

``recorded``
    The demonstration at the control rate (500 Hz), with the simulator's ground truth and all
    metadata: lossless, what :func:`vfil.interop.import_lerobot` reads back.
``vfil``
    Time-wise normalization (Algorithm 1, :func:`vfil.data.normalization.normalize_vfil`): each
    demonstration becomes fs/F = 20 offset pieces, each stepping at exactly F = 25 Hz of
    *normalized* time (one fps for the whole dataset, whatever the label; ω in rad per second
    of normalized time, i.e. real ω × f0/f_label). Piece k of a demonstration at f_label steps
    at f_label·F/f0 Hz of real time.
``cfil``
    The CFIL counterpart: the same 20 pieces of the recording without resampling, at F = 25 Hz
    of real time.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vfil.data import Episode
from vfil.data.normalization import NormalizationConfig, normalize_cfil, normalize_vfil

__all__ = ["VIEWS", "ExportEpisode", "action_names", "export_episodes", "state_names"]

VIEWS: tuple[str, ...] = ("recorded", "vfil", "cfil")
"""The views an export can take (see the module docstring)."""

_GROUPS = (("theta", "rad"), ("omega", "rad/s"), ("tau", "N m"))


def state_names(joint_names: Iterable[str]) -> list[str]:
    """The 21 ``observation.state`` names: ``follower_theta.j1`` … ``follower_tau.gripper``."""
    joints = list(joint_names)
    return [f"follower_{g}.{j}" for g, _ in _GROUPS for j in joints]


def action_names(joint_names: Iterable[str]) -> list[str]:
    """Names of the 21 ``action`` entries: ``leader_theta.j1`` … ``leader_tau.gripper``."""
    joints = list(joint_names)
    return [f"leader_{g}.{j}" for g, _ in _GROUPS for j in joints]


@dataclass(frozen=True, eq=False)
class ExportEpisode:
    """One exported episode: state and action (n, 21) float64 at ``fps_hz``, and its labels."""

    state: np.ndarray
    """(n, 21) follower θ, ω, τ (rad, rad/s, N·m; ω in normalized time for the vfil view)."""
    action: np.ndarray
    """(n, 21) leader θ, ω, τ, the same rows."""
    f_label_hz: float
    """Wiping-frequency label of the source demonstration, Hz."""
    board_height_m: float
    """Board height of the source demonstration, m."""
    seed: int
    """Seed of the source demonstration."""
    source_episode: int
    """Index of the source demonstration in the dataset manifest."""
    offset: int
    """Downsampling offset 0..19 of a 25 Hz piece; 0 for the recorded view."""
    frames: Mapping[str, np.ndarray] = field(default_factory=dict)
    """Further per-frame columns (ground truth of the recorded view), each (n,) or (n, k)."""
    columns: Mapping[str, Any] = field(default_factory=dict)
    """Further per-episode values (JSON text or scalars), e.g. phases and free metadata."""

    @property
    def length(self) -> int:
        """Number of frames."""
        return int(self.state.shape[0])


def _check_joints(episode: Episode, index: int) -> None:
    if episode.n_joints != 7:
        raise ValueError(
            f"episode {index}: the export needs 7 joints per arm, it has {episode.n_joints}"
        )


def export_episodes(
    episodes: Iterable[Episode], view: str, config: NormalizationConfig | None = None
) -> list[ExportEpisode]:
    """The episodes of one view (``recorded``, ``vfil`` or ``cfil``) of a list of demonstrations."""
    if view not in VIEWS:
        raise ValueError(f"view {view!r}: expected one of {', '.join(VIEWS)}")
    cfg = config or NormalizationConfig()
    out: list[ExportEpisode] = []
    episodes = list(episodes)
    if view == "recorded" and len({ep.has_ground_truth for ep in episodes}) > 1:
        raise ValueError(
            "the episodes mix simulated ones (with ground truth) and ones recorded on real arms "
            "(without): their recorded view has different columns; export them apart"
        )
    for i, ep in enumerate(episodes):
        _check_joints(ep, i)
        follower = np.concatenate(ep.arm("follower"), axis=1)
        leader = np.concatenate(ep.arm("leader"), axis=1)
        meta = ep.meta
        if view == "recorded":
            gt = ep.ground_truth
            frames = {}
            if gt is not None:  # recorded on real arms: no ground-truth columns
                frames["ground_truth.contact"] = gt.contact
                frames["ground_truth.hand_position"] = gt.hand_position
                for name in gt.present_optional():
                    frames[f"ground_truth.{name}"] = getattr(gt, name)
            out.append(
                ExportEpisode(
                    state=follower,
                    action=leader,
                    f_label_hz=meta.f_label_hz,
                    board_height_m=meta.board_height_m,
                    seed=meta.seed,
                    source_episode=i,
                    offset=0,
                    frames=frames,
                    columns={
                        "vfil/phases": json.dumps({k: list(v) for k, v in meta.phases.items()}),
                        "vfil/extra": json.dumps(dict(meta.extra), allow_nan=False),
                        "vfil/sample_rate_hz": ep.sample_rate_hz,
                    },
                )
            )
            continue
        if abs(ep.sample_rate_hz - cfg.sample_rate_hz) > 1e-9 * cfg.sample_rate_hz:
            raise ValueError(
                f"episode {i} is sampled at {ep.sample_rate_hz} Hz, the normalization expects "
                f"{cfg.sample_rate_hz} Hz"
            )
        stacked = np.concatenate([follower, leader], axis=1)
        velocity = np.zeros(42, dtype=bool)
        velocity[7:14] = velocity[28:35] = True
        if view == "vfil":
            pieces = normalize_vfil(stacked, velocity, meta.f_label_hz, cfg)
        else:
            pieces = normalize_cfil(stacked, velocity, cfg)
        for offset, piece in enumerate(pieces):
            out.append(
                ExportEpisode(
                    state=np.ascontiguousarray(piece[:, :21]),
                    action=np.ascontiguousarray(piece[:, 21:]),
                    f_label_hz=meta.f_label_hz,
                    board_height_m=meta.board_height_m,
                    seed=meta.seed,
                    source_episode=i,
                    offset=offset,
                )
            )
    return out
