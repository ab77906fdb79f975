"""On-disk demonstration format: one self-describing, versioned, checksummed HDF5 file per episode.

Why HDF5 (h5py)
    Typed n-d arrays with per-dataset attributes (units), readable from any language and by
    ``h5dump``/HDFView without vfil; chunked storage with the ``fletcher32`` checksum filter so a
    flipped byte in the data is detected on read; optional gzip; no pickle anywhere (only numeric
    arrays and fixed-length UTF-8 strings are written, so loading runs no code from the file).

Episode file layout (``schema = "vfil.episode"``, ``schema_version = 1``)
    Root attributes: ``schema``, ``schema_version`` (int64), ``sample_rate_hz`` (float64),
    ``joint_names`` (1-D UTF-8 strings), ``f_label_hz``, ``board_height_m`` (float64), ``seed``
    (int64), ``phases`` (JSON ``{name: [start, stop]}``), ``extra`` (JSON ``{key: scalar}``),
    ``content_sha256`` (see :func:`episode_digest`) and ``writer`` (informational).
    Datasets ``/leader_theta`` ... ``/follower_tau`` ((n, n_joints) float64) and
    ``/ground_truth/contact`` ((n,) uint8 0/1) and ``/ground_truth/hand_position`` ((n, 3) float64),
    or, for an episode recorded on real arms, no ``/ground_truth`` group and the root attribute
    ``ground_truth = "none"`` (a simulated file that loses its group fails its digest, which
    covers the ground-truth arrays),
    each channel with a ``units`` and a ``dims`` attribute, chunked along time,
    fletcher32-checksummed.

Integrity, in layers
    1. fletcher32 on every data chunk (checked by HDF5 before decompression);
    2. the file is written in the HDF5 1.10 format (``libver=("v110", "v110")``, readable by
       HDF5 >= 1.10), whose superblock, object headers, B-trees, heaps and chunk indexes carry
       their own checksums, and every string attribute is fixed-length (stored inline in the
       checksummed object header, not in the unchecksummed global heap);
    3. ``content_sha256``: a SHA-256 over a canonical serialization of every field the loader
       returns, verified after loading, so that no damage or edit can silently change the
       returned Episode (a flip in an unused byte is harmless and loads identically).
    Every failure is a :class:`~vfil.data.episode.DatasetError` subclass naming the file; a
    damaged file gives :class:`~vfil.data.episode.CorruptFileError`, never a raw h5py error.
    (Checked by the tests: flipping any single byte of a small file gives CorruptFileError or, for
    the ~10 % of bytes HDF5 leaves unused, an identical Episode; every truncation is corrupt.)

Writes
    Through the one atomic writer :mod:`vfil.atomic` (temporary file beside, fsync, rename).
    Since a file is never modified after the rename, HDF5 file locking is not used.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Literal

import h5py
import numpy as np

from vfil.atomic import write_atomically

from .episode import (
    ARM_CHANNELS,
    CHANNEL_UNITS,
    OPTIONAL_GROUND_TRUTH_CHANNELS,
    OPTIONAL_GROUND_TRUTH_SHAPES,
    CorruptFileError,
    DatasetError,
    Episode,
    EpisodeMeta,
    GroundTruth,
    MissingChannelError,
    MissingFileError,
    SchemaVersionError,
)

__all__ = [
    "SCHEMA",
    "SCHEMA_VERSION",
    "Compression",
    "check_compression",
    "episode_digest",
    "load_episode",
    "save_episode",
    "sha256_file",
]

SCHEMA: str = "vfil.episode"
"""Value of the root ``schema`` attribute of every episode file."""

SCHEMA_VERSION: int = 1
"""Episode file schema version this code writes and reads."""

Compression = Literal["gzip"] | None
"""Optional compression of the datasets (gzip level 4 with byte shuffle), or None."""

_LIBVER = ("v110", "v110")
_CHUNK_ROWS = 4096  # 4096 samples x 7 joints x 8 B = 229 kB chunks (8.2 s at 500 Hz)
_GT_GROUP = "ground_truth"
_NO_GROUND_TRUTH = "none"
"""Value of the root ``ground_truth`` attribute of an episode recorded without ground truth
(on real arms); a file without the attribute must hold the ``/ground_truth`` group."""
_DIMS = {
    "arm": "sample,joint",
    "contact": "sample",
    "hand_position": "sample,xyz",
    "operator_target": "sample,xyz",
    "operator_felt_force": "sample,xyz",
    "eraser_normal_force": "sample",
    "felt_gap": "sample",
}


# ============================================================================ content digest


def episode_digest(episode: Episode) -> str:
    """SHA-256 hex of a canonical serialization of every Episode field (the ``content_sha256``).

    Header JSON (sorted keys, compact, ASCII, floats as shortest repr) of schema, version, rate,
    joint names, n_samples and metadata, length-prefixed; then per channel in fixed order its
    name, shape and C-order little-endian bytes (float64; contact as uint8 0/1).
    """
    header = {
        "schema": SCHEMA,
        "schema_version": SCHEMA_VERSION,
        "sample_rate_hz": episode.sample_rate_hz,
        "joint_names": list(episode.joint_names),
        "n_samples": episode.n_samples,
        "meta": episode.meta.to_dict(),
    }
    blob = json.dumps(
        header, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False
    ).encode("ascii")
    h = hashlib.sha256()
    h.update(len(blob).to_bytes(8, "little"))
    h.update(blob)
    for name, arr in _canonical_arrays(episode):
        h.update(name.encode("ascii") + b"\x00")
        h.update(json.dumps(list(arr.shape)).encode("ascii") + b"\x00")
        h.update(arr.tobytes(order="C"))
    return h.hexdigest()


def _canonical_arrays(episode: Episode) -> list[tuple[str, np.ndarray]]:
    """Every channel as stored on disk: little-endian float64, contact as uint8."""
    arrays = [(name, np.ascontiguousarray(getattr(episode, name), "<f8")) for name in ARM_CHANNELS]
    gt = episode.ground_truth
    if gt is None:
        return arrays
    arrays.append(("contact", np.ascontiguousarray(gt.contact, "|u1")))
    arrays.append(("hand_position", np.ascontiguousarray(gt.hand_position, "<f8")))
    for name in gt.present_optional():  # absent optional channels change no digest
        arrays.append((name, np.ascontiguousarray(getattr(gt, name), "<f8")))
    return arrays


# ============================================================================ file digest


def sha256_file(path: Path) -> tuple[str, int]:
    """(SHA-256 hex, size in bytes) of a file's contents."""
    with open(path, "rb") as fh:
        digest = hashlib.file_digest(fh, "sha256").hexdigest()
        size = fh.tell()
    return digest, size


# ============================================================================ episode write


def _str_attr(attrs: h5py.AttributeManager, name: str, value: str) -> None:
    """Store a fixed-length UTF-8 string attribute (inline in the checksummed object header)."""
    data = value.encode("utf-8")
    length = max(len(data), 1)
    attrs.create(name, np.array(data, dtype=f"S{length}"), dtype=h5py.string_dtype("utf-8", length))


def _str_array_attr(attrs: h5py.AttributeManager, name: str, values: tuple[str, ...]) -> None:
    """Store a 1-D array of fixed-length UTF-8 strings as an attribute."""
    data = [v.encode("utf-8") for v in values]
    length = max(1, *(len(d) for d in data))
    attrs.create(name, np.array(data, dtype=f"S{length}"), dtype=h5py.string_dtype("utf-8", length))


def _json(value: object) -> str:
    """Compact JSON (UTF-8 kept readable); NaN/inf are refused."""
    return json.dumps(value, ensure_ascii=False, allow_nan=False, separators=(",", ":"))


def _write_dataset(
    parent: h5py.Group, name: str, data: np.ndarray, units: str, dims: str, compression: Compression
) -> None:
    """Create one chunked, fletcher32-checksummed dataset with units and dims attributes."""
    chunks = (min(data.shape[0], _CHUNK_ROWS), *data.shape[1:])
    ds = parent.create_dataset(
        name,
        data=data,
        dtype=data.dtype,
        chunks=chunks,
        fletcher32=True,
        compression=compression,
        compression_opts=4 if compression == "gzip" else None,
        shuffle=compression is not None,
    )
    _str_attr(ds.attrs, "units", units)
    _str_attr(ds.attrs, "dims", dims)


def _write_h5(path: Path, episode: Episode, compression: Compression) -> None:
    """Write an episode to a new HDF5 file at path (not atomic by itself).

    The file is built in memory and written with plain file I/O: a full disk then raises
    ``OSError`` (ENOSPC) here, where libhdf5 writing to disk itself crashes the interpreter.
    """
    image = io.BytesIO()
    _write_h5_to(image, episode, compression)
    with open(path, "wb") as fh:
        fh.write(image.getbuffer())


def _write_h5_to(target: io.BytesIO, episode: Episode, compression: Compression) -> None:
    """Writes the HDF5 file of an episode into ``target``."""
    # No HDF5 file locks: a file is private until renamed into place and immutable after, and
    # locks fail on filesystems without lock support (NFS).
    with h5py.File(target, "w", libver=_LIBVER, locking=False) as f:
        a = f.attrs
        _str_attr(a, "schema", SCHEMA)
        a.create("schema_version", np.int64(SCHEMA_VERSION))
        a.create("sample_rate_hz", np.float64(episode.sample_rate_hz))
        _str_array_attr(a, "joint_names", episode.joint_names)
        meta = episode.meta
        a.create("f_label_hz", np.float64(meta.f_label_hz))
        a.create("board_height_m", np.float64(meta.board_height_m))
        a.create("seed", np.int64(meta.seed))
        _str_attr(a, "phases", _json({k: [s, e] for k, (s, e) in meta.phases.items()}))
        _str_attr(a, "extra", _json(dict(meta.extra)))
        if episode.ground_truth is None:
            _str_attr(a, _GT_GROUP, _NO_GROUND_TRUTH)
        _str_attr(a, "content_sha256", episode_digest(episode))
        _str_attr(
            a,
            "writer",
            f"vfil.data.storage (h5py {h5py.__version__}, HDF5 {h5py.version.hdf5_version})",
        )
        arrays = dict(_canonical_arrays(episode))
        for name in ARM_CHANNELS:
            _write_dataset(f, name, arrays[name], CHANNEL_UNITS[name], _DIMS["arm"], compression)
        if episode.ground_truth is not None:
            gt = f.create_group(_GT_GROUP)
            for name in ("contact", "hand_position", *episode.ground_truth.present_optional()):
                _write_dataset(
                    gt, name, arrays[name], CHANNEL_UNITS[name], _DIMS[name], compression
                )
        f.flush()


def check_compression(compression: object) -> Compression:
    """Accept only the supported compression settings."""
    if compression not in ("gzip", None):
        raise ValueError(f"compression must be 'gzip' or None, got {compression!r}")
    return compression  # type: ignore[return-value]


def save_episode(
    path: str | os.PathLike[str], episode: Episode, *, compression: Compression = "gzip"
) -> Path:
    """Atomically write an episode to one HDF5 file; an old file is replaced only on success."""
    compression = check_compression(compression)
    if not isinstance(episode, Episode):
        raise DatasetError(f"expected an Episode, got {type(episode).__name__}", path)
    try:
        episode.validate()  # also catches instances altered behind the frozen dataclass
    except DatasetError as err:
        raise err.at(path) from None
    p = Path(path)
    write_atomically(p, lambda tmp: _write_h5(tmp, episode, compression))
    return p


# ============================================================================ episode read


def _describe(exc: BaseException) -> str:
    """Short 'Type: message' text of an underlying exception, for error messages."""
    text = str(exc).strip() or "(no message)"
    return f"{type(exc).__name__}: {text}"


@contextlib.contextmanager
def _guard(what: str) -> Iterator[None]:
    """Turn any non-DatasetError raised by h5py while reading `what` into CorruptFileError."""
    try:
        yield
    except DatasetError:
        raise
    except Exception as exc:
        text = str(exc).lower()
        if "metadata checksum" in text:
            problem = "metadata checksum mismatch"
        elif "fletcher32" in text or "checksum" in text or "filter returned failure" in text:
            # HDF5 verifies fletcher32 first when reading a chunk, so a failing filter pipeline
            # on a dataset read means the stored chunk no longer matches its checksum.
            problem = "data checksum (fletcher32) mismatch"
        else:
            problem = "error"
        raise CorruptFileError(f"{problem} reading {what}: {_describe(exc)}") from exc


def _attr(obj: h5py.HLObject, name: str, where: str = "root") -> Any:
    """Read one attribute: MissingChannelError if absent, CorruptFileError if unreadable."""
    with _guard(f"{where} attribute {name!r}"):
        if name not in obj.attrs:
            raise MissingChannelError(f"missing {where} attribute {name!r}")
        return obj.attrs[name]


def _scalar(value: Any) -> Any:
    """Unwrap a 0-d (or single-element 1-D) numpy attribute value."""
    if isinstance(value, np.ndarray) and value.size == 1 and value.ndim <= 1:
        return value.reshape(())[()]
    return value


def _attr_str(obj: h5py.HLObject, name: str, where: str = "root") -> str:
    """Read a string attribute (fixed-length or variable-length), decoded from UTF-8."""
    value = _scalar(_attr(obj, name, where))
    if isinstance(value, bytes):  # includes np.bytes_
        try:
            return value.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise CorruptFileError(f"{where} attribute {name!r} is not valid UTF-8: {exc}") from exc
    if isinstance(value, str):
        return str(value)
    raise DatasetError(
        f"{where} attribute {name!r} has type {type(value).__name__}, expected a string"
    )


def _attr_int(obj: h5py.HLObject, name: str) -> int:
    """Read an integer root attribute."""
    value = _scalar(_attr(obj, name))
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
        raise DatasetError(f"root attribute {name!r} is {value!r}, expected an integer")
    return int(value)


def _attr_float(obj: h5py.HLObject, name: str) -> float:
    """Read a real-valued root attribute as a Python float."""
    value = _scalar(_attr(obj, name))
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | float | np.number):
        raise DatasetError(f"root attribute {name!r} is {value!r}, expected a number")
    if isinstance(value, complex | np.complexfloating):
        raise DatasetError(f"root attribute {name!r} is {value!r}, expected a real number")
    return float(value)


def _attr_json(obj: h5py.HLObject, name: str) -> Any:
    """Read a JSON-encoded string root attribute."""
    text = _attr_str(obj, name)
    try:
        return json.loads(text)
    except ValueError as exc:
        raise CorruptFileError(f"root attribute {name!r} is not valid JSON: {exc}") from exc


def _joint_names(f: h5py.File) -> tuple[str, ...]:
    """Read the joint_names attribute as a tuple of str."""
    value = _attr(f, "joint_names")
    if not isinstance(value, np.ndarray) or value.ndim != 1:
        raise DatasetError(f"root attribute 'joint_names' is {value!r}, expected 1-D strings")
    names: list[str] = []
    for item in value.tolist():
        if isinstance(item, bytes):
            try:
                item = item.decode("utf-8")
            except UnicodeDecodeError as exc:
                raise CorruptFileError(f"joint name {item!r} is not valid UTF-8: {exc}") from exc
        if not isinstance(item, str):
            raise DatasetError(f"root attribute 'joint_names' holds {item!r}, expected strings")
        names.append(item)
    return tuple(names)


def _dataset(f: h5py.File, name: str, location: str) -> h5py.Dataset:
    """Open a channel's dataset: MissingChannelError if absent, CorruptFileError if damaged."""
    obj: h5py.HLObject = f
    with _guard(f"channel {name!r}"):
        for part in location.split("/"):
            # Test the link itself: Group.get() would also report a damaged object as absent.
            if not isinstance(obj, h5py.Group) or not obj.id.links.exists(part.encode()):
                raise MissingChannelError(f"missing channel {name!r} (dataset '/{location}')")
            obj = obj[part]
    if not isinstance(obj, h5py.Dataset):
        raise DatasetError(f"'/{location}' (channel {name!r}) is not a dataset")
    return obj


def _read_channel(
    f: h5py.File, name: str, location: str, shape: tuple[int, ...], kinds: str
) -> np.ndarray:
    """Check a channel's dtype and shape from its header, then read (and checksum) its data."""
    ds = _dataset(f, name, location)
    with _guard(f"channel {name!r}"):
        dtype, actual = ds.dtype, ds.shape
    if dtype.kind not in kinds or (dtype.kind == "f" and dtype.itemsize != 8):
        expected = "float64" if "f" in kinds else "uint8 0/1 or bool"
        raise DatasetError(f"channel {name!r} has dtype {dtype}, expected {expected}")
    if actual != shape:
        raise DatasetError(f"channel {name!r} has shape {actual}, expected {shape}")
    with _guard(f"channel {name!r}"):
        return np.asarray(ds[()])


def _read_episode(f: h5py.File) -> Episode:
    """Validate schema and read every field from an open file (errors carry no file name yet)."""
    try:
        schema = _attr_str(f, "schema")
    except MissingChannelError:
        raise SchemaVersionError(
            f"missing root attribute 'schema' (not a {SCHEMA!r} file)"
        ) from None
    if schema != SCHEMA:
        raise SchemaVersionError(f"schema is {schema!r}, expected {SCHEMA!r}")
    version = _attr_int(f, "schema_version")
    if version != SCHEMA_VERSION:
        newer = " (written by a newer vfil; upgrade)" if version > SCHEMA_VERSION else ""
        raise SchemaVersionError(
            f"schema_version {version} found, this vfil supports {SCHEMA_VERSION}{newer}"
        )
    rate = _attr_float(f, "sample_rate_hz")
    joint_names = _joint_names(f)
    phases = _attr_json(f, "phases")
    extra = _attr_json(f, "extra")
    if not isinstance(phases, dict) or not isinstance(extra, dict):
        raise DatasetError("root attributes 'phases' and 'extra' must be JSON objects")
    meta = EpisodeMeta(
        f_label_hz=_attr_float(f, "f_label_hz"),
        board_height_m=_attr_float(f, "board_height_m"),
        seed=_attr_int(f, "seed"),
        phases=phases,
        extra=extra,
    )
    stored_digest = _attr_str(f, "content_sha256")

    first = _dataset(f, "leader_theta", "leader_theta")
    with _guard("channel 'leader_theta'"):
        first_shape = first.shape
    n = first_shape[0] if len(first_shape) >= 1 else 0
    arm_shape = (n, len(joint_names))
    arrays = {name: _read_channel(f, name, name, arm_shape, "f") for name in ARM_CHANNELS}
    with _guard("root attribute 'ground_truth'"):
        marked = _GT_GROUP in f.attrs
    if marked:
        marker = _attr_str(f, _GT_GROUP)
        if marker != _NO_GROUND_TRUTH:
            raise DatasetError(
                f"root attribute 'ground_truth' is {marker!r}, expected {_NO_GROUND_TRUTH!r}"
            )
        with _guard("group 'ground_truth'"):
            if f.id.links.exists(_GT_GROUP.encode()):
                raise CorruptFileError(
                    "the file says it holds no ground truth but has a 'ground_truth' group"
                )
        episode = Episode(
            sample_rate_hz=rate, joint_names=joint_names, ground_truth=None, meta=meta, **arrays
        )
        return _verified(episode, stored_digest)
    contact = _read_channel(f, "contact", f"{_GT_GROUP}/contact", (n,), "biu")
    hand = _read_channel(f, "hand_position", f"{_GT_GROUP}/hand_position", (n, 3), "f")
    optional = {}
    with _guard("group 'ground_truth'"):
        gt_group = f[_GT_GROUP]  # keep a reference: its id closes with the Group object
    for name in OPTIONAL_GROUND_TRUTH_CHANNELS:
        with _guard(f"channel {name!r}"):
            present = gt_group.id.links.exists(name.encode())
        if present:
            shape = (n, *OPTIONAL_GROUND_TRUTH_SHAPES[name])
            optional[name] = _read_channel(f, name, f"{_GT_GROUP}/{name}", shape, "f")
    episode = Episode(
        sample_rate_hz=rate,
        joint_names=joint_names,
        ground_truth=GroundTruth(contact=contact, hand_position=hand, **optional),
        meta=meta,
        **arrays,
    )
    return _verified(episode, stored_digest)


def _verified(episode: Episode, stored_digest: str) -> Episode:
    """The episode read, if its contents hash to the digest the file records."""
    actual_digest = episode_digest(episode)
    if actual_digest != stored_digest:
        raise CorruptFileError(
            f"content digest mismatch: file records content_sha256 {stored_digest!r}, its "
            f"contents hash to {actual_digest!r} (altered after writing)"
        )
    return episode


def load_episode(path: str | os.PathLike[str]) -> Episode:
    """Load and fully validate one episode file; any problem is a DatasetError naming the file."""
    p = Path(path)
    if not p.exists():
        raise MissingFileError("file does not exist", p)
    if not p.is_file():
        raise DatasetError("not a regular file", p)
    try:
        f = h5py.File(p, "r", locking=False)
    except Exception as exc:
        raise CorruptFileError(f"not a readable HDF5 file ({_describe(exc)})", p) from exc
    try:
        return _read_episode(f)
    except DatasetError as err:
        raise err.at(p) from err.__cause__
    finally:
        with contextlib.suppress(Exception):
            f.close()
