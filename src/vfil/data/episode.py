"""In-memory demonstration episode: both arms' θ, ω, τ at the control rate, ground truth, metadata.

An :class:`Episode` is one demonstration recorded by the bilateral teleoperation at the control rate
(500 Hz by default).  It is a frozen dataclass that validates itself on construction: every array is
copied, coerced to its canonical dtype (float64, or bool for ``contact``), checked for shape and
finiteness, and then made read-only, so an Episode that exists is a valid one and cannot change.

Errors are :class:`DatasetError` (a ``ValueError``) or one of its subclasses; their message names
the problem specifically (channel, shape, first bad sample) and, when raised while loading, the
file.
This module imports nothing else of ``vfil`` (numpy and the standard library only).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Self

import numpy as np

__all__ = [
    "ARMS",
    "ARM_CHANNELS",
    "CHANNEL_UNITS",
    "DEFAULT_JOINT_NAMES",
    "GROUND_TRUTH_CHANNELS",
    "OPTIONAL_GROUND_TRUTH_CHANNELS",
    "OPTIONAL_GROUND_TRUTH_SHAPES",
    "CorruptFileError",
    "DatasetError",
    "Episode",
    "EpisodeMeta",
    "ExtraValue",
    "GroundTruth",
    "MissingChannelError",
    "MissingFileError",
    "SchemaVersionError",
]

DEFAULT_JOINT_NAMES: tuple[str, ...] = ("j1", "j2", "j4", "j5", "j6", "j7", "gripper")
"""The seven controlled CRANE-X7 joints (j3 is locked); any names may be stored."""

ARMS: tuple[str, ...] = ("leader", "follower")
"""The two arms of the bilateral pair, in channel order."""

ARM_CHANNELS: tuple[str, ...] = (
    "leader_theta",
    "leader_omega",
    "leader_tau",
    "follower_theta",
    "follower_omega",
    "follower_tau",
)
"""The six per-joint arm channels, each an (n_samples, n_joints) float64 array."""

GROUND_TRUTH_CHANNELS: tuple[str, ...] = ("contact", "hand_position")
"""Simulator ground truth kept apart from what a real robot could measure."""

OPTIONAL_GROUND_TRUTH_SHAPES: Mapping[str, tuple[int, ...]] = MappingProxyType(
    {
        "operator_target": (3,),
        "operator_felt_force": (3,),
        "eraser_normal_force": (),
        "felt_gap": (),
    }
)
"""Trailing shape of each optional ground-truth channel: the operator model's hand target (m)
and the force it felt (N), each (n_samples, 3); the eraser–board normal force (N) and the
height of the felt's lowest corner above the board (m), each (n_samples,)."""

OPTIONAL_GROUND_TRUTH_CHANNELS: tuple[str, ...] = tuple(OPTIONAL_GROUND_TRUTH_SHAPES)
"""Names of the optional ground-truth channels, in storage order."""

CHANNEL_UNITS: Mapping[str, str] = MappingProxyType(
    {
        "leader_theta": "rad",
        "leader_omega": "rad/s",
        "leader_tau": "N m",
        "follower_theta": "rad",
        "follower_omega": "rad/s",
        "follower_tau": "N m",
        "contact": "1",
        "hand_position": "m",
        "operator_target": "m",
        "operator_felt_force": "N",
        "eraser_normal_force": "N",
        "felt_gap": "m",
    }
)
"""Unit of every channel (θ encoder angle, ω pseudo-derivative, τ reaction-force observer)."""

ExtraValue = str | int | float | bool
"""Type of a free metadata value: JSON scalars only, so that it stores losslessly."""

_INT64_MIN = -(2**63)
_INT64_MAX = 2**63 - 1


class DatasetError(ValueError):
    """Invalid or unreadable demonstration data; the message names the file (if any) and problem."""

    def __init__(self, problem: str, path: str | os.PathLike[str] | None = None) -> None:
        """Build the error from a specific problem statement and, when known, the offending file."""
        self.problem = problem
        self.path: str | None = None if path is None else os.fspath(path)
        super().__init__(problem if self.path is None else f"{self.path}: {problem}")

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickle by (problem, path) so errors survive multiprocessing unchanged."""
        return (type(self), (self.problem, self.path))

    def at(self, path: str | os.PathLike[str]) -> Self:
        """The same kind of error with the file named in its message (for load-time errors)."""
        return type(self)(self.problem, path)


class SchemaVersionError(DatasetError):
    """The file is not of the expected schema, or of a schema version this code does not support."""


class MissingChannelError(DatasetError):
    """A required channel (dataset) or root attribute is absent from the file."""


class MissingFileError(DatasetError):
    """A file that should exist (episode file, manifest) does not."""


class CorruptFileError(DatasetError):
    """The file is damaged: not HDF5, truncated, failed a checksum, or its digest does not match."""


# ----------------------------------------------------------------------------- coercion helpers


def _real(name: str, value: object) -> float:
    """Coerce a real scalar (not bool) to a finite Python float, or raise DatasetError."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        raise DatasetError(f"{name} must be a real number, got {type(value).__name__} {value!r}")
    result = float(value)
    if not math.isfinite(result):
        raise DatasetError(f"{name} must be finite, got {result!r}")
    return result


def _integer(name: str, value: object) -> int:
    """Coerce an integer scalar (not bool) to a Python int, or raise DatasetError."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Integral):
        raise DatasetError(f"{name} must be an integer, got {type(value).__name__} {value!r}")
    return int(value)


def _text(name: str, value: object) -> str:
    """Check a non-empty, UTF-8-encodable string without NUL characters (stored in HDF5 attrs)."""
    if not isinstance(value, str):
        raise DatasetError(f"{name} must be a str, got {type(value).__name__} {value!r}")
    if not value:
        raise DatasetError(f"{name} must not be empty")
    if "\x00" in value:
        raise DatasetError(f"{name} {value!r} must not contain NUL characters")
    try:
        value.encode("utf-8")
    except UnicodeEncodeError as exc:
        raise DatasetError(f"{name} {value!r} is not encodable as UTF-8: {exc}") from None
    return value


def _float_array(name: str, value: object) -> np.ndarray:
    """Copy a real-valued array-like to a new float64 array, rejecting non-numeric dtypes."""
    try:
        arr = np.asarray(value)
    except Exception as exc:  # ragged lists and the like
        raise DatasetError(f"channel {name!r} is not an array: {exc}") from None
    if arr.dtype.kind not in "biuf":
        raise DatasetError(f"channel {name!r} has dtype {arr.dtype}, expected float64")
    return np.array(arr, dtype=np.float64, order="C", copy=True)


def _bool_array(name: str, value: object) -> np.ndarray:
    """Copy a boolean array-like (bool, or numbers that are all 0/1) to a new bool array."""
    try:
        arr = np.asarray(value)
    except Exception as exc:
        raise DatasetError(f"channel {name!r} is not an array: {exc}") from None
    if arr.dtype.kind == "b":
        return np.array(arr, dtype=np.bool_, order="C", copy=True)
    if arr.dtype.kind not in "iuf":
        raise DatasetError(f"channel {name!r} has dtype {arr.dtype}, expected bool")
    bad = ~((arr == 0) | (arr == 1))
    if np.any(bad):
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        raise DatasetError(
            f"channel {name!r} must be boolean (0/1), got {arr[index].item()!r} "
            f"at sample {index[0]}"
        )
    return np.array(arr != 0, dtype=np.bool_, order="C")


def _check_array(
    name: str, arr: object, shape: tuple[int, ...], dtype: type[np.generic]
) -> np.ndarray:
    """Check an array's type, dtype, shape and finiteness; name the channel and first bad sample."""
    if not isinstance(arr, np.ndarray):
        raise DatasetError(f"channel {name!r} is a {type(arr).__name__}, expected numpy.ndarray")
    if arr.dtype != np.dtype(dtype):
        raise DatasetError(f"channel {name!r} has dtype {arr.dtype}, expected {np.dtype(dtype)}")
    if arr.shape != shape:
        raise DatasetError(f"channel {name!r} has shape {arr.shape}, expected {shape}")
    if arr.dtype.kind == "f":
        bad = ~np.isfinite(arr)
        if np.any(bad):
            index = tuple(int(i) for i in np.argwhere(bad)[0])
            where = f"sample {index[0]}" + (f", column {index[1]}" if len(index) > 1 else "")
            raise DatasetError(
                f"channel {name!r} has non-finite value {float(arr[index])!r} at {where}"
            )
    return arr


def _freeze(arr: np.ndarray) -> np.ndarray:
    """Make an owned array read-only so that a frozen dataclass holding it is really immutable."""
    arr.setflags(write=False)
    return arr


def _arrays_identical(a: np.ndarray, b: np.ndarray) -> bool:
    """True when two arrays have the same dtype, shape and values."""
    return a.dtype == b.dtype and a.shape == b.shape and bool(np.array_equal(a, b))


# ----------------------------------------------------------------------------- dataclasses


@dataclass(frozen=True, eq=False, repr=False, kw_only=True)
class GroundTruth:
    """Simulator ground truth, kept apart from the arm channels: eraser–board contact, hand pose."""

    contact: np.ndarray
    """(n_samples,) bool: the eraser touches the board."""
    hand_position: np.ndarray
    """(n_samples, 3) float64 hand (eraser) position in the world frame, m."""
    operator_target: np.ndarray | None = None
    """Optional (n_samples, 3) float64: where the operator model wanted its hand, m."""
    operator_felt_force: np.ndarray | None = None
    """Optional (n_samples, 3) float64: the force the operator felt through the leader, N."""
    eraser_normal_force: np.ndarray | None = None
    """Optional (n_samples,) float64: net normal force between eraser and board, N."""
    felt_gap: np.ndarray | None = None
    """Optional (n_samples,) float64: the felt's lowest corner above the board (< 0 pressed), m."""

    def __post_init__(self) -> None:
        """Copy and coerce the arrays, validate them, then make them read-only."""
        object.__setattr__(self, "contact", _bool_array("contact", self.contact))
        object.__setattr__(self, "hand_position", _float_array("hand_position", self.hand_position))
        for name in OPTIONAL_GROUND_TRUTH_CHANNELS:
            if getattr(self, name) is not None:
                object.__setattr__(self, name, _float_array(name, getattr(self, name)))
        self.validate()
        for name in (*GROUND_TRUTH_CHANNELS, *OPTIONAL_GROUND_TRUTH_CHANNELS):
            if getattr(self, name) is not None:
                _freeze(getattr(self, name))

    @property
    def n_samples(self) -> int:
        """Number of samples in the ground-truth record."""
        return int(self.contact.shape[0]) if self.contact.ndim >= 1 else 0

    def present_optional(self) -> tuple[str, ...]:
        """Names of the optional channels this record holds."""
        return tuple(n for n in OPTIONAL_GROUND_TRUTH_CHANNELS if getattr(self, n) is not None)

    def validate(self, n_samples: int | None = None) -> None:
        """Check dtypes, shapes ((n,), (n, 3)) and finiteness; n defaults to len(contact)."""
        contact = self.contact
        if not isinstance(contact, np.ndarray) or contact.ndim != 1:
            shape = getattr(contact, "shape", None)
            want = "(n_samples,)" if n_samples is None else f"({n_samples},)"
            raise DatasetError(f"channel 'contact' has shape {shape}, expected {want}")
        n = contact.shape[0] if n_samples is None else n_samples
        _check_array("contact", contact, (n,), np.bool_)
        _check_array("hand_position", self.hand_position, (n, 3), np.float64)
        for name in self.present_optional():
            shape = (n, *OPTIONAL_GROUND_TRUTH_SHAPES[name])
            _check_array(name, getattr(self, name), shape, np.float64)

    def __eq__(self, other: object) -> bool:
        """Equal when every array is identical in dtype, shape and values."""
        if not isinstance(other, GroundTruth):
            return NotImplemented
        if self.present_optional() != other.present_optional():
            return False
        names = (*GROUND_TRUTH_CHANNELS, *self.present_optional())
        return all(_arrays_identical(getattr(self, n), getattr(other, n)) for n in names)

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        """Summarize without dumping the arrays."""
        return (
            f"GroundTruth(n_samples={self.n_samples}, "
            f"contact_fraction={float(np.mean(self.contact)) if self.n_samples else 0.0:.3f})"
        )


@dataclass(frozen=True, kw_only=True)
class EpisodeMeta:
    """Episode metadata: wiping-frequency label (Hz), board height (m), seed, phases, extras."""

    f_label_hz: float
    """Wiping frequency label of the demonstration, Hz (> 0)."""
    board_height_m: float
    """Height of the board surface, m."""
    seed: int
    """Seed that generated the episode (operator, noise); must fit in int64."""
    phases: Mapping[str, tuple[int, int]] = field(default_factory=dict)
    """Phase name ("approach", "press", "grasp", "wipe"...) -> [start, stop) sample indices."""
    extra: Mapping[str, ExtraValue] = field(default_factory=dict)
    """Free JSON-scalar metadata (operator parameters, software versions)."""

    def __post_init__(self) -> None:
        """Coerce and validate every field; store phases and extra as read-only mappings."""
        label = _real("f_label_hz", self.f_label_hz)
        if label <= 0.0:
            raise DatasetError(f"f_label_hz must be > 0, got {label!r}")
        object.__setattr__(self, "f_label_hz", label)
        object.__setattr__(self, "board_height_m", _real("board_height_m", self.board_height_m))
        seed = _integer("seed", self.seed)
        if not _INT64_MIN <= seed <= _INT64_MAX:
            raise DatasetError(f"seed must fit in int64, got {seed}")
        object.__setattr__(self, "seed", seed)
        object.__setattr__(self, "phases", MappingProxyType(self._coerce_phases(self.phases)))
        object.__setattr__(self, "extra", MappingProxyType(self._coerce_extra(self.extra)))

    @staticmethod
    def _coerce_phases(phases: object) -> dict[str, tuple[int, int]]:
        """Copy phases to a plain dict of (int, int), checking 0 <= start <= stop."""
        if not isinstance(phases, Mapping):
            raise DatasetError(f"phases must be a mapping, got {type(phases).__name__}")
        result: dict[str, tuple[int, int]] = {}
        for name, bounds in phases.items():
            _text("phase name", name)
            if isinstance(bounds, str | bytes) or not hasattr(bounds, "__len__"):
                raise DatasetError(f"phase {name!r} must be a (start, stop) pair, got {bounds!r}")
            if len(bounds) != 2:
                raise DatasetError(f"phase {name!r} must be a (start, stop) pair, got {bounds!r}")
            start = _integer(f"phase {name!r} start", bounds[0])
            stop = _integer(f"phase {name!r} stop", bounds[1])
            if not 0 <= start <= stop:
                raise DatasetError(
                    f"phase {name!r} is [{start}, {stop}), expected 0 <= start <= stop"
                )
            result[name] = (start, stop)
        return result

    @staticmethod
    def _coerce_extra(extra: object) -> dict[str, ExtraValue]:
        """Copy extra to a plain dict of JSON scalars (numpy scalars become Python ones)."""
        if not isinstance(extra, Mapping):
            raise DatasetError(f"extra must be a mapping, got {type(extra).__name__}")
        result: dict[str, ExtraValue] = {}
        for key, value in extra.items():
            _text("extra key", key)
            if isinstance(value, bool | np.bool_):
                result[key] = bool(value)
            elif isinstance(value, numbers.Integral):
                result[key] = int(value)
            elif isinstance(value, numbers.Real):
                result[key] = _real(f"extra[{key!r}]", value)
            elif isinstance(value, str):
                try:
                    value.encode("utf-8")
                except UnicodeEncodeError as exc:
                    raise DatasetError(f"extra[{key!r}] is not encodable as UTF-8: {exc}") from None
                result[key] = value
            else:
                raise DatasetError(
                    f"extra[{key!r}] must be str, int, float or bool, got {type(value).__name__}"
                )
        return result

    def validate(self, n_samples: int | None = None) -> None:
        """Re-check invariants; with n_samples, also check every phase's stop <= n_samples."""
        label = _real("f_label_hz", self.f_label_hz)
        if label <= 0.0:
            raise DatasetError(f"f_label_hz must be > 0, got {label!r}")
        _real("board_height_m", self.board_height_m)
        self._coerce_phases(self.phases)
        self._coerce_extra(self.extra)
        if n_samples is not None:
            for name, (start, stop) in self.phases.items():
                if stop > n_samples:
                    raise DatasetError(
                        f"phase {name!r} is [{start}, {stop}), beyond the episode's "
                        f"{n_samples} samples"
                    )

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict of the metadata (phases as [start, stop] lists)."""
        return {
            "f_label_hz": self.f_label_hz,
            "board_height_m": self.board_height_m,
            "seed": self.seed,
            "phases": {k: [a, b] for k, (a, b) in self.phases.items()},
            "extra": dict(self.extra),
        }


@dataclass(frozen=True, eq=False, repr=False, kw_only=True)
class Episode:
    """One demonstration at the control rate: leader/follower θ (rad), ω (rad/s), τ (N m)."""

    sample_rate_hz: float
    """Recording (control) rate, Hz; 500 Hz by default in this project."""
    joint_names: tuple[str, ...]
    """Names of the controlled joints, one per column of every arm channel."""
    leader_theta: np.ndarray
    """(n, n_joints) leader encoder angle, rad."""
    leader_omega: np.ndarray
    """(n, n_joints) leader angular velocity (pseudo-derivative), rad/s."""
    leader_tau: np.ndarray
    """(n, n_joints) leader torque (reaction-force-observer estimate), N m."""
    follower_theta: np.ndarray
    """(n, n_joints) follower encoder angle, rad."""
    follower_omega: np.ndarray
    """(n, n_joints) follower angular velocity (pseudo-derivative), rad/s."""
    follower_tau: np.ndarray
    """(n, n_joints) follower torque (reaction-force-observer estimate), N m."""
    ground_truth: GroundTruth | None
    """Simulator ground truth (contact, hand position), never a model input; None for an
    episode recorded on real arms, where there is none."""
    meta: EpisodeMeta
    """Label, board height, seed, phases and free metadata."""

    def __post_init__(self) -> None:
        """Copy and coerce arrays, validate everything, then make the arrays read-only."""
        rate = _real("sample_rate_hz", self.sample_rate_hz)
        object.__setattr__(self, "sample_rate_hz", rate)
        names = self.joint_names
        if isinstance(names, str) or not hasattr(names, "__iter__"):
            raise DatasetError(f"joint_names must be a sequence of str, got {names!r}")
        object.__setattr__(self, "joint_names", tuple(names))
        for name in ARM_CHANNELS:
            object.__setattr__(self, name, _float_array(name, getattr(self, name)))
        if self.ground_truth is not None and not isinstance(self.ground_truth, GroundTruth):
            raise DatasetError(
                "ground_truth must be a GroundTruth or None, got "
                f"{type(self.ground_truth).__name__}"
            )
        if not isinstance(self.meta, EpisodeMeta):
            raise DatasetError(f"meta must be an EpisodeMeta, got {type(self.meta).__name__}")
        self.validate()
        for name in ARM_CHANNELS:
            _freeze(getattr(self, name))

    def validate(self) -> None:
        """Check every invariant (shapes, dtypes, finiteness, phases); DatasetError if broken."""
        rate = _real("sample_rate_hz", self.sample_rate_hz)
        if rate <= 0.0:
            raise DatasetError(f"sample_rate_hz must be > 0, got {rate!r}")
        if not isinstance(self.joint_names, tuple) or not self.joint_names:
            raise DatasetError(f"joint_names must be a non-empty tuple, got {self.joint_names!r}")
        for joint in self.joint_names:
            _text("joint name", joint)
        if len(set(self.joint_names)) != len(self.joint_names):
            raise DatasetError(f"joint_names must be unique, got {self.joint_names!r}")
        first = self.leader_theta
        if not isinstance(first, np.ndarray) or first.ndim != 2:
            shape = getattr(first, "shape", None)
            raise DatasetError(
                f"channel 'leader_theta' has shape {shape}, expected (n_samples, {self.n_joints})"
            )
        n = int(first.shape[0])
        if n < 1:
            raise DatasetError("episode has no samples (channel 'leader_theta' is empty)")
        for name in ARM_CHANNELS:
            _check_array(name, getattr(self, name), (n, self.n_joints), np.float64)
        if self.ground_truth is not None:
            self.ground_truth.validate(n)
        self.meta.validate(n)

    # ------------------------------------------------------------------ accessors

    @property
    def n_samples(self) -> int:
        """Number of samples (rows) in every channel."""
        return int(self.leader_theta.shape[0])

    @property
    def n_joints(self) -> int:
        """Number of controlled joints (columns) in every arm channel."""
        return len(self.joint_names)

    @property
    def duration_s(self) -> float:
        """Recorded duration, s: n_samples sample periods of 1/sample_rate_hz each."""
        return self.n_samples / self.sample_rate_hz

    @property
    def time_s(self) -> np.ndarray:
        """Sample times from 0, s: arange(n_samples) / sample_rate_hz (a new array)."""
        return np.arange(self.n_samples, dtype=np.float64) / self.sample_rate_hz

    def arm(self, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(theta rad, omega rad/s, tau N m) of the "leader" or "follower" arm, read-only views."""
        if name not in ARMS:
            raise ValueError(f"arm must be one of {ARMS}, got {name!r}")
        return (
            getattr(self, f"{name}_theta"),
            getattr(self, f"{name}_omega"),
            getattr(self, f"{name}_tau"),
        )

    def channel(self, name: str) -> np.ndarray:
        """Array of any arm or ground-truth channel by name (see CHANNEL_UNITS for units)."""
        if name in ARM_CHANNELS:
            return getattr(self, name)
        if name in (*GROUND_TRUTH_CHANNELS, *OPTIONAL_GROUND_TRUTH_CHANNELS):
            value = None if self.ground_truth is None else getattr(self.ground_truth, name)
            if value is None:
                raise DatasetError(f"this episode has no ground-truth channel {name!r}")
            return value
        raise ValueError(f"unknown channel {name!r}; expected one of {tuple(CHANNEL_UNITS)}")

    @property
    def has_ground_truth(self) -> bool:
        """Recorded in the simulator (True) or on real arms, without ground truth (False)."""
        return self.ground_truth is not None

    def phase(self, name: str) -> slice:
        """Sample slice [start, stop) of a named phase, for indexing the channel arrays."""
        try:
            start, stop = self.meta.phases[name]
        except KeyError:
            raise KeyError(
                f"episode has no phase {name!r}; it has {tuple(self.meta.phases)}"
            ) from None
        return slice(start, stop)

    def replace(self, **changes: Any) -> Episode:
        """New validated Episode with some fields changed (dataclasses.replace)."""
        return dataclasses.replace(self, **changes)

    # ------------------------------------------------------------------ dunder

    def __eq__(self, other: object) -> bool:
        """Equal when every array is identical (dtype, shape, values) and all metadata is equal."""
        if not isinstance(other, Episode):
            return NotImplemented
        return (
            self.sample_rate_hz == other.sample_rate_hz
            and self.joint_names == other.joint_names
            and all(_arrays_identical(getattr(self, n), getattr(other, n)) for n in ARM_CHANNELS)
            and self.ground_truth == other.ground_truth
            and self.meta == other.meta
        )

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        """Summarize without dumping the arrays."""
        return (
            f"Episode(n_samples={self.n_samples}, joints={self.joint_names}, "
            f"sample_rate_hz={self.sample_rate_hz}, f_label_hz={self.meta.f_label_hz}, "
            f"board_height_m={self.meta.board_height_m}, seed={self.meta.seed}, "
            f"phases={dict(self.meta.phases)})"
        )
