"""LeRobotDataset v3 export and import: the layout read back with pyarrow, and the round trip."""

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from vfil.cli import main
from vfil.data import DatasetError, episode_digest, load_dataset, open_dataset
from vfil.data.normalization import NormalizationConfig
from vfil.interop import export_lerobot, import_lerobot
from vfil.train.sequences import build_sequences

# The required files and keys of the v3.0 layout (lerobot.datasets.utils, v0.4.4 and v0.6.1).
INFO_KEYS = {
    "codebase_version",
    "robot_type",
    "total_episodes",
    "total_frames",
    "total_tasks",
    "chunks_size",
    "data_files_size_in_mb",
    "video_files_size_in_mb",
    "fps",
    "splits",
    "data_path",
    "video_path",
    "features",
}
DEFAULT_FEATURES = {"timestamp", "frame_index", "episode_index", "index", "task_index"}
EPISODE_COLUMNS = {
    "episode_index",
    "tasks",
    "length",
    "data/chunk_index",
    "data/file_index",
    "dataset_from_index",
    "dataset_to_index",
    "meta/episodes/chunk_index",
    "meta/episodes/file_index",
}
STATS = {"min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"}


@pytest.fixture(scope="module")
def demos(one_demo_dataset) -> Path:
    return one_demo_dataset(4.0, 11)


def _check_layout(root: Path) -> dict:
    """Every required file and key of a LeRobot v3.0 directory, read back with pyarrow."""
    info = json.loads((root / "meta/info.json").read_text())
    assert set(info) >= INFO_KEYS
    assert info["codebase_version"] == "v3.0"
    assert isinstance(info["fps"], int)
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    features = info["features"]
    assert set(features) >= DEFAULT_FEATURES
    assert features["observation.state"]["shape"] == [21]
    assert features["action"]["shape"] == [21]
    assert len(features["observation.state"]["names"]) == 21
    for ft in features.values():
        assert set(ft) >= {"dtype", "shape", "names"}
    episodes = pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet")
    assert set(episodes.column_names) >= EPISODE_COLUMNS
    assert {"f_label_hz", "board_height_m"} <= set(episodes.column_names)
    for name in features:
        for stat in STATS:
            assert f"stats/{name}/{stat}" in episodes.column_names
    rows = episodes.to_pylist()
    assert [r["episode_index"] for r in rows] == list(range(info["total_episodes"]))
    assert sum(r["length"] for r in rows) == info["total_frames"]
    assert info["splits"] == {"train": f"0:{info['total_episodes']}"}
    end = 0
    for r in rows:  # episodes tile the global frame index without gaps
        assert r["dataset_from_index"] == end
        end = r["dataset_to_index"]
        assert end - r["dataset_from_index"] == r["length"]
        path = root / info["data_path"].format(
            chunk_index=r["data/chunk_index"], file_index=r["data/file_index"]
        )
        table = pq.read_table(path)
        assert set(table.column_names) == set(features)
        for name, ft in features.items():
            arrow = table.schema.field(name).type
            if ft["shape"] == [1]:
                assert not hasattr(arrow, "list_size"), name
            else:
                assert arrow.list_size == ft["shape"][0], name
        ep = table.filter(table.column("episode_index").to_numpy() == r["episode_index"])
        assert ep.num_rows == r["length"]
        index = ep.column("index").to_numpy()
        assert index[0] == r["dataset_from_index"] and index[-1] == r["dataset_to_index"] - 1
        assert np.array_equal(ep.column("frame_index").to_numpy(), np.arange(r["length"]))
        t = ep.column("timestamp").to_numpy()
        assert t.dtype == np.float32
        np.testing.assert_allclose(t, np.arange(r["length"]) / info["fps"], atol=1e-5)
    stats = json.loads((root / "meta/stats.json").read_text())
    assert set(stats) == set(features)
    for name, s in stats.items():
        assert set(s) >= STATS, name
        assert s["count"] == [info["total_frames"]]
    # LeRobot reads tasks.parquet with pandas and looks tasks up by the frame's index.
    pd = pytest.importorskip("pandas")
    tasks = pd.read_parquet(root / "meta/tasks.parquet")
    assert list(tasks.columns) == ["task_index"]
    assert len(tasks) == info["total_tasks"]
    for r in rows:
        assert r["tasks"][0] in tasks.index
    return info


def test_recorded_view_round_trips_bit_identical(demos, tmp_path):
    out = tmp_path / "lerobot"
    info = export_lerobot(demos, out)
    _check_layout(out)
    assert info["fps"] == 500 and info["vfil"]["view"] == "recorded"
    back = import_lerobot(out, tmp_path / "back")
    original = load_dataset(demos)
    assert len(back) == len(original) == 1
    for a, b in zip(original, load_dataset(tmp_path / "back"), strict=True):
        assert a == b
        assert episode_digest(a) == episode_digest(b)
    assert dict(open_dataset(tmp_path / "back").extra) == dict(open_dataset(demos).extra)


def test_state_action_and_ground_truth_columns_hold_the_recording(demos, tmp_path):
    out = tmp_path / "lerobot"
    export_lerobot(demos, out)
    ep = load_dataset(demos)[0]
    table = pq.read_table(out / "data/chunk-000/file-000.parquet")
    state = np.stack(table.column("observation.state").to_numpy(zero_copy_only=False))
    action = np.stack(table.column("action").to_numpy(zero_copy_only=False))
    assert np.array_equal(state, np.concatenate(ep.arm("follower"), axis=1))
    assert np.array_equal(action, np.concatenate(ep.arm("leader"), axis=1))
    assert np.array_equal(table.column("ground_truth.contact").to_numpy(), ep.ground_truth.contact)
    assert np.all(table.column("observation.f_label_hz").to_numpy() == ep.meta.f_label_hz)
    row = pq.read_table(out / "meta/episodes/chunk-000/file-000.parquet").to_pylist()[0]
    assert row["f_label_hz"] == ep.meta.f_label_hz
    assert row["board_height_m"] == ep.meta.board_height_m
    assert row["seed"] == ep.meta.seed


def test_vfil_view_is_the_training_pieces_at_25_fps(demos, tmp_path):
    out = tmp_path / "lerobot_vfil"
    info = export_lerobot(demos, out, view="vfil")
    _check_layout(out)
    assert info["fps"] == 25 and info["vfil"]["time_base"] == "normalized time"
    ep = load_dataset(demos)[0]
    sequences = build_sequences(ep, "vfil", 0, NormalizationConfig())
    assert info["total_episodes"] == len(sequences) == 20
    table = pq.read_table(out / "data/chunk-000/file-000.parquet")
    for seq in sequences:
        part = table.filter(table.column("episode_index").to_numpy() == seq.offset)
        state = np.stack(part.column("observation.state").to_numpy(zero_copy_only=False))
        action = np.stack(part.column("action").to_numpy(zero_copy_only=False))
        # F2FL pairs: input = state at k (+ label), target = follower and leader at k + 1.
        assert np.array_equal(seq.inputs[:, :21], state[:-1])
        assert np.array_equal(seq.targets[:, 21:], action[1:])
        assert np.array_equal(seq.targets[:, :21], state[1:])
    with pytest.raises(DatasetError, match="only the 'recorded' view"):
        import_lerobot(out, tmp_path / "nope")


def test_data_files_split_by_size_and_still_round_trip(one_demo_dataset, tmp_path):
    demos = one_demo_dataset(4.0, 11)
    out = tmp_path / "split"
    info = export_lerobot(demos, out, view="cfil", file_size_mb=0.01)
    _check_layout(out)
    files = sorted((out / "data").glob("chunk-*/file-*.parquet"))
    assert len(files) > 1 and info["total_episodes"] == 20


def test_import_refuses_another_codebase_version(demos, tmp_path):
    out = tmp_path / "lerobot"
    export_lerobot(demos, out)
    info_path = out / "meta/info.json"
    info = json.loads(info_path.read_text())
    info["codebase_version"] = "v2.1"
    info_path.write_text(json.dumps(info))
    with pytest.raises(DatasetError, match=r"info\.json: codebase_version is 'v2.1'"):
        import_lerobot(out, tmp_path / "back")


def test_export_refuses_to_replace_a_foreign_directory(demos, tmp_path):
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    with pytest.raises(ValueError, match="not a LeRobot dataset"):
        export_lerobot(demos, foreign)
    assert (foreign / "notes.txt").read_text() == "keep me"


def test_cli_export_then_import(demos, tmp_path, capsys):
    out = tmp_path / "lr"
    assert main(["export", "--format", "lerobot", "--data", str(demos), str(out)]) == 0
    assert main(["import", "--format", "lerobot", str(out), "--out", str(tmp_path / "b")]) == 0
    assert load_dataset(tmp_path / "b") == load_dataset(demos)
    assert main(["import", str(tmp_path / "missing"), "--out", str(tmp_path / "c")]) == 2
    assert "no LeRobot info.json here" in capsys.readouterr().err


def test_an_episode_recorded_on_arms_round_trips_without_ground_truth(demos, tmp_path):
    """No ground-truth columns in the export; the import gives the episode back without
    ground truth, bit-identical. Mixed with simulated episodes, the export is refused."""
    from vfil.data import save_dataset

    arms = [e.replace(ground_truth=None) for e in load_dataset(demos)]
    save_dataset(tmp_path / "arms", arms)
    info = export_lerobot(tmp_path / "arms", tmp_path / "lerobot")
    assert not any(name.startswith("ground_truth.") for name in info["features"])
    assert info["vfil"]["ground_truth"] is False
    back = import_lerobot(tmp_path / "lerobot", tmp_path / "back")
    assert back == arms and all(e.ground_truth is None for e in back)
    assert [episode_digest(e) for e in back] == [episode_digest(e) for e in arms]
    save_dataset(tmp_path / "mixed", [*load_dataset(demos), *arms])
    with pytest.raises(ValueError, match="mix simulated ones"):
        export_lerobot(tmp_path / "mixed", tmp_path / "lerobot2")
