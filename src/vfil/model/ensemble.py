"""An ensemble of trained F2FL checkpoints run as one policy: the mean of its members' outputs.

Training seeds of one recipe spread widely in closed loop (docs/training.md). An ensemble's
members read the same raw inputs each model step, each keeps its own LSTM state (h, c), and
the step's output is the mean of their raw (unscaled) outputs, so members may have been
trained with different scalers or sizes. Members must agree on what the runtime needs to run
them: the method, the time-wise normalization and the training labels.

On disk an ensemble is a directory holding ``ensemble.json``: the member checkpoint
directories (as paths relative to the ensemble directory) and the SHA-256 of each member's
``checkpoint.json``. A member retrained or replaced afterwards is refused when the ensemble
loads, not silently mixed in.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np

from vfil.atomic import write_json_atomically
from vfil.model.checkpoint import Checkpoint, CheckpointError, load_checkpoint
from vfil.model.step import StepPolicy

__all__ = [
    "ENSEMBLE_FILE",
    "EnsemblePolicy",
    "is_ensemble",
    "load_ensemble",
    "load_policy",
    "write_ensemble",
]

ENSEMBLE_FILE = "ensemble.json"
ENSEMBLE_FORMAT = 1
MAX_MEMBERS = 32


class EnsemblePolicy:
    """Steps every member on the same raw input and returns the mean raw output.

    Same interface as :class:`StepPolicy` (``reset``, ``prepare``, ``step``). A member that
    refuses a step (a non-finite input or output) leaves every member's state as it was
    before the call, as a single policy does.
    """

    def __init__(self, members: Sequence[StepPolicy]) -> None:
        if not members:
            raise ValueError("EnsemblePolicy: at least one member")
        sizes = {(m.config.input_size, m.config.output_size) for m in members}
        if len(sizes) != 1:
            raise ValueError(f"EnsemblePolicy: members differ in (inputs, outputs): {sizes}")
        self.members = tuple(members)
        self.config = members[0].config
        self._y = np.empty(self.config.output_size, dtype=np.float64)
        self._count = np.float64(len(members))

    def reset(self) -> None:
        """Zeros every member's (h, c), as at the start of an episode."""
        for member in self.members:
            member.reset()

    def prepare(self) -> None:
        """Each member's recurrent half of its next step (optional; see StepPolicy.prepare)."""
        for member in self.members:
            member.prepare()

    def step(self, x: np.ndarray, *, prepare_next: bool = False) -> np.ndarray:
        """The mean raw output (output_size,) float64 of the members for raw input x: a new
        array, as :meth:`StepPolicy.step` returns (the leader keeps the last one)."""
        states = [m.get_state() for m in self.members]
        done = 0
        try:
            for member in self.members:
                y = member.step(x)
                if done == 0:
                    np.copyto(self._y, y)
                else:
                    np.add(self._y, y, out=self._y)
                done += 1
        except ValueError:
            for member, (h, c) in zip(self.members[:done], states, strict=False):
                member.set_state(h, c)
            raise
        np.divide(self._y, self._count, out=self._y)
        if prepare_next:
            self.prepare()
        return self._y.copy()


def is_ensemble(path: str | Path) -> bool:
    """Whether ``path`` is an ensemble directory (holds ensemble.json)."""
    return (Path(path) / ENSEMBLE_FILE).is_file()


def _digest(checkpoint_dir: Path) -> str:
    return hashlib.sha256((checkpoint_dir / "checkpoint.json").read_bytes()).hexdigest()


def _agreement(checkpoint: Checkpoint) -> dict[str, object]:
    """What the runtime takes from a checkpoint besides its weights: members must agree."""
    return {
        "method": checkpoint.method,
        "normalization": asdict(checkpoint.normalization),
        "training labels": checkpoint.extra.get("train_labels_hz"),
    }


def _check_members(paths: Sequence[Path], source: str) -> list[Checkpoint]:
    """Loads every member and refuses members that disagree on what the runtime needs."""
    checkpoints = [load_checkpoint(p) for p in paths]
    agreements = [_agreement(c) for c in checkpoints]
    # A checkpoint written before it recorded its training labels (None) is not compared on
    # them: what it was trained on is in its run.json, which a checkpoint alone cannot reach.
    first = {k: next((a[k] for a in agreements if a[k] is not None), None) for k in agreements[0]}
    for path, found in zip(paths[1:], agreements[1:], strict=True):
        differ = sorted(k for k in first if found[k] is not None and found[k] != first[k])
        if differ:
            raise CheckpointError(
                f"{source}: member {path} differs from {paths[0]} in {', '.join(differ)}; "
                "an ensemble's members must share the method, the normalization and the "
                "training labels"
            )
    return checkpoints


def write_ensemble(out: str | Path, members: Sequence[str | Path]) -> Path:
    """Writes ``out/ensemble.json`` naming the member checkpoint directories; returns it.

    Every member is loaded and checked first (nothing is written if one fails). Members are
    recorded relative to ``out``, so the tree can be moved as a whole.
    """
    out = Path(out)
    paths = [Path(m).resolve() for m in members]
    if not 1 <= len(paths) <= MAX_MEMBERS:
        raise ValueError(f"an ensemble needs 1–{MAX_MEMBERS} members, got {len(paths)}")
    if len(set(paths)) != len(paths):
        raise ValueError("an ensemble's members must be distinct checkpoints")
    if out.resolve() in paths:
        raise ValueError(f"{out}: the ensemble cannot be one of its members")
    checkpoints = _check_members(paths, str(out))
    out.mkdir(parents=True, exist_ok=True)
    base = out.resolve()
    record = {
        "format": ENSEMBLE_FORMAT,
        "method": checkpoints[0].method,
        "members": [
            {"path": os.path.relpath(p, base), "checkpoint_sha256": _digest(p)} for p in paths
        ],
    }
    return write_json_atomically(out / ENSEMBLE_FILE, record)


def _member_paths(path: Path) -> list[Path]:
    """The member directories recorded in ``path/ensemble.json``, their digests checked."""
    manifest = path / ENSEMBLE_FILE
    try:
        record = json.loads(manifest.read_text())
        if record.get("format") != ENSEMBLE_FORMAT:
            raise ValueError(f"format {record.get('format')!r}, expected {ENSEMBLE_FORMAT}")
        members = [(m["path"], m["checkpoint_sha256"]) for m in record["members"]]
        if not 1 <= len(members) <= MAX_MEMBERS:
            raise ValueError(f"{len(members)} members (1–{MAX_MEMBERS} expected)")
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise CheckpointError(f"{manifest}: not an ensemble file ({exc})") from None
    paths = []
    for relative, digest in members:
        member = (path / relative).resolve()
        if not (member / "checkpoint.json").is_file():
            raise CheckpointError(f"{manifest}: member {member} has no checkpoint.json")
        if _digest(member) != digest:
            raise CheckpointError(
                f"{manifest}: member {member} changed since the ensemble was written "
                "(its checkpoint.json has another SHA-256); write the ensemble again"
            )
        paths.append(member)
    return paths


def load_ensemble(path: str | Path) -> tuple[EnsemblePolicy, Checkpoint]:
    """The ensemble at ``path`` as one policy, and its first member's checkpoint (the method
    and normalization every member shares, and training labels no member contradicts)."""
    path = Path(path)
    checkpoints = _check_members(_member_paths(path), str(path))
    policy = EnsemblePolicy([StepPolicy(c.model, c.scaler) for c in checkpoints])
    return policy, checkpoints[0]


def load_policy(path: str | Path) -> tuple[StepPolicy | EnsemblePolicy, Checkpoint]:
    """A checkpoint directory's step policy, or an ensemble directory's, with the checkpoint
    whose method and normalization the runtime uses."""
    if is_ensemble(path):
        return load_ensemble(path)
    checkpoint = load_checkpoint(path)
    return StepPolicy(checkpoint.model, checkpoint.scaler), checkpoint
