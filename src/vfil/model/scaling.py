"""Per-channel scaling statistics that travel with the model (fitted on training data only)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

DEFAULT_STD_FLOOR = 1e-6
"""Smallest std used (channel units): constant channels, e.g. a locked joint, scale by this."""

_ARRAY_FIELDS = ("input_mean", "input_std", "output_mean", "output_std")

ArrayOrEpisodes = np.ndarray | Sequence[np.ndarray]


def _first_nonfinite(a: np.ndarray) -> tuple[int, ...]:
    """Returns the index of the first non-finite element of `a`."""
    return tuple(int(i) for i in np.argwhere(~np.isfinite(a))[0])


def _stack_rows(data: ArrayOrEpisodes, what: str) -> np.ndarray:
    """Returns `data` (array (..., C) or episodes of (T_i, C)) as float64 rows (N, C)."""
    parts = [data] if isinstance(data, np.ndarray) else list(data)
    if not parts:
        raise ValueError(f"ChannelScaler.fit: {what} is empty")
    channels: int | None = None  # set by the first part; every other part must agree
    rows = []
    for k, part in enumerate(parts):
        a = np.asarray(part)
        if a.ndim < 1 or (channels is not None and a.shape[-1] != channels):
            want = "(..., C)" if channels is None else f"(..., {channels})"
            raise ValueError(
                f"ChannelScaler.fit: {what}[{k}] must have shape {want}, got {a.shape}"
            )
        if not np.issubdtype(a.dtype, np.number) or np.iscomplexobj(a):
            raise TypeError(f"ChannelScaler.fit: {what}[{k}] must be real numeric, got {a.dtype}")
        a = a.reshape(-1, a.shape[-1]).astype(np.float64, copy=False)
        if not np.isfinite(a).all():
            raise ValueError(
                f"ChannelScaler.fit: {what}[{k}] has a non-finite value at row/channel "
                f"{_first_nonfinite(a)}; clean the training data first"
            )
        channels = a.shape[1]
        rows.append(a)
    out = np.concatenate(rows, axis=0)
    if out.shape[0] == 0:
        raise ValueError(f"ChannelScaler.fit: {what} has no samples")
    return out


def _exact_mean(rows: np.ndarray) -> np.ndarray:
    """Returns the column means of rows (N, C), exactly the value on constant columns."""
    mean = rows.mean(axis=0)
    constant = (rows == rows[0]).all(axis=0)
    mean[constant] = rows[0, constant]
    return mean


@dataclass(frozen=True, eq=False)
class ChannelScaler:
    """Mean and std per input channel and per output channel; scaled = (raw − mean) / std.

    Arrays are float64, 1-D: input_* (input_size,), output_* (output_size,). `num_samples` is
    the number of training rows the statistics were fitted on (metadata only).
    """

    input_mean: np.ndarray
    input_std: np.ndarray
    output_mean: np.ndarray
    output_std: np.ndarray
    std_floor: float = DEFAULT_STD_FLOOR
    num_samples: int = 0

    def __post_init__(self) -> None:
        """Copies the arrays to read-only float64 and refuses bad shapes or values."""
        floor = self.std_floor
        if (
            isinstance(floor, bool)
            or not isinstance(floor, int | float)
            or not 0 < floor < float("inf")
        ):
            raise ValueError(f"ChannelScaler.std_floor must be a finite float > 0, got {floor!r}")
        ns = self.num_samples
        if isinstance(ns, bool) or not isinstance(ns, int | np.integer) or ns < 0:
            raise ValueError(f"ChannelScaler.num_samples must be an int ≥ 0, got {ns!r}")
        object.__setattr__(self, "std_floor", float(floor))
        object.__setattr__(self, "num_samples", int(ns))
        for name in _ARRAY_FIELDS:
            a = np.array(getattr(self, name), dtype=np.float64)  # copy
            if a.ndim != 1 or a.shape[0] < 1:
                raise ValueError(f"ChannelScaler.{name} must be 1-D and non-empty, got {a.shape}")
            if not np.isfinite(a).all():
                raise ValueError(
                    f"ChannelScaler.{name} has a non-finite value at channel "
                    f"{_first_nonfinite(a)[0]}: {a[_first_nonfinite(a)]}"
                )
            a.flags.writeable = False
            object.__setattr__(self, name, a)
        for side in ("input", "output"):
            mean, std = getattr(self, f"{side}_mean"), getattr(self, f"{side}_std")
            if mean.shape != std.shape:
                raise ValueError(
                    f"ChannelScaler.{side}_mean {mean.shape} and {side}_std {std.shape} differ"
                )
            if not (std > 0).all():
                k = int(np.argmin(std))
                raise ValueError(f"ChannelScaler.{side}_std must be > 0, channel {k} is {std[k]!r}")

    @classmethod
    def fit(
        cls,
        inputs: ArrayOrEpisodes,
        outputs: ArrayOrEpisodes,
        std_floor: float = DEFAULT_STD_FLOOR,
    ) -> ChannelScaler:
        """Fits mean and population std per channel on training arrays (..., C) or episode lists.

        Std below `std_floor` (channel units) is raised to it, so constant channels map to 0.
        """
        x = _stack_rows(inputs, "inputs")
        y = _stack_rows(outputs, "outputs")
        return cls(
            input_mean=_exact_mean(x),
            input_std=np.maximum(x.std(axis=0), std_floor),
            output_mean=_exact_mean(y),
            output_std=np.maximum(y.std(axis=0), std_floor),
            std_floor=std_floor,
            num_samples=int(x.shape[0]),
        )

    @property
    def input_size(self) -> int:
        """Returns the number of input channels."""
        return int(self.input_mean.shape[0])

    @property
    def output_size(self) -> int:
        """Returns the number of output channels."""
        return int(self.output_mean.shape[0])

    def _apply(self, a: np.ndarray, side: str, inverse: bool) -> np.ndarray:
        """Returns (a − mean)/std or a·std + mean over the last axis, in a's float dtype."""
        a = np.asarray(a)
        mean, std = getattr(self, f"{side}_mean"), getattr(self, f"{side}_std")
        verb = "inverse_transform" if inverse else "transform"
        if a.ndim < 1 or a.shape[-1] != mean.shape[0]:
            raise ValueError(
                f"ChannelScaler.{verb}_{side}: expected shape (..., {mean.shape[0]}), got {a.shape}"
            )
        if not np.isfinite(a).all():
            raise ValueError(
                f"ChannelScaler.{verb}_{side}: non-finite value at index {_first_nonfinite(a)}"
            )
        dtype = a.dtype if np.issubdtype(a.dtype, np.floating) else np.dtype(np.float64)
        out = a * std + mean if inverse else (a - mean) / std
        return out.astype(dtype, copy=False)

    def transform_input(self, x: np.ndarray) -> np.ndarray:
        """Returns raw inputs (..., input_size) scaled to zero mean, unit std."""
        return self._apply(x, "input", inverse=False)

    def inverse_transform_input(self, x: np.ndarray) -> np.ndarray:
        """Returns scaled inputs (..., input_size) back in raw units."""
        return self._apply(x, "input", inverse=True)

    def transform_output(self, y: np.ndarray) -> np.ndarray:
        """Returns raw outputs (..., output_size) scaled to zero mean, unit std."""
        return self._apply(y, "output", inverse=False)

    def inverse_transform_output(self, y: np.ndarray) -> np.ndarray:
        """Returns scaled model outputs (..., output_size) back in raw units."""
        return self._apply(y, "output", inverse=True)

    def metadata(self) -> dict[str, Any]:
        """Returns the non-array fields and sizes (JSON-able), as stored next to the tensors."""
        return {
            "std_floor": self.std_floor,
            "num_samples": self.num_samples,
            "input_size": self.input_size,
            "output_size": self.output_size,
        }

    def to_tensors(self) -> dict[str, torch.Tensor]:
        """Returns the four statistics as float64 tensors keyed by field name."""
        return {name: torch.from_numpy(getattr(self, name).copy()) for name in _ARRAY_FIELDS}

    @classmethod
    def from_tensors(
        cls, tensors: dict[str, torch.Tensor], metadata: dict[str, Any]
    ) -> ChannelScaler:
        """Builds a scaler from `to_tensors` and `metadata` output, checking both agree."""
        missing = [name for name in _ARRAY_FIELDS if name not in tensors]
        if missing:
            raise ValueError(f"ChannelScaler.from_tensors: missing tensors {missing}")
        arrays = {name: tensors[name].detach().cpu().double().numpy() for name in _ARRAY_FIELDS}
        scaler = cls(
            **arrays,
            std_floor=metadata.get("std_floor", DEFAULT_STD_FLOOR),
            num_samples=metadata.get("num_samples", 0),
        )
        for key in ("input_size", "output_size"):
            if key in metadata and metadata[key] != getattr(scaler, key):
                raise ValueError(
                    f"ChannelScaler.from_tensors: metadata {key}={metadata[key]!r} but tensors "
                    f"have {getattr(scaler, key)} channels"
                )
        return scaler

    def to_dict(self) -> dict[str, Any]:
        """Returns everything as a JSON-able dict (arrays as lists of floats, exact in JSON)."""
        out: dict[str, Any] = {name: getattr(self, name).tolist() for name in _ARRAY_FIELDS}
        out["std_floor"] = self.std_floor
        out["num_samples"] = self.num_samples
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ChannelScaler:
        """Builds a scaler from `to_dict` output; unknown or missing keys are errors."""
        if not isinstance(data, dict):
            raise TypeError(f"ChannelScaler.from_dict expects a dict, got {type(data).__name__}")
        known = {*_ARRAY_FIELDS, "std_floor", "num_samples"}
        unknown = sorted(set(data) - known)
        missing = sorted(set(_ARRAY_FIELDS) - set(data))
        if unknown or missing:
            raise ValueError(
                f"ChannelScaler.from_dict: unknown keys {unknown}, missing keys {missing}"
            )
        return cls(**data)

    def equals(self, other: ChannelScaler) -> bool:
        """Returns True if both scalers hold bit-identical statistics and metadata."""
        return (
            self.std_floor == other.std_floor
            and self.num_samples == other.num_samples
            and all(np.array_equal(getattr(self, n), getattr(other, n)) for n in _ARRAY_FIELDS)
        )
