"""Training configuration: :class:`TrainConfig`, its presets (paper, quick, smoke) and the
per-method recipes, the learning-rate schedule, the epoch seeds, and the device.

A config is frozen and validated field by field; :meth:`TrainConfig.from_preset` is how a run
starts from a name (:mod:`vfil.presets` composes it with the model, collection and evaluation).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import torch

from vfil.data.normalization import NormalizationConfig
from vfil.model import ModelConfig
from vfil.timebase import check_method
from vfil.train.storage import TrainingError

__all__ = [
    "DEVICES",
    "METHOD_RECIPES",
    "TrainConfig",
    "epoch_seed",
    "learning_rate_at",
    "resolve_device",
]

DEVICES: tuple[str, ...] = ("cpu", "cuda", "auto")


def _positive_int(name: str, value: object) -> int:
    """Returns value if it is an int ≥ 1 (bool refused), naming the field otherwise."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"TrainConfig.{name} must be an integer ≥ 1, got {value!r}")
    return value


def _nonnegative_int(name: str, value: object) -> int:
    """Returns value if it is an int ≥ 0 (bool refused), naming the field otherwise."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"TrainConfig.{name} must be an integer ≥ 0, got {value!r}")
    return value


def _float_in(name: str, value: object, low: float, high: float, *, low_open: bool) -> float:
    """Returns value as a float if it is finite and in (low, high] or [low, high]."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"TrainConfig.{name} must be a finite number, got {value!r}")
    ok = (low < value if low_open else low <= value) and value <= high
    if not ok:
        bracket = "(" if low_open else "["
        raise ValueError(f"TrainConfig.{name} must be in {bracket}{low}, {high}], got {value!r}")
    return float(value)


@dataclass(frozen=True, kw_only=True)
class TrainConfig:
    """Hyper-parameters of one training run (the method is chosen separately, see :func:`train`).

    Input noise, default 0.05 for quick and paper: i.i.d. Gaussian per step on the scaled
    follower inputs, 5 % of each channel's training std, about a quarter of a trained quick
    model's one-step RMS error (≈ 0.2–0.3 scaled). In closed loop the model reads a follower
    that its own slightly wrong commands moved, so it should not have seen only perfect
    recorded inputs; but noise is not free: on the 18 demonstrations 0.05 left the validation
    loss unchanged (0.095 vs 0.096 without, 20 epochs at 3e-3) while 0.1 raised it (0.075 vs
    0.072, lr 2e-2), and open-loop autoregressive error did not separate them (1.5 vs 1.5).
    So 0.05 is the largest level measured to cost nothing; closed-loop trials should decide.
    """

    preset: str = "custom"
    """Name of the preset this config came from ("paper", "quick", "smoke" or "custom")."""
    model: ModelConfig
    """Sizes of the F2FL LSTM."""
    max_epochs: int
    """Upper bound on the number of epochs (passes over the training sequences)."""
    batch_size: int
    """Sequences per gradient step."""
    learning_rate: float
    """Adam learning rate at the first epoch."""
    final_lr_fraction: float = 0.1
    """Cosine decay per epoch from learning_rate to learning_rate × this at max_epochs (1: flat)."""
    grad_clip_norm: float = 1.0
    """Global gradient-norm clip (scaled units); 0 disables clipping."""
    patience: int = 10
    """Stop after this many epochs without a new best monitored loss; 0 never stops early."""
    input_noise_std: float = 0.05
    """Std of Gaussian noise added to the scaled follower inputs in training (not the label)."""
    torque_noise_std: float = 0.0
    """Extra noise std on the scaled follower torques only: keeps the model from predicting the
    leader's torque by copying the follower's, which in closed loop never starts a press."""
    label_noise_std: float = 0.0
    """Noise std on the scaled frequency-label input (one draw per sequence): makes the model
    less brittle to labels it never saw (0.2, 1.0, 1.4 Hz lie 2.5–5 σ outside 0.4–0.8 Hz)."""
    feedback_passes: int = 0
    """Self-feedback passes (:mod:`vfil.train.feedback`): before each gradient step the follower
    inputs are replaced, per step with probability ``feedback_prob``, by the model's own follower
    prediction of the step before, this many times over; 0 is plain teacher forcing."""
    feedback_prob: float = 0.5
    """Probability per step that a feedback pass replaces the recorded follower input."""
    seed: int = 0
    """Seed of weight init, shuffling, noise and dropout (≥ 0)."""
    split_seed: int = 0
    """Seed of the choice of held-out demonstrations (kept apart so seeds share a split)."""
    val_demos: int = 3
    """Held-out demonstrations (one per label, alternating heights); 0 trains on all."""
    threads: int = 1
    """torch intra-op threads while training."""
    device: str = "cpu"
    """Where to train: "cpu", "cuda" (an error when no GPU is present) or "auto" (CUDA if any)."""
    snapshot_every: int = 0
    """Save every N-th epoch (and the last) to RUN/snapshots/epoch_NNN/ for closed-loop model
    selection; 0 saves none."""
    bucket_by_length: bool = True
    """Batch sequences of similar length together (less padding; VFIL lengths differ by label)."""
    normalization: NormalizationConfig = field(default_factory=NormalizationConfig)
    """f0, F and fs of time-wise normalization."""

    PRESETS: ClassVar[tuple[str, ...]] = ("paper", "quick", "smoke")

    def __post_init__(self) -> None:
        """Validates every field, reporting name, value and what is allowed."""
        if not isinstance(self.preset, str) or not self.preset:
            raise ValueError(f"TrainConfig.preset must be a non-empty str, got {self.preset!r}")
        if not isinstance(self.model, ModelConfig):
            raise ValueError(f"TrainConfig.model must be a ModelConfig, got {self.model!r}")
        if not isinstance(self.normalization, NormalizationConfig):
            raise ValueError(
                f"TrainConfig.normalization must be a NormalizationConfig, got "
                f"{self.normalization!r}"
            )
        _positive_int("max_epochs", self.max_epochs)
        _positive_int("batch_size", self.batch_size)
        _positive_int("threads", self.threads)
        if self.device not in DEVICES:
            raise ValueError(
                f"TrainConfig.device must be one of {', '.join(DEVICES)}, got {self.device!r}"
            )
        for name in (
            "patience",
            "seed",
            "split_seed",
            "val_demos",
            "snapshot_every",
            "feedback_passes",
        ):
            _nonnegative_int(name, getattr(self, name))
        lr = _float_in("learning_rate", self.learning_rate, 0.0, 1.0, low_open=True)
        frac = _float_in("final_lr_fraction", self.final_lr_fraction, 0.0, 1.0, low_open=True)
        clip = _float_in("grad_clip_norm", self.grad_clip_norm, 0.0, 1e6, low_open=False)
        noise = _float_in("input_noise_std", self.input_noise_std, 0.0, 10.0, low_open=False)
        _float_in("torque_noise_std", self.torque_noise_std, 0.0, 10.0, low_open=False)
        _float_in("label_noise_std", self.label_noise_std, 0.0, 10.0, low_open=False)
        prob = _float_in("feedback_prob", self.feedback_prob, 0.0, 1.0, low_open=False)
        object.__setattr__(self, "feedback_prob", prob)
        if not isinstance(self.bucket_by_length, bool):
            raise ValueError(
                f"TrainConfig.bucket_by_length must be a bool, got {self.bucket_by_length!r}"
            )
        object.__setattr__(self, "learning_rate", lr)
        object.__setattr__(self, "final_lr_fraction", frac)
        object.__setattr__(self, "grad_clip_norm", clip)
        object.__setattr__(self, "input_noise_std", noise)

    # ----------------------------------------------------------------------------- presets

    @classmethod
    def paper(cls) -> TrainConfig:
        """Returns the paper-size run: 8 × 200 LSTM, up to 300 epochs (≈ 1 min each on 2 cores)."""
        return cls(
            preset="paper",
            model=ModelConfig.paper(),
            max_epochs=300,
            batch_size=16,
            learning_rate=1e-3,
            patience=30,
            torque_noise_std=1.5,
            label_noise_std=1.0,
            threads=2,
            snapshot_every=20,
        )

    @classmethod
    def quick(cls) -> TrainConfig:
        """Returns the CPU run: 3 × 64 LSTM, ≤ 50 epochs of ≈ 3 s, within 5 min on 2 cores.

        Tuned on the 18 paper demonstrations (VFIL, 3 held out; best validation MSE after 20
        epochs): lr 3e-3 → 0.095, 1e-2 → 0.077, 2e-2 → 0.074, 3e-2 → 0.074; batch 16 at
        1e-2 → 0.090, batch 4 at 1e-2 → 0.072 but ≈ 30 % slower per epoch; no input noise →
        0.096 (as 0.05), noise 0.1 → 0.075 after 40 epochs; clipping at 1 never engaged.
        Validation flattens near 0.072 after ≈ 25 epochs at 2e-2 while the training loss keeps
        falling (15 demonstrations), so early stopping usually ends the run before 50 epochs;
        3 × 128 reaches the same 0.072 at ≈ 3 × the time per epoch.

        Torque noise 1.5 (scaled units, on the follower's τ inputs only): closed loop, the
        models trained without it copied the follower's torque into the leader's and so never
        started a press (0–1 successes in 8 trials); with it, 2 in 8 (one trial per cell of
        the protocol). Validation MSE rises to ≈ 0.086: the open-loop number is not the goal.

        Label noise 1.0 (scaled, one draw per sequence) and patience 25: the full protocol
        (`vfil evaluate`, 40 trials per method) went from VFIL 5/40 and CFIL 4/40 (no label
        noise, patience 10, never grasping at an unseen label) to VFIL 21/40 and CFIL 1/40.
        After time-wise normalization VFIL hardly needs the label, CFIL needs it to pick its
        speed. Where the two methods differ, :data:`METHOD_RECIPES` says so and why.

        Snapshots every 5 epochs: at most 10 (+ the last) of ≈ 0.2 MB each, so that `vfil
        select` can probe the epochs the open-loop validation loss would pass over (the best
        epoch by validation MSE was 11 of 36 for CFIL, 25 of 50 for VFIL) at ≈ 12 short
        closed-loop trials each.
        """
        return cls(
            preset="quick",
            model=ModelConfig.quick(),
            max_epochs=50,
            batch_size=8,
            learning_rate=2e-2,
            patience=25,
            torque_noise_std=1.5,
            label_noise_std=1.0,
            threads=1,
            snapshot_every=5,
        )

    @classmethod
    def smoke(cls) -> TrainConfig:
        """Returns a seconds-long run of the 1 × 8 model for tests (no noise, one thread,
        snapshots at epochs 2 and 4)."""
        return cls(
            preset="smoke",
            model=ModelConfig.smoke(),
            max_epochs=4,
            batch_size=8,
            learning_rate=1e-2,
            final_lr_fraction=1.0,
            patience=4,
            input_noise_std=0.0,
            threads=1,
            snapshot_every=2,
        )

    @classmethod
    def from_preset(cls, name: str, method: str | None = None, **overrides: Any) -> TrainConfig:
        """Returns the preset ``name`` — with ``method``'s own recipe where the preset has one
        (:data:`METHOD_RECIPES`) — with some fields replaced (unknown fields refused)."""
        if name not in cls.PRESETS:
            raise ValueError(
                f"unknown training preset {name!r}; valid presets: {', '.join(cls.PRESETS)}"
            )
        base: TrainConfig = getattr(cls, name)()
        if method is not None:
            recipe = dict(METHOD_RECIPES.get((name, check_method(method)), {}))
            average = recipe.pop("average_observations", None)
            if average is not None:
                normalization = dataclasses.replace(
                    base.normalization, average_observations=average
                )
                base = dataclasses.replace(base, normalization=normalization)
            base = dataclasses.replace(base, **recipe)
        known = {f.name for f in dataclasses.fields(cls)} - {"preset"}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ValueError(f"TrainConfig has no field(s) {unknown}; known: {sorted(known)}")
        return dataclasses.replace(base, **overrides)

    # ----------------------------------------------------------------------------- dicts

    def to_dict(self) -> dict[str, Any]:
        """Returns every field as a JSON-able dict (model and normalization as nested dicts)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, ModelConfig | NormalizationConfig):
                value = value.to_dict()
            out[f.name] = value
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TrainConfig:
        """Builds a config from :meth:`to_dict` output; unknown keys are errors."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"TrainConfig.from_dict: unknown keys {unknown}")
        kwargs = dict(data)
        kwargs["model"] = ModelConfig.from_dict(dict(data["model"]))
        if "normalization" in data:
            kwargs["normalization"] = NormalizationConfig.from_dict(data["normalization"])
        return cls(**kwargs)


METHOD_RECIPES: dict[tuple[str, str], dict[str, Any]] = {
    ("quick", "vfil"): {"feedback_passes": 2, "label_noise_std": 3.0},
    ("quick", "cfil"): {"average_observations": True},
}
"""Per preset and method, what differs from the preset. Chosen for each method by the same
procedure (docs/training.md): a closed-loop probe at the training labels (0.4/0.6/0.8 Hz, both
heights, 3 trials per cell, trial seed 1000, never the evaluation's) of each candidate recipe,
keeping the one with the most successes. Quick VFIL: two self-feedback passes (39/54 over three
training seeds against 29/54 for the preset; sampled observations, 25/54 averaged). Quick CFIL:
ω and τ averaged over the model period (11/18 against 6/18 sampled and 8/18 with two feedback
passes, one training seed). Four feedback passes probed better for both methods on the
beat-paced demonstrations (VFIL 44/54 against 38, CFIL 39/54 against 31, three seeds each) but
not on the default ones (VFIL 20/36 against 22, CFIL 18/36 against 23, training seeds 0 and 1),
so they stay an option (``--feedback-passes 4``); they cost 11 % more of a timed ``reproduce``
(docs/training.md). Quick VFIL's label noise 3.0 (scaled; the preset's 1.0 stays CFIL's): chosen
by a probe of the label-edge models far beyond their labels (1.3, 1.75, 1.05 and 0.32 Hz, trial
seed 1000): VFIL 217/240 against 172/240 over three training seeds; by the same three-seed rule
CFIL keeps 1.0, 233/240 against 214/240 with 3.0 (docs/training.md, "Label noise far beyond the
labels" and "CFIL's label noise on three seeds too")."""


def learning_rate_at(config: TrainConfig, epoch: int) -> float:
    """Returns the learning rate of 0-based ``epoch``: cosine from lr to lr·final_lr_fraction."""
    if config.max_epochs <= 1:
        return config.learning_rate
    progress = min(epoch, config.max_epochs - 1) / (config.max_epochs - 1)
    frac = config.final_lr_fraction
    return config.learning_rate * (frac + (1.0 - frac) * 0.5 * (1.0 + math.cos(math.pi * progress)))


def epoch_seed(seed: int, epoch: int) -> int:
    """Returns the 63-bit seed of epoch ``epoch``'s shuffling, noise and dropout."""
    state = np.random.SeedSequence([seed, epoch, 0x7F1]).generate_state(1, dtype=np.uint64)
    return int(state[0] >> np.uint64(1))


def resolve_device(name: str) -> torch.device:
    """Returns the torch device for "cpu", "cuda" or "auto"; TrainingError if CUDA is absent."""
    if name not in DEVICES:
        raise TrainingError(f"device must be one of {', '.join(DEVICES)}, got {name!r}")
    has_cuda = torch.cuda.is_available()
    if name == "cuda" and not has_cuda:
        raise TrainingError(
            f"device 'cuda' was asked for but no CUDA GPU is available (torch {torch.__version__}, "
            f"CUDA build {torch.version.cuda or 'none'}); use --device cpu or --device auto"
        )
    return torch.device("cuda" if name == "cuda" or (name == "auto" and has_cuda) else "cpu")
