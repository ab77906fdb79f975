"""LeRobotDataset v3.0 directories: export a vfil dataset, and import one back.

Layout (checked against LeRobot's own source, ``lerobot.datasets.utils`` and
``lerobot.datasets.lerobot_dataset`` of release v0.4.4 — the last release for Python 3.11 —
and of v0.6.1, whose v3.0 layout is the same)::

    DIR/meta/info.json                                 codebase_version "v3.0", fps, features, paths
    DIR/meta/stats.json                                per feature: min max mean std count q01 … q99
    DIR/meta/tasks.parquet                             pandas frame: index = task text, task_index
    DIR/meta/episodes/chunk-000/file-000.parquet       one row per episode (lengths, file indices,
                                                       dataset_from/to_index, stats/…, our labels)
    DIR/data/chunk-{chunk:03d}/file-{file:03d}.parquet frames of many episodes, ≤ 100 MB a file

Frames carry ``observation.state`` (21: follower θ ω τ), ``action`` (21: leader θ ω τ),
``observation.f_label_hz`` (the F2FL's label input), LeRobot's ``timestamp`` (float32, s),
``frame_index``, ``episode_index``, ``index`` and ``task_index``; the recorded view adds the
simulator's ground truth (``ground_truth.contact``, ``ground_truth.hand_position`` and the
optional channels). Values are float64, so nothing is rounded (LeRobot's own recordings use
float32; its loader casts to the declared dtype). Each episode row holds ``f_label_hz``,
``board_height_m``, ``seed`` and, for the recorded view, the phases and free metadata as JSON,
so that :func:`import_lerobot` rebuilds every :class:`~vfil.data.Episode` exactly.
``info.json`` has a ``vfil`` section (view, joint names, rates, the dataset's manifest extra).

The directory is written beside its destination and renamed into place; an existing
destination is replaced only if it is itself a LeRobot directory (has ``meta/info.json``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from vfil.atomic import replace_directory
from vfil.data import (
    DatasetError,
    Episode,
    EpisodeMeta,
    GroundTruth,
    open_dataset,
    save_dataset,
)
from vfil.data.normalization import NormalizationConfig

from .views import VIEWS, ExportEpisode, action_names, export_episodes, state_names

__all__ = [
    "CHUNKS_SIZE",
    "DATA_FILES_SIZE_IN_MB",
    "LEROBOT_CODEBASE_VERSION",
    "VIEWS",
    "export_lerobot",
    "import_lerobot",
    "read_lerobot_episodes",
]

LEROBOT_CODEBASE_VERSION = "v3.0"
"""The ``codebase_version`` this module writes and reads."""
CHUNKS_SIZE = 1000
"""Files per chunk directory (LeRobot's DEFAULT_CHUNK_SIZE)."""
DATA_FILES_SIZE_IN_MB = 100
"""Largest data file before a new one is started, MB (LeRobot's DEFAULT_DATA_FILE_SIZE_IN_MB)."""
VIDEO_FILES_SIZE_IN_MB = 200
"""LeRobot's default for video files (no videos are written; kept for the info.json key)."""
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
TASKS_PATH = "meta/tasks.parquet"
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
"""Quantiles in stats.json (LeRobot's DEFAULT_QUANTILES), keys q01 q10 q50 q90 q99."""
ROBOT_TYPE = "crane_x7_bilateral_sim"
VFIL_FORMAT = 1
"""Version of the ``vfil`` section of info.json."""

_DEFAULT_FEATURES = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}
_GT_NAMES = {
    "ground_truth.contact": None,
    "ground_truth.hand_position": ["x", "y", "z"],
    "ground_truth.operator_target": ["x", "y", "z"],
    "ground_truth.operator_felt_force": ["x", "y", "z"],
    "ground_truth.eraser_normal_force": None,
    "ground_truth.felt_gap": None,
}


def task_text(f_label_hz: float) -> str:
    """The natural-language task of a demonstration at one label."""
    return f"Wipe the whiteboard with the eraser, back and forth at {f_label_hz:g} Hz"


# ----------------------------------------------------------------------------------- export


def _frame_features(episodes: Sequence[ExportEpisode], joint_names: Sequence[str]) -> dict:
    """The info.json features of these episodes (ours, then LeRobot's defaults)."""
    features: dict[str, dict[str, Any]] = {
        "observation.state": {
            "dtype": "float64",
            "shape": [21],
            "names": state_names(joint_names),
        },
        "action": {"dtype": "float64", "shape": [21], "names": action_names(joint_names)},
        "observation.f_label_hz": {"dtype": "float64", "shape": [1], "names": None},
    }
    for name, values in episodes[0].frames.items():
        if name not in _GT_NAMES:
            raise ValueError(f"unknown frame column {name!r}")
        dtype = "bool" if values.dtype == np.bool_ else "float64"
        shape = [1] if values.ndim == 1 else [int(values.shape[1])]
        features[name] = {"dtype": dtype, "shape": shape, "names": _GT_NAMES[name]}
    features.update(json.loads(json.dumps(_DEFAULT_FEATURES)))
    return features


def _column(values: np.ndarray, dtype: str) -> pa.Array:
    """A parquet column: a scalar column for shape (1,), a fixed-size list for (k,)."""
    arrow_type = {"float64": pa.float64(), "float32": pa.float32(), "int64": pa.int64()}.get(
        dtype, pa.bool_()
    )
    if values.ndim == 1:
        return pa.array(values, type=arrow_type)
    flat = pa.array(np.ascontiguousarray(values).reshape(-1), type=arrow_type)
    return pa.FixedSizeListArray.from_arrays(flat, int(values.shape[1]))


def _frames(
    ep: ExportEpisode, episode_index: int, start: int, task_index: int, fps: int, features: dict
) -> dict[str, np.ndarray]:
    """Every per-frame column of one episode, as numpy arrays (in feature order)."""
    n = ep.length
    k = np.arange(n, dtype=np.int64)
    columns: dict[str, np.ndarray] = {
        "observation.state": ep.state,
        "action": ep.action,
        "observation.f_label_hz": np.full(n, ep.f_label_hz),
    }
    for name, values in ep.frames.items():
        columns[name] = np.asarray(values)
    columns["timestamp"] = (k / fps).astype(np.float32)
    columns["frame_index"] = k
    columns["episode_index"] = np.full(n, episode_index, dtype=np.int64)
    columns["index"] = k + start
    columns["task_index"] = np.full(n, task_index, dtype=np.int64)
    missing = set(features) ^ set(columns)
    if missing:
        raise ValueError(f"episode {episode_index}: columns {sorted(missing)} differ from features")
    return columns


def _stats(values: np.ndarray) -> dict[str, np.ndarray]:
    """LeRobot's per-feature statistics over the frames (axis 0), as float64 arrays."""
    x = np.asarray(values, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    out = {
        "min": x.min(axis=0),
        "max": x.max(axis=0),
        "mean": x.mean(axis=0),
        "std": x.std(axis=0),
        "count": np.array([x.shape[0]], dtype=np.int64),
    }
    for q in QUANTILES:
        out[f"q{round(q * 100):02d}"] = np.quantile(x, q, axis=0)
    return out


def _table(columns: Mapping[str, np.ndarray], features: Mapping[str, dict]) -> pa.Table:
    """One parquet table of frames with the features' dtypes and shapes."""
    arrays = [_column(columns[name], features[name]["dtype"]) for name in features]
    return pa.Table.from_arrays(arrays, names=list(features))


def _tasks_table(tasks: Sequence[str]) -> pa.Table:
    """meta/tasks.parquet as pandas writes ``DataFrame({"task_index": …}, index=tasks)``."""
    table = pa.table(
        {
            "task_index": pa.array(range(len(tasks)), type=pa.int64()),
            "__index_level_0__": pa.array(list(tasks), type=pa.string()),
        }
    )
    pandas_meta = {
        "index_columns": ["__index_level_0__"],
        "column_indexes": [
            {
                "name": None,
                "field_name": None,
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": {"encoding": "UTF-8"},
            }
        ],
        "columns": [
            {
                "name": "task_index",
                "field_name": "task_index",
                "pandas_type": "int64",
                "numpy_type": "int64",
                "metadata": None,
            },
            {
                "name": None,
                "field_name": "__index_level_0__",
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": None,
            },
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.0",
    }
    return table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})


def _list_column(rows: Sequence[np.ndarray]) -> pa.Array:
    """A list<float64> or list<int64> column of per-episode stat vectors."""
    kind = pa.int64() if rows[0].dtype.kind in "iu" else pa.float64()
    return pa.array([r.tolist() for r in rows], type=pa.list_(kind))


def _write_parquet(table: pa.Table, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path, compression="zstd")


def _integer_fps(rate_hz: float, what: str) -> int:
    fps = round(rate_hz)
    if fps < 1 or abs(fps - rate_hz) > 1e-9 * rate_hz:
        raise ValueError(f"{what} is {rate_hz} Hz; LeRobot's fps must be a whole number of Hz")
    return fps


def _write_directory(
    root: Path,
    episodes: Sequence[ExportEpisode],
    fps: int,
    vfil_info: dict[str, Any],
    joint_names: Sequence[str],
    file_size_mb: float,
) -> None:
    """Writes the whole LeRobot layout into ``root`` (a fresh directory)."""
    features = _frame_features(episodes, joint_names)
    tasks: list[str] = []
    rows: list[dict[str, Any]] = []
    episode_stats: list[dict[str, dict[str, np.ndarray]]] = []
    totals: dict[str, list[np.ndarray]] = {name: [] for name in features}
    chunk, file, start = 0, 0, 0
    pending: list[pa.Table] = []
    pending_bytes = 0

    def flush() -> None:
        nonlocal pending, pending_bytes
        if pending:
            path = root / DATA_PATH.format(chunk_index=chunk, file_index=file)
            _write_parquet(pa.concat_tables(pending), path)
        pending, pending_bytes = [], 0

    for i, ep in enumerate(episodes):
        text = task_text(ep.f_label_hz)
        if text not in tasks:
            tasks.append(text)
        columns = _frames(ep, i, start, tasks.index(text), fps, features)
        table = _table(columns, features)
        if pending and pending_bytes + table.nbytes > file_size_mb * 1e6:
            flush()
            file += 1
            if file == CHUNKS_SIZE:
                chunk, file = chunk + 1, 0
        pending.append(table)
        pending_bytes += table.nbytes
        stats = {name: _stats(values) for name, values in columns.items()}
        episode_stats.append(stats)
        for name, values in columns.items():
            totals[name].append(values)
        row = {
            "episode_index": i,
            "tasks": [text],
            "length": ep.length,
            "data/chunk_index": chunk,
            "data/file_index": file,
            "dataset_from_index": start,
            "dataset_to_index": start + ep.length,
            "meta/episodes/chunk_index": 0,
            "meta/episodes/file_index": 0,
            "f_label_hz": ep.f_label_hz,
            "board_height_m": ep.board_height_m,
            "seed": ep.seed,
            "vfil/source_episode": ep.source_episode,
            "vfil/offset": ep.offset,
            **ep.columns,
        }
        rows.append(row)
        start += ep.length
    flush()

    # meta/episodes: our columns, then stats/<feature>/<stat> as LeRobot flattens them.
    names = list(rows[0])
    arrays: list[pa.Array] = []
    for name in names:
        values = [r[name] for r in rows]
        if name == "tasks":
            arrays.append(pa.array(values, type=pa.list_(pa.string())))
        else:
            arrays.append(pa.array(values))
    for feature in features:
        for stat in episode_stats[0][feature]:
            names.append(f"stats/{feature}/{stat}")
            arrays.append(_list_column([s[feature][stat] for s in episode_stats]))
    _write_parquet(
        pa.Table.from_arrays(arrays, names=names),
        root / EPISODES_PATH.format(chunk_index=0, file_index=0),
    )
    _write_parquet(_tasks_table(tasks), root / TASKS_PATH)
    stats = {
        name: {k: v.tolist() for k, v in _stats(np.concatenate(parts)).items()}
        for name, parts in totals.items()
    }
    (root / STATS_PATH).write_text(json.dumps(stats, indent=4, allow_nan=False) + "\n")
    info = {
        "codebase_version": LEROBOT_CODEBASE_VERSION,
        "robot_type": ROBOT_TYPE,
        "total_episodes": len(episodes),
        "total_frames": start,
        "total_tasks": len(tasks),
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB,
        "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
        "fps": fps,
        "splits": {"train": f"0:{len(episodes)}"},
        "data_path": DATA_PATH,
        "video_path": None,
        "features": features,
        "vfil": vfil_info,
    }
    (root / INFO_PATH).write_text(json.dumps(info, indent=4, allow_nan=False) + "\n")


def _replace_directory(out: Path, write: Any) -> None:
    """Builds the directory beside ``out`` with ``write(tmp)``, then renames it into place."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out}: exists and is not a directory")
    if out.is_dir() and any(out.iterdir()) and not (out / INFO_PATH).is_file():
        raise ValueError(f"{out}: not empty and not a LeRobot dataset; refusing to replace it")
    replace_directory(out, write)


def export_lerobot(
    dataset: str | os.PathLike[str],
    out: str | os.PathLike[str],
    view: str = "recorded",
    config: NormalizationConfig | None = None,
    *,
    file_size_mb: float = DATA_FILES_SIZE_IN_MB,
) -> dict[str, Any]:
    """Writes the vfil dataset at ``dataset`` as a LeRobotDataset v3.0 directory ``out``.

    ``view``: ``recorded`` (500 Hz, lossless), ``vfil`` (time-wise normalized, 25 Hz of
    normalized time) or ``cfil`` (25 Hz offsets); see :mod:`vfil.interop.views`. Returns the
    written info.json.
    """
    if view not in VIEWS:
        raise ValueError(f"view {view!r}: expected one of {', '.join(VIEWS)}")
    cfg = config or NormalizationConfig()
    index = open_dataset(dataset)
    if not len(index):
        raise DatasetError("the dataset has no episodes", Path(dataset))
    demos = index.load_all()
    joints = demos[0].joint_names
    for i, ep in enumerate(demos):
        if ep.joint_names != joints:
            raise DatasetError(f"episode {i} has joints {ep.joint_names}, episode 0 {joints}")
    episodes = export_episodes(demos, view, cfg)
    if view == "recorded":
        rates = {ep.sample_rate_hz for ep in demos}
        if len(rates) != 1:
            raise DatasetError(f"episodes are sampled at several rates {sorted(rates)} Hz")
        rate = rates.pop()
        fps = _integer_fps(rate, "the recording rate")
        time_base = "real time"
    else:
        rate = cfg.model_rate_hz
        fps = _integer_fps(rate, "the model rate F")
        time_base = "normalized time" if view == "vfil" else "real time"
    vfil_info = {
        "format": VFIL_FORMAT,
        "view": view,
        "sample_rate_hz": rate,
        "time_base": time_base,
        "joint_names": list(joints),
        "base_frequency_hz": cfg.base_frequency_hz,
        "model_rate_hz": cfg.model_rate_hz,
        "recording_rate_hz": cfg.sample_rate_hz,
        "manifest_extra": dict(index.extra),
        "source_episodes": len(demos),
        "ground_truth": all(ep.has_ground_truth for ep in demos),
    }
    _replace_directory(
        Path(out), lambda tmp: _write_directory(tmp, episodes, fps, vfil_info, joints, file_size_mb)
    )
    return json.loads((Path(out) / INFO_PATH).read_text())


# ----------------------------------------------------------------------------------- import


def _load_info(root: Path) -> dict[str, Any]:
    path = root / INFO_PATH
    if not path.is_file():
        raise DatasetError("no LeRobot info.json here", path)
    try:
        info = json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError) as exc:
        raise DatasetError(f"not valid JSON: {exc}", path) from None
    version = info.get("codebase_version") if isinstance(info, dict) else None
    if version != LEROBOT_CODEBASE_VERSION:
        raise DatasetError(
            f"codebase_version is {version!r}; this vfil reads {LEROBOT_CODEBASE_VERSION!r}", path
        )
    for key in ("fps", "features", "data_path", "total_episodes"):
        if key not in info:
            raise DatasetError(f"lacks key {key!r}", path)
    features = info["features"]
    for name, size in (("observation.state", 21), ("action", 21)):
        shape = features.get(name, {}).get("shape")
        if shape != [size]:
            raise DatasetError(f"feature {name!r} has shape {shape}, expected [{size}]", path)
    return info


def _numpy(table: pa.Table, name: str, where: Path) -> np.ndarray:
    """A column as numpy: (n,) for scalar columns, (n, k) for fixed-size lists."""
    if name not in table.column_names:
        raise DatasetError(f"lacks column {name!r}", where)
    column = table.column(name).combine_chunks()
    if pa.types.is_fixed_size_list(column.type) or pa.types.is_list(column.type):
        width = column.type.list_size if pa.types.is_fixed_size_list(column.type) else None
        flat = column.flatten().to_numpy(zero_copy_only=False)
        if width is None:
            width = flat.size // max(len(column), 1)
        return flat.reshape(len(column), width)
    return column.to_numpy(zero_copy_only=False)


def _episode_rows(root: Path) -> list[dict[str, Any]]:
    paths = sorted((root / "meta" / "episodes").glob("*/*.parquet"))
    if not paths:
        raise DatasetError("no episode metadata (meta/episodes/chunk-*/file-*.parquet)", root)
    rows: list[dict[str, Any]] = []
    for path in paths:
        table = pq.read_table(path)
        keep = [c for c in table.column_names if not c.startswith("stats/")]
        rows.extend(table.select(keep).to_pylist())
    rows.sort(key=lambda r: r["episode_index"])
    return rows


def read_lerobot_episodes(root: str | os.PathLike[str]) -> tuple[list[Episode], dict[str, Any]]:
    """The vfil Episodes of a LeRobot v3.0 directory written by :func:`export_lerobot` (recorded
    view), and the source dataset's manifest extra."""
    root = Path(root)
    info = _load_info(root)
    vfil_info = info.get("vfil")
    if not isinstance(vfil_info, dict) or vfil_info.get("view") != "recorded":
        view = vfil_info.get("view") if isinstance(vfil_info, dict) else None
        raise DatasetError(
            f"vfil.view is {view!r}: only the 'recorded' view (vfil export --view recorded) "
            "holds the demonstrations themselves; the 25 Hz views are derived from them",
            root / INFO_PATH,
        )
    joints = tuple(vfil_info["joint_names"])
    rate = float(vfil_info["sample_rate_hz"])
    rows = _episode_rows(root)
    if len(rows) != info["total_episodes"]:
        raise DatasetError(
            f"meta/episodes lists {len(rows)} episodes, info.json {info['total_episodes']}", root
        )
    tables: dict[tuple[int, int], pa.Table] = {}
    episodes: list[Episode] = []
    for row in rows:
        key = (int(row["data/chunk_index"]), int(row["data/file_index"]))
        path = root / info["data_path"].format(chunk_index=key[0], file_index=key[1])
        if key not in tables:
            if not path.is_file():
                raise DatasetError(f"episode {row['episode_index']}'s data file is missing", path)
            tables[key] = pq.read_table(path)
        table = tables[key]
        mask = _numpy(table, "episode_index", path) == row["episode_index"]
        part = table.filter(pa.array(mask))
        order = np.argsort(_numpy(part, "frame_index", path), kind="stable")
        if part.num_rows != row["length"] or not np.array_equal(order, np.arange(part.num_rows)):
            raise DatasetError(
                f"episode {row['episode_index']}: {part.num_rows} frames in order "
                f"{'ok' if part.num_rows == row['length'] else '?'}, meta says {row['length']}",
                path,
            )
        state = _numpy(part, "observation.state", path)
        action = _numpy(part, "action", path)
        optional = {
            name.removeprefix("ground_truth."): _numpy(part, name, path)
            for name in _GT_NAMES
            if name in part.column_names
            and name not in ("ground_truth.contact", "ground_truth.hand_position")
        }
        ground_truth = None  # recorded on real arms: info.json says there are no such columns
        if vfil_info.get("ground_truth", True):
            ground_truth = GroundTruth(
                contact=_numpy(part, "ground_truth.contact", path).astype(bool),
                hand_position=_numpy(part, "ground_truth.hand_position", path),
                **optional,
            )
        phases = {k: tuple(v) for k, v in json.loads(row["vfil/phases"]).items()}
        meta = EpisodeMeta(
            f_label_hz=row["f_label_hz"],
            board_height_m=row["board_height_m"],
            seed=row["seed"],
            phases=phases,
            extra=json.loads(row["vfil/extra"]),
        )
        episodes.append(
            Episode(
                sample_rate_hz=float(row.get("vfil/sample_rate_hz", rate)),
                joint_names=joints,
                leader_theta=action[:, 0:7],
                leader_omega=action[:, 7:14],
                leader_tau=action[:, 14:21],
                follower_theta=state[:, 0:7],
                follower_omega=state[:, 7:14],
                follower_tau=state[:, 14:21],
                ground_truth=ground_truth,
                meta=meta,
            )
        )
    extra = vfil_info.get("manifest_extra", {})
    return episodes, dict(extra) if isinstance(extra, dict) else {}


def import_lerobot(root: str | os.PathLike[str], out: str | os.PathLike[str]) -> list[Episode]:
    """Reads a LeRobot v3.0 directory (recorded view) and saves it as the vfil dataset ``out``."""
    episodes, extra = read_lerobot_episodes(root)
    save_dataset(out, episodes, extra)
    return episodes
