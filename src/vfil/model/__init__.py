"""F2FL model: config presets, the LSTM, channel scaling, checkpoints and fast step inference."""

from vfil.model.checkpoint import Checkpoint, CheckpointError, load_checkpoint, save_checkpoint
from vfil.model.config import ModelConfig
from vfil.model.f2fl import F2FL, LSTMState
from vfil.model.scaling import ChannelScaler
from vfil.model.step import StepPolicy

__all__ = [
    "F2FL",
    "ChannelScaler",
    "Checkpoint",
    "CheckpointError",
    "LSTMState",
    "ModelConfig",
    "StepPolicy",
    "load_checkpoint",
    "save_checkpoint",
]
