"""The run directory's format: what a training run writes, and how it is read back and resumed.

A run directory ``RUN`` holds

- ``run.json``: what the run is (method, :class:`~vfil.train.config.TrainConfig`, dataset path
  and manifest digest, split); written once at the start and checked on every resume;
- ``best/``: the checkpoint with the lowest monitored loss (validation loss, or training loss
  when no demonstration is held out), written with :func:`vfil.model.save_checkpoint`;
- ``last/``: the checkpoint after the latest epoch plus the Adam state
  (``optimizer-<sha256[:16]>.safetensors``, tensors only, no pickle) and the loss history;
- ``loss.csv`` (epoch, train_loss, val_loss, lr, wall_s) and ``loss.png``, rewritten atomically
  after every epoch;
- ``snapshots/epoch_NNN/`` (when ``snapshot_every`` > 0): ordinary checkpoints of every N-th epoch
  and of the last one, for closed-loop model selection (``vfil select``); each is written into a
  temporary directory and renamed into place, so a snapshot directory is always whole.

Every checkpoint carries the method and the normalization config (f0, F, fs) as typed fields, so
it says how to run it; its ``extra`` records the provenance: preset, seeds, dataset path +
manifest SHA-256, the split, the epoch and the losses.

A resume must match the run's method, config (``threads``, ``device`` and ``snapshot_every``
excepted: they change where and how fast, or what is kept, not what is computed) and dataset
manifest digest. The optimizer file is named by its content and referenced (with its SHA-256)
from the checkpoint manifest, whose atomic replacement is the single commit point of ``last/``.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load as safetensors_load
from safetensors.torch import save as safetensors_save

from vfil.atomic import replace_directory, write_bytes_atomically
from vfil.data import DatasetIndex
from vfil.model import (
    F2FL,
    ChannelScaler,
    Checkpoint,
    CheckpointError,
    load_checkpoint,
    save_checkpoint,
)
from vfil.timebase import check_method
from vfil.train.config import TrainConfig
from vfil.train.sequences import Split
from vfil.train.storage import ResumeMismatchError, TrainingError

__all__ = [
    "BEST_DIR",
    "CSV_COLUMNS",
    "LAST_DIR",
    "LOSS_CSV",
    "LOSS_PNG",
    "RUN_FILE",
    "RUN_FORMAT",
    "RUN_FORMAT_VERSION",
    "SNAPSHOTS_DIR",
    "RunInfo",
    "load_run_checkpoint",
    "read_run_info",
    "snapshot_dirs",
    "training_labels_hz",
]

RUN_FORMAT = "vfil.train.run"
RUN_FORMAT_VERSION = 1
RUN_FILE = "run.json"
BEST_DIR = "best"
LAST_DIR = "last"
SNAPSHOTS_DIR = "snapshots"
_RESUME_FREE = ("threads", "device", "snapshot_every")  # config fields a resume may change
LOSS_CSV = "loss.csv"
LOSS_PNG = "loss.png"
CSV_COLUMNS = ("epoch", "train_loss", "val_loss", "lr", "wall_s")
_OPT_PREFIX = "optimizer-"
_OPT_SUFFIX = ".safetensors"


@dataclass(frozen=True)
class RunInfo:
    """What a run directory's ``run.json`` says: method, config, dataset and split."""

    method: str
    """"vfil" or "cfil"."""
    config: TrainConfig
    """Hyper-parameters."""
    dataset_path: str
    """Absolute path of the dataset when the run started."""
    dataset_sha256: str
    """SHA-256 of the dataset manifest."""
    split: Split
    """Train and validation demonstrations (dataset indices)."""
    demos: tuple[dict[str, Any], ...] = ()
    """Per demonstration: index, label (Hz), height (m), seed, side."""
    created_utc: str = ""
    """ISO-8601 time the run started."""

    def to_dict(self) -> dict[str, Any]:
        """Returns the run.json document."""
        return {
            "format": RUN_FORMAT,
            "format_version": RUN_FORMAT_VERSION,
            "method": self.method,
            "config": self.config.to_dict(),
            "dataset": {"path": self.dataset_path, "manifest_sha256": self.dataset_sha256},
            "split": self.split.to_dict(),
            "demos": list(self.demos),
            "created_utc": self.created_utc,
        }

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any]) -> RunInfo:
        """Parses a run.json document."""
        if doc.get("format") != RUN_FORMAT or doc.get("format_version") != RUN_FORMAT_VERSION:
            raise TrainingError(
                f"not a vfil training run (format {doc.get('format')!r} version "
                f"{doc.get('format_version')!r}, expected {RUN_FORMAT!r} {RUN_FORMAT_VERSION})"
            )
        return cls(
            method=check_method(doc["method"]),
            config=TrainConfig.from_dict(doc["config"]),
            dataset_path=str(doc["dataset"]["path"]),
            dataset_sha256=str(doc["dataset"]["manifest_sha256"]),
            split=Split.from_dict(doc["split"]),
            demos=tuple(doc.get("demos", ())),
            created_utc=str(doc.get("created_utc", "")),
        )


def read_run_info(run_dir: str | Path) -> RunInfo:
    """Reads and parses ``RUN/run.json``; TrainingError if absent or malformed."""
    path = Path(run_dir) / RUN_FILE
    if not path.is_file():
        raise TrainingError(f"{run_dir} is not a training run: it has no {RUN_FILE}")
    try:
        return RunInfo.from_dict(json.loads(path.read_text(encoding="utf-8")))
    except (ValueError, KeyError, TypeError) as e:
        if isinstance(e, TrainingError):
            raise TrainingError(f"{path}: {e}") from e
        raise TrainingError(f"{path} is malformed: {e!r}") from e


def load_run_checkpoint(run_dir: str | Path, which: str = "best") -> tuple[RunInfo, Checkpoint]:
    """Loads ``RUN/best`` or ``RUN/last``, checking it against the run's model config."""
    if which not in (BEST_DIR, LAST_DIR):
        raise ValueError(f"checkpoint must be {BEST_DIR!r} or {LAST_DIR!r}, got {which!r}")
    info = read_run_info(run_dir)
    path = Path(run_dir) / which
    try:
        ckpt = load_checkpoint(path, expected_config=info.config.model)
    except CheckpointError as e:
        raise TrainingError(
            f"cannot load the {which!r} checkpoint of run {run_dir} "
            f"(method {info.method}, preset {info.config.preset}): {e}"
        ) from e
    if ckpt.method != info.method:
        raise TrainingError(
            f"checkpoint {path} was trained with method {ckpt.method!r}, "
            f"but {RUN_FILE} says {info.method!r}"
        )
    return info, ckpt


def _train_side_labels(demos: Sequence[Mapping[str, Any]]) -> list[float]:
    """The distinct labels (Hz) of the training side of a run's demonstrations, lowest first."""
    return sorted({float(d["f_label_hz"]) for d in demos if d.get("side") == "train"})


def training_labels_hz(checkpoint: Checkpoint) -> tuple[float, ...]:
    """The labels (Hz) of the demonstrations a checkpoint was trained on, lowest first.

    Recorded in the checkpoint (``extra["train_labels_hz"]``); a checkpoint written before that
    record is looked up in the ``run.json`` of the run it lies in (``RUN/best``,
    ``RUN/snapshots/epoch_N``), which must name the same dataset. CheckpointError otherwise.
    """
    labels = checkpoint.extra.get("train_labels_hz")
    where = checkpoint.path
    if labels is None and where is not None:
        digest = (checkpoint.extra.get("dataset") or {}).get("manifest_sha256")
        for run_dir in (where.parent, where.parent.parent):
            if (run_dir / RUN_FILE).is_file():
                info = read_run_info(run_dir)
                if digest is not None and info.dataset_sha256 == digest:
                    labels = _train_side_labels(info.demos)
                break
    if not labels:
        raise CheckpointError(
            f"checkpoint {where} does not record the labels it was trained on (nor does a "
            f"{RUN_FILE} of its run): the label input cannot be clamped to them; use "
            "--label-input commanded"
        )
    try:
        values = sorted({float(v) for v in labels})
    except (TypeError, ValueError):
        values = []
    if not values or not all(math.isfinite(v) and v > 0 for v in values):
        raise CheckpointError(f"checkpoint {where}: bad training labels {labels!r}")
    return tuple(values)


def _differences(old: Any, new: Any, prefix: str) -> list[str]:
    """Returns 'key: run X, now Y' for every differing leaf of two JSON-like values."""
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for key in sorted(set(old) | set(new)):
            out += _differences(old.get(key), new.get(key), f"{prefix}.{key}" if prefix else key)
        return out
    return [] if old == new else [f"{prefix}: run has {old!r}, now {new!r}"]


def _check_resume(run_dir: Path, new: RunInfo) -> RunInfo:
    """Returns the stored RunInfo after checking it agrees with the requested run.

    Method, every config field but ``threads``, ``device`` and ``snapshot_every``, and the
    dataset manifest's SHA-256 must match (the dataset may have moved); the split then follows.
    """
    old = read_run_info(run_dir)
    diffs: list[str] = []
    if old.method != new.method:
        diffs.append(f"method: run has {old.method!r}, now {new.method!r}")
    # threads and device change where and how fast, not what is computed (up to float
    # rounding), and snapshot_every only what is kept: allowed to differ
    free = tuple(f"config.{name}:" for name in _RESUME_FREE)
    diffs += [
        d
        for d in _differences(old.config.to_dict(), new.config.to_dict(), "config")
        if not d.startswith(free)
    ]
    if old.dataset_sha256 != new.dataset_sha256:
        diffs.append(
            f"dataset: run was trained on {old.dataset_path} (manifest sha256 "
            f"{old.dataset_sha256[:12]}…), now {new.dataset_path} ({new.dataset_sha256[:12]}…)"
        )
    elif old.split != new.split:
        diffs.append(f"split: run has {old.split.to_dict()}, now {new.split.to_dict()}")
    if diffs:
        raise ResumeMismatchError(
            f"cannot resume {run_dir}: it differs from the requested run in "
            + "; ".join(diffs)
            + ". Pass the same --method/--preset/options and dataset, or train into a new --out."
        )
    return old


def _describe_demos(index: DatasetIndex, split: Split) -> tuple[dict[str, Any], ...]:
    """Returns one JSON row per demonstration: index, label, height, seed and split side."""
    val = set(split.val)
    return tuple(
        {
            "index": i,
            "f_label_hz": e.f_label_hz,
            "board_height_m": e.board_height_m,
            "seed": e.seed,
            "side": "val" if i in val else "train",
        }
        for i, e in enumerate(index.entries)
    )


def _optimizer_blob(optimizer: torch.optim.Optimizer) -> bytes:
    """Returns the optimizer's per-parameter state as safetensors bytes (no pickle)."""
    tensors: dict[str, torch.Tensor] = {}
    for index, state in optimizer.state_dict()["state"].items():
        for name, value in state.items():
            tensor = value if isinstance(value, torch.Tensor) else torch.tensor(value)
            tensors[f"state.{index}.{name}"] = tensor.detach().cpu().contiguous().clone()
    return safetensors_save(tensors, metadata={"format": "vfil.train.optimizer"})


def _load_optimizer(optimizer: torch.optim.Optimizer, blob: bytes, where: Path) -> None:
    """Restores per-parameter state saved by :func:`_optimizer_blob` (param groups from config)."""
    try:
        tensors = safetensors_load(blob)
    except (SafetensorError, ValueError, RuntimeError) as e:
        raise TrainingError(f"optimizer state {where} is not safetensors: {e}") from e
    state: dict[int, dict[str, torch.Tensor]] = {}
    for key, value in tensors.items():
        _, index, name = key.split(".", 2)
        state.setdefault(int(index), {})[name] = value
    current = optimizer.state_dict()
    n_params = len(current["param_groups"][0]["params"])
    if sorted(state) != list(range(n_params)) and state:
        raise TrainingError(
            f"optimizer state {where} has entries for parameters {sorted(state)}, the model "
            f"has {n_params}"
        )
    try:
        optimizer.load_state_dict({"state": state, "param_groups": current["param_groups"]})
    except (ValueError, RuntimeError, KeyError) as e:
        raise TrainingError(f"optimizer state {where} does not fit the model: {e}") from e


def _csv_bytes(history: Sequence[Mapping[str, Any]]) -> bytes:
    """Returns the loss log as CSV text (empty val_loss when there is no validation split)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for row in history:
        writer.writerow(
            [
                row["epoch"],
                f"{row['train_loss']:.9g}",
                "" if row["val_loss"] is None else f"{row['val_loss']:.9g}",
                f"{row['lr']:.9g}",
                f"{row['wall_s']:.3f}",
            ]
        )
    return buf.getvalue().encode("utf-8")


def _plot_losses(
    history: Sequence[Mapping[str, Any]], path: Path, title: str, best_epoch: int
) -> None:
    """Writes the loss-curve PNG (log scale) atomically."""
    import matplotlib.pyplot as plt

    from vfil.plotting import save_figure_atomically

    epochs = [r["epoch"] for r in history]
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    try:
        ax.plot(epochs, [r["train_loss"] for r in history], label="train (with input noise)")
        val = [(r["epoch"], r["val_loss"]) for r in history if r["val_loss"] is not None]
        if val:
            ax.plot(*zip(*val, strict=True), label="validation")
        if best_epoch > 0:
            ax.axvline(best_epoch, color="grey", linestyle="--", linewidth=1, label="best")
        ax.set_yscale("log")
        ax.set_xlabel("epoch")
        ax.set_ylabel("masked MSE (scaled units²)")
        ax.set_title(title)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
        fig.tight_layout()
        save_figure_atomically(fig, path)
    finally:
        plt.close(fig)


def snapshot_dirs(run_dir: str | Path) -> list[Path]:
    """Returns RUN/snapshots/epoch_NNN directories holding a checkpoint, by epoch."""
    root = Path(run_dir) / SNAPSHOTS_DIR
    if not root.is_dir():
        return []
    found = [
        d
        for d in root.iterdir()
        if d.is_dir() and d.name.startswith("epoch_") and (d / "checkpoint.json").is_file()
    ]
    return sorted(found, key=lambda d: int(d.name.removeprefix("epoch_")))


def _save_snapshot(
    run_path: Path,
    epoch: int,
    model: F2FL,
    scaler: ChannelScaler,
    extra: Mapping[str, Any],
    trained: Mapping[str, Any],
) -> Path:
    """Writes RUN/snapshots/epoch_NNN whole: built in a temporary directory, then swapped in
    (a resume redoing this epoch writes the same weights again)."""
    final = run_path / SNAPSHOTS_DIR / f"epoch_{epoch:03d}"
    return replace_directory(
        final,
        lambda tmp: save_checkpoint(tmp, model, scaler, {**extra, "kind": "snapshot"}, **trained),
    )


def _restore_last(
    run_path: Path, config: TrainConfig, model: F2FL, optimizer: torch.optim.Optimizer
) -> tuple[ChannelScaler, list[dict[str, Any]], int, float, str]:
    """Loads RUN/last into model and optimizer; returns scaler, history, best epoch/loss, stop."""
    try:
        last = load_checkpoint(run_path / LAST_DIR, expected_config=config.model)
    except CheckpointError as e:
        raise TrainingError(f"cannot resume {run_path}: {e}") from e
    state = last.extra.get("trainer_state")
    if not isinstance(state, dict):
        raise TrainingError(f"cannot resume {run_path}: {LAST_DIR}/ has no trainer_state")
    model.load_state_dict(last.model.state_dict())
    opt = state["optimizer"]
    opt_path = run_path / LAST_DIR / opt["file"]
    try:
        blob = opt_path.read_bytes()
    except OSError as e:
        raise TrainingError(f"cannot resume {run_path}: {e}") from e
    if hashlib.sha256(blob).hexdigest() != opt["sha256"]:
        raise TrainingError(f"cannot resume {run_path}: {opt_path} fails its SHA-256")
    _load_optimizer(optimizer, blob, opt_path)
    best_loss = math.inf if state["best_loss"] is None else float(state["best_loss"])
    return (
        last.scaler,
        [dict(r) for r in state["history"]],
        int(state["best_epoch"]),
        best_loss,
        str(state["stop_reason"]),
    )


def _save_last(
    directory: Path,
    model: F2FL,
    scaler: ChannelScaler,
    optimizer: torch.optim.Optimizer,
    extra: Mapping[str, Any],
    trained: Mapping[str, Any],
    trainer_state: Mapping[str, Any],
) -> None:
    """Writes ``last/``: optimizer file first (new name), then the checkpoint as the commit."""
    blob = _optimizer_blob(optimizer)
    digest = hashlib.sha256(blob).hexdigest()
    name = f"{_OPT_PREFIX}{digest[:16]}{_OPT_SUFFIX}"
    state = dict(trainer_state)
    best = state["best_loss"]
    state["best_loss"] = None if not math.isfinite(best) else best
    state["optimizer"] = {"file": name, "sha256": digest, "bytes": len(blob), "type": "Adam"}

    def write(target: Path) -> None:
        write_bytes_atomically(target / name, blob)
        save_checkpoint(
            target, model, scaler, {**extra, "kind": "last", "trainer_state": state}, **trained
        )
        for stale in target.iterdir():
            if stale.name.startswith(_OPT_PREFIX) and stale.name != name:
                with contextlib.suppress(OSError):
                    stale.unlink()

    commit_checkpoint_dir(directory, write)


def commit_checkpoint_dir(directory: Path, write: Callable[[Path], None]) -> None:
    """Writes a checkpoint directory with ``write(dir)`` so that it only ever exists whole: the
    first save builds it aside and renames it in; later saves rewrite it in place, where the
    manifest's atomic replacement is the commit (the previous weights stay until then)."""
    if (directory / "checkpoint.json").is_file():
        write(directory)
    else:
        replace_directory(directory, write)
