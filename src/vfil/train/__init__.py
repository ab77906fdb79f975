"""Training of F2FL by VFIL or CFIL: sequences, split, trainer, open-loop validation, CLI verbs.

Imports only ``vfil.data``, ``vfil.model`` and the leaves (``vfil.timebase``, ``vfil.channels``,
``vfil.atomic``, ``vfil.plotting``) of vfil.
"""

from vfil.train.commands import add_train_parser, add_validate_parser
from vfil.train.config import TrainConfig
from vfil.train.run_dir import RunInfo, load_run_checkpoint, read_run_info, training_labels_hz
from vfil.train.sequences import (
    Batch,
    Split,
    TrainingSequence,
    build_sequences,
    collate,
    episode_channels,
    fit_scaler,
    make_batches,
    masked_mse,
    sequences_for_demos,
    split_demonstrations,
)
from vfil.train.storage import ResumeMismatchError, TrainingError, dataset_digest
from vfil.train.trainer import TrainResult, train
from vfil.train.validate import (
    ChannelErrors,
    ValidationReport,
    autoregress_batch,
    autoregress_policy,
    one_step_predictions,
    validate_run,
)

__all__ = [
    "Batch",
    "ChannelErrors",
    "ResumeMismatchError",
    "RunInfo",
    "Split",
    "TrainConfig",
    "TrainResult",
    "TrainingError",
    "TrainingSequence",
    "ValidationReport",
    "add_train_parser",
    "add_validate_parser",
    "autoregress_batch",
    "autoregress_policy",
    "build_sequences",
    "collate",
    "dataset_digest",
    "episode_channels",
    "fit_scaler",
    "load_run_checkpoint",
    "make_batches",
    "masked_mse",
    "one_step_predictions",
    "read_run_info",
    "sequences_for_demos",
    "split_demonstrations",
    "train",
    "training_labels_hz",
    "validate_run",
]
