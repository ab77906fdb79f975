"""The training loop of F2FL on VFIL or CFIL sequences, cut into its named steps.

:func:`train` runs: check the arguments, plan the run (open the dataset, split it by
demonstration, refuse a clash with an existing run or check a resume against it), build the
fresh or resumed state (weights, Adam, history), prepare the data (sequences, scaler, the
feedback map), then one epoch at a time train, validate, and save the epoch into the run
directory (:mod:`vfil.train.run_dir`), until early stopping, the epoch limit or the session
limit. The configuration is :mod:`vfil.train.config`.

Determinism and resume: weights are initialised from ``torch.manual_seed(seed)``; epoch e's
shuffling, input noise and dropout draw from generators seeded by ``(seed, e)``, and the
learning rate is a function of e alone. So the state at an epoch boundary is exactly (weights,
Adam state, early-stopping counters, history), all of which ``last/`` holds: resuming continues
the epoch count and gives bit-identical weights to an uninterrupted run (single thread; with
several threads, torch's CPU kernels are deterministic in practice but not promised).

Device: ``device`` "cpu" (the default), "cuda" (refused with one line when no GPU is present) or
"auto" (CUDA when present). Batches are built and noise is drawn on the CPU, then moved; every
checkpoint and the optimizer state are saved from CPU tensors, so a run trained on a GPU loads,
resumes and evaluates on a CPU. CUDA kernels are not bit-identical to the CPU's.
"""

from __future__ import annotations

import contextlib
import math
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from vfil.atomic import remove_temporaries, write_bytes_atomically
from vfil.channels import INPUT_FOLLOWER, INPUT_LABEL, TAU
from vfil.data import DatasetError, DatasetIndex
from vfil.model import F2FL, ChannelScaler, save_checkpoint
from vfil.timebase import check_method
from vfil.train.config import TrainConfig, epoch_seed, learning_rate_at, resolve_device
from vfil.train.feedback import FollowerFeedback, feedback_generator
from vfil.train.run_dir import (
    BEST_DIR,
    LAST_DIR,
    LOSS_CSV,
    LOSS_PNG,
    RUN_FILE,
    RunInfo,
    _check_resume,
    _csv_bytes,
    _describe_demos,
    _plot_losses,
    _restore_last,
    _save_last,
    _save_snapshot,
    _train_side_labels,
    commit_checkpoint_dir,
)
from vfil.train.sequences import (
    ScaledSequence,
    Split,
    collate,
    fit_scaler,
    make_batches,
    masked_mse,
    scale_sequences,
    sequences_for_demos,
    split_demonstrations,
)
from vfil.train.storage import TrainingError, dataset_digest, json_bytes, open_training_dataset

__all__ = ["TrainResult", "train"]

_VAL_BATCH = 64  # validation batch size: no gradients, so bigger batches cost little memory
_FOLLOWER_INPUTS = INPUT_FOLLOWER  # noise goes on follower θ ω τ, never the label
_FOLLOWER_TORQUES = TAU
_CPU = torch.device("cpu")


@dataclass(frozen=True)
class TrainResult:
    """Summary of a finished (or stopped) training session."""

    run_dir: Path
    """The run directory."""
    method: str
    """"vfil" or "cfil"."""
    epochs_completed: int
    """Epochs done in all, including those of earlier sessions."""
    start_epoch: int
    """Epochs already done when this session started (0 unless resumed)."""
    best_epoch: int
    """Epoch (1-based) of the best checkpoint."""
    best_loss: float
    """Monitored loss of the best checkpoint (scaled MSE)."""
    monitor: str
    """"val_loss", or "train_loss" when no demonstration is held out."""
    stop_reason: str
    """"early_stopping", "max_epochs", "session_limit" or "already_complete" (nothing to do)."""
    wall_s: float
    """Wall time of this session, s (setup included)."""
    setup_s: float
    """Part of wall_s spent loading data and building sequences, s."""
    history: tuple[dict[str, Any], ...]
    """Per-epoch rows: epoch, train_loss, val_loss, lr, wall_s (cumulative over sessions)."""
    split: Split
    """Train and validation demonstrations."""

    @property
    def best_checkpoint(self) -> Path:
        """Directory of the best checkpoint."""
        return self.run_dir / BEST_DIR

    @property
    def last_checkpoint(self) -> Path:
        """Directory of the latest checkpoint."""
        return self.run_dir / LAST_DIR


@contextlib.contextmanager
def _torch_threads(n: int) -> Iterator[None]:
    """Sets torch's intra-op threads for the duration and restores them."""
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _mean_loss(
    model: F2FL, sequences: Sequence[ScaledSequence], device: torch.device = _CPU
) -> float | None:
    """Returns the masked MSE over all steps of ``sequences`` (eval mode, no noise), or None."""
    if not sequences:
        return None
    model.eval()
    total, count = 0.0, 0
    lengths = [s.length for s in sequences]
    with torch.no_grad():
        for idx in make_batches(lengths, _VAL_BATCH, None):
            batch = collate([sequences[i] for i in idx])
            pred, _ = model(batch.inputs.to(device))
            steps = batch.num_steps
            loss = masked_mse(pred, batch.targets.to(device), batch.mask.to(device))
            total += float(loss) * steps
            count += steps
    return total / count


def _train_epoch(
    model: F2FL,
    optimizer: torch.optim.Optimizer,
    sequences: Sequence[ScaledSequence],
    config: TrainConfig,
    epoch: int,
    device: torch.device = _CPU,
    feedback: FollowerFeedback | None = None,
) -> float:
    """Runs one epoch of Adam over shuffled batches; returns the step-weighted mean loss.

    With ``config.feedback_passes`` > 0 the follower inputs are first fed back from the model's
    own predictions (``feedback``, the run's scaler map), then noised as always. Noise is drawn
    on the CPU (the same streams on every device), then the batch is moved."""
    seed = epoch_seed(config.seed, epoch)
    use_feedback = feedback is not None and config.feedback_passes > 0
    feedback_gen = feedback_generator(config.seed, epoch) if use_feedback else None
    rng = np.random.default_rng(seed)
    noise_gen = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)  # dropout draws from the global generator
    lr = learning_rate_at(config, epoch)
    for group in optimizer.param_groups:
        group["lr"] = lr
    model.train()
    lengths = [s.length for s in sequences]
    total, count = 0.0, 0
    for idx in make_batches(
        lengths, config.batch_size, rng, bucket_by_length=config.bucket_by_length
    ):
        batch = collate([sequences[i] for i in idx])
        x = batch.inputs
        if use_feedback:
            assert feedback is not None and feedback_gen is not None
            x = feedback.apply(
                model, x.to(device), config.feedback_passes, config.feedback_prob, feedback_gen
            ).cpu()
        if config.input_noise_std > 0.0:
            noise = torch.randn((*x.shape[:-1], INPUT_LABEL), generator=noise_gen)
            x = x.clone()
            x[..., _FOLLOWER_INPUTS] += config.input_noise_std * noise
        if config.torque_noise_std > 0.0:
            noise = torch.randn((*x.shape[:-1], 7), generator=noise_gen)
            x = x.clone()
            x[..., _FOLLOWER_TORQUES] += config.torque_noise_std * noise
        if config.label_noise_std > 0.0:
            shift = torch.randn((x.shape[0], 1), generator=noise_gen)
            x = x.clone()
            x[..., INPUT_LABEL] += config.label_noise_std * shift
        pred, _ = model(x.to(device))
        loss = masked_mse(pred, batch.targets.to(device), batch.mask.to(device))
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if config.grad_clip_norm > 0.0:
            torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip_norm)
        optimizer.step()
        value = float(loss.detach())
        if not math.isfinite(value):
            raise TrainingError(
                f"training diverged at epoch {epoch + 1} (loss {value}); lower learning_rate "
                f"(now {lr:g}) or grad_clip_norm (now {config.grad_clip_norm:g})"
            )
        steps = batch.num_steps
        total += value * steps
        count += steps
    return total / count


@dataclass(frozen=True)
class _RunPlan:
    """What a call of :func:`train` works on: the run directory, the dataset and its split."""

    run_path: Path
    data_path: Path
    index: DatasetIndex
    split: Split
    info: RunInfo
    has_run: bool


@dataclass
class _TrainingState:
    """Everything an epoch boundary holds (what ``last/`` saves and a resume restores)."""

    model: F2FL
    optimizer: torch.optim.Optimizer
    history: list[dict[str, Any]] = field(default_factory=list)
    best_epoch: int = 0
    best_loss: float = math.inf
    stop_reason: str = ""
    scaler: ChannelScaler | None = None


@dataclass(frozen=True)
class _TrainingData:
    """The scaled sequences of both sides of the split, the scaler and the feedback map."""

    scaler: ChannelScaler
    feedback: FollowerFeedback
    train: list[ScaledSequence]
    val: list[ScaledSequence]


def _check_arguments(method: str, config: TrainConfig, session_epochs: int | None) -> str:
    """The method, after refusing a bad method, session limit or config."""
    method = check_method(method)
    if session_epochs is not None and (
        isinstance(session_epochs, bool)
        or not isinstance(session_epochs, int)
        or session_epochs < 1
    ):
        raise ValueError(f"session_epochs must be an integer ≥ 1 or None, got {session_epochs!r}")
    if not isinstance(config, TrainConfig):
        raise TypeError(f"config must be a TrainConfig, got {type(config).__name__}")
    return method


def _plan_run(
    data_dir: str | Path, run_dir: str | Path, method: str, config: TrainConfig, resume: bool
) -> _RunPlan:
    """Opens the dataset, splits it by demonstration, and checks the run directory: a resume
    must match the run there; a fresh run must find none."""
    run_path = Path(run_dir)
    data_path = Path(data_dir).resolve()
    index = open_training_dataset(data_path)
    try:
        split = split_demonstrations(
            [e.f_label_hz for e in index.entries],
            [e.board_height_m for e in index.entries],
            config.val_demos,
            config.split_seed,
        )
    except ValueError as e:
        raise TrainingError(f"cannot split dataset {data_path}: {e}") from e
    info = RunInfo(
        method=method,
        config=config,
        dataset_path=str(data_path),
        dataset_sha256=dataset_digest(data_path),
        split=split,
        demos=_describe_demos(index, split),
        created_utc=datetime.now(UTC).isoformat(timespec="seconds"),
    )
    has_run = (run_path / RUN_FILE).exists()
    if resume:
        if not has_run:
            raise TrainingError(
                f"nothing to resume: {run_path} has no {RUN_FILE} (train without --resume first)"
            )
        info = _check_resume(run_path, info)
    elif has_run or (run_path / LAST_DIR).exists() or (run_path / BEST_DIR).exists():
        raise TrainingError(
            f"{run_path} already holds a training run; pass --resume to continue it or choose "
            "another --out"
        )
    return _RunPlan(run_path, data_path, index, split, info, has_run)


def _initial_state(
    plan: _RunPlan, config: TrainConfig, device: torch.device, resume: bool
) -> _TrainingState:
    """Fresh weights from the seed and a fresh Adam, or both restored from ``last/``."""
    torch.manual_seed(config.seed)
    model = F2FL(config.model).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.learning_rate)
    state = _TrainingState(model, optimizer)
    if resume and (plan.run_path / LAST_DIR / "checkpoint.json").exists():
        scaler, history, best_epoch, best_loss, stop_reason = _restore_last(
            plan.run_path, config, model, optimizer
        )
        state.scaler, state.history = scaler, history
        state.best_epoch, state.best_loss, state.stop_reason = best_epoch, best_loss, stop_reason
    return state


def _prepare_data(
    plan: _RunPlan,
    method: str,
    config: TrainConfig,
    scaler: ChannelScaler | None,
    device: torch.device,
) -> _TrainingData:
    """Loads the demonstrations, builds and scales the sequences (the scaler fitted on the
    training side unless a resume brought one), and the feedback map."""
    index, split, data_path = plan.index, plan.split, plan.data_path
    try:
        episodes = {i: index.load(i) for i in (*split.train, *split.val)}
    except DatasetError as e:
        raise TrainingError(f"cannot load dataset {data_path}: {e}") from e
    try:
        train_raw = sequences_for_demos(
            {i: episodes[i] for i in split.train}, method, config.normalization
        )
        val_raw = sequences_for_demos(
            {i: episodes[i] for i in split.val}, method, config.normalization
        )
    except ValueError as e:
        raise TrainingError(f"cannot build {method} sequences from {data_path}: {e}") from e
    if scaler is None:
        scaler = fit_scaler(train_raw)
    feedback = FollowerFeedback.from_scaler(scaler).to(device)
    train_seqs = scale_sequences(train_raw, scaler)
    val_seqs = scale_sequences(val_raw, scaler)
    return _TrainingData(scaler, feedback, train_seqs, val_seqs)


class _EpochWriter:
    """Writes one epoch into the run directory: ``best/`` when it improved, a snapshot when one
    is due, ``last/`` (the commit of the epoch), ``loss.csv`` and ``loss.png``."""

    def __init__(
        self, plan: _RunPlan, method: str, config: TrainConfig, device: torch.device, monitor: str
    ) -> None:
        self.run_path = plan.run_path
        self.method = method
        self.config = config
        self.trained = {"method": method, "normalization": config.normalization}
        self.base_extra = {
            "preset": config.preset,
            "seed": config.seed,
            "split_seed": config.split_seed,
            "dataset": {
                "path": plan.info.dataset_path,
                "manifest_sha256": plan.info.dataset_sha256,
            },
            "split": plan.split.to_dict(),
            "train_labels_hz": _train_side_labels(plan.info.demos),
            "monitor": monitor,
            "train_config": config.to_dict(),
            "train_device": device.type,
        }

    def write(
        self,
        epoch: int,
        state: _TrainingState,
        scaler: ChannelScaler,
        train_loss: float,
        val_loss: float | None,
        improved: bool,
    ) -> None:
        """Saves epoch ``epoch`` (1-based) of ``state``."""
        run_path, config, trained = self.run_path, self.config, self.trained
        model = state.model
        extra = {
            **self.base_extra,
            "epoch": epoch,
            "train_loss": train_loss,
            "val_loss": val_loss,
        }
        if improved:
            commit_checkpoint_dir(
                run_path / BEST_DIR,
                lambda d: save_checkpoint(d, model, scaler, {**extra, "kind": "best"}, **trained),
            )
        every = config.snapshot_every
        if every and (epoch % every == 0 or state.stop_reason):
            _save_snapshot(run_path, epoch, model, scaler, extra, trained)
        _save_last(
            run_path / LAST_DIR,
            model,
            scaler,
            state.optimizer,
            extra,
            trained,
            {
                "history": state.history,
                "best_epoch": state.best_epoch,
                "best_loss": state.best_loss,
                "stop_reason": state.stop_reason,
            },
        )
        _write_history(run_path, self.method, config, state)


def _write_history(run_path: Path, method: str, config: TrainConfig, state: _TrainingState) -> None:
    """Writes RUN/loss.csv and RUN/loss.png from the history (derived files: a resume rewrites
    them from ``last/``: a kill between the commit of ``last/`` and these leaves none stale)."""
    write_bytes_atomically(run_path / LOSS_CSV, _csv_bytes(state.history))
    _plot_losses(
        state.history,
        run_path / LOSS_PNG,
        f"{method.upper()} · {config.preset} · {config.model.num_layers}×"
        f"{config.model.hidden_size} LSTM",
        state.best_epoch,
    )


def _run_epochs(
    state: _TrainingState,
    data: _TrainingData,
    writer: _EpochWriter,
    config: TrainConfig,
    device: torch.device,
    setup_s: float,
    session_epochs: int | None,
    progress: bool,
) -> str:
    """Trains epoch after epoch from the state's history on; returns "session_limit" when the
    session's epochs ran out first, else "" (the state then says why it stopped)."""
    history = state.history
    start_epoch = len(history)
    wall_before = history[-1]["wall_s"] if history else 0.0
    t_loop = time.perf_counter()
    bar = tqdm(
        total=config.max_epochs,
        initial=start_epoch,
        desc=f"train {writer.method}/{config.preset}",
        unit="epoch",
        file=sys.stderr,
        disable=not progress,
        dynamic_ncols=True,
    )
    try:
        epoch = start_epoch
        while epoch < config.max_epochs:
            train_loss = _train_epoch(
                state.model, state.optimizer, data.train, config, epoch, device, data.feedback
            )
            val_loss = _mean_loss(state.model, data.val, device)
            epoch += 1
            history.append(
                {
                    "epoch": epoch,
                    "train_loss": train_loss,
                    "val_loss": val_loss,
                    "lr": learning_rate_at(config, epoch - 1),
                    "wall_s": wall_before + (time.perf_counter() - t_loop) + setup_s,
                }
            )
            watched = val_loss if val_loss is not None else train_loss
            improved = watched < state.best_loss
            if improved:
                state.best_epoch, state.best_loss = epoch, watched
            if config.patience and epoch - state.best_epoch >= config.patience:
                state.stop_reason = "early_stopping"
            elif epoch >= config.max_epochs:
                state.stop_reason = "max_epochs"
            writer.write(epoch, state, data.scaler, train_loss, val_loss, improved)
            bar.update(1)
            bar.set_postfix(
                train=f"{train_loss:.4f}",
                val="-" if val_loss is None else f"{val_loss:.4f}",
                best=f"{state.best_loss:.4f}@{state.best_epoch}",
            )
            if state.stop_reason:
                break
            if session_epochs is not None and epoch - start_epoch >= session_epochs:
                return "session_limit"
    finally:
        bar.close()
    return ""


def train(
    data_dir: str | Path,
    run_dir: str | Path,
    method: str,
    config: TrainConfig,
    *,
    resume: bool = False,
    progress: bool = True,
    session_epochs: int | None = None,
) -> TrainResult:
    """Trains F2FL on ``data_dir`` by ``method`` into ``run_dir``; see the module docstring.

    ``session_epochs`` ends this call after that many epochs (stop reason "session_limit")
    without finishing the run, which ``resume=True`` then continues.

    Raises TrainingError (a ValueError) for a missing dataset, an empty split, a run
    directory that already holds a run (without ``resume``) or a resume mismatch.
    """
    t_start = time.perf_counter()
    method = _check_arguments(method, config, session_epochs)
    plan = _plan_run(data_dir, run_dir, method, config, resume)
    remove_temporaries(plan.run_path)  # what a killed session left half-written
    device = resolve_device(config.device)
    monitor = "val_loss" if plan.split.val else "train_loss"
    with _torch_threads(config.threads):
        state = _initial_state(plan, config, device, resume)
        start_epoch = len(state.history)
        if start_epoch:  # resumed: the files derived from last/ may lag behind it
            _write_history(plan.run_path, method, config, state)
        if state.stop_reason:
            elapsed = time.perf_counter() - t_start
            return _result(
                plan, method, state, start_epoch, monitor, "already_complete", elapsed, elapsed
            )
        data = _prepare_data(plan, method, config, state.scaler, device)
        state.scaler = data.scaler
        if not plan.has_run:  # only now that the data are known to be usable
            plan.run_path.mkdir(parents=True, exist_ok=True)
            write_bytes_atomically(plan.run_path / RUN_FILE, json_bytes(plan.info.to_dict()))
        setup_s = time.perf_counter() - t_start
        writer = _EpochWriter(plan, method, config, device, monitor)
        session_end = _run_epochs(
            state, data, writer, config, device, setup_s, session_epochs, progress
        )
    wall_s = time.perf_counter() - t_start
    stop = state.stop_reason or session_end
    return _result(plan, method, state, start_epoch, monitor, stop, wall_s, setup_s)


def _result(
    plan: _RunPlan,
    method: str,
    state: _TrainingState,
    start_epoch: int,
    monitor: str,
    stop_reason: str,
    wall_s: float,
    setup_s: float,
) -> TrainResult:
    """The summary of this session."""
    return TrainResult(
        run_dir=plan.run_path,
        method=method,
        epochs_completed=len(state.history),
        start_epoch=start_epoch,
        best_epoch=state.best_epoch,
        best_loss=state.best_loss,
        monitor=monitor,
        stop_reason=stop_reason,
        wall_s=wall_s,
        setup_s=setup_s,
        history=tuple(state.history),
        split=plan.split,
    )
