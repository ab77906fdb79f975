"""Tests of the HDF5 episode format and dataset directories, on real files in tmp_path."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from vfil.data import (
    ARM_CHANNELS,
    CHANNEL_UNITS,
    DEFAULT_JOINT_NAMES,
    MANIFEST_NAME,
    SCHEMA,
    SCHEMA_VERSION,
    CorruptFileError,
    DatasetError,
    Episode,
    EpisodeMeta,
    GroundTruth,
    MissingChannelError,
    MissingFileError,
    SchemaVersionError,
    append_episode,
    episode_digest,
    episode_file,
    iter_dataset,
    load_dataset,
    load_episode,
    open_dataset,
    save_dataset,
    save_episode,
)
from vfil.data import dataset as dataset_directory

CHANNEL_PATHS = {
    **{name: name for name in ARM_CHANNELS},
    "contact": "ground_truth/contact",
    "hand_position": "ground_truth/hand_position",
}
PINNED_DIGEST = "63e959a7b434e50c0007861cc0dce66cd649f6b00198d68eaea3f1b7555fc5ba"
"""episode_digest(make_episode(n=8, seed=1)) as computed before ground truth became optional."""
FUZZ = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


def make_episode(n: int = 50, n_joints: int = 7, seed: int = 0, label: float = 0.5) -> Episode:
    """A valid random episode with n samples of n_joints joints."""
    rng = np.random.default_rng(seed)
    names = DEFAULT_JOINT_NAMES if n_joints == 7 else tuple(f"q{i}" for i in range(n_joints))
    return Episode(
        sample_rate_hz=500.0,
        joint_names=names,
        **{name: rng.standard_normal((n, n_joints)) for name in ARM_CHANNELS},
        ground_truth=GroundTruth(
            contact=rng.random(n) < 0.5, hand_position=rng.standard_normal((n, 3))
        ),
        meta=EpisodeMeta(
            f_label_hz=label,
            board_height_m=0.12,
            seed=seed,
            phases={"approach": (0, n // 4), "press": (n // 4, n // 2), "wipe": (n // 2, n)},
            extra={"operator": "sine", "amplitude_m": 0.05, "cycles": 3, "real": False, "é": "ü"},
        ),
    )


def assert_identical(a: Episode, b: Episode) -> None:
    """Every array bit-exact (dtype, shape, bytes) and all metadata equal, value types included."""
    assert a.sample_rate_hz == b.sample_rate_hz
    assert a.joint_names == b.joint_names
    for name in CHANNEL_PATHS:
        x, y = a.channel(name), b.channel(name)
        assert (x.dtype, x.shape) == (y.dtype, y.shape), name
        assert x.tobytes() == y.tobytes(), name
    assert a.meta == b.meta
    assert dict(a.meta.phases) == dict(b.meta.phases)
    assert list(a.meta.extra.items()) == list(b.meta.extra.items())
    assert [type(v) for v in a.meta.extra.values()] == [type(v) for v in b.meta.extra.values()]
    assert type(a.meta.seed) is type(b.meta.seed) is int
    assert a == b


def data_extents(path: Path) -> list[tuple[str, int, int]]:
    """(channel, byte offset, size) of every stored data chunk of the file."""
    out = []
    with h5py.File(path, "r") as f:
        for name, loc in CHANNEL_PATHS.items():
            ds = f[loc]
            for i in range(ds.id.get_num_chunks()):
                info = ds.id.get_chunk_info(i)
                out.append((name, info.byte_offset, info.size))
    return out


@pytest.fixture
def saved(tmp_path: Path) -> tuple[Path, Episode]:
    """A small episode saved to tmp_path/demo_003.h5."""
    ep = make_episode(n=40)
    path = tmp_path / "demo_003.h5"
    save_episode(path, ep)
    return path, ep


# ======================================================================== round trip


@pytest.mark.parametrize("compression", ["gzip", None])
def test_round_trip_is_bit_exact(tmp_path: Path, compression: episode_file.Compression) -> None:
    """Every field survives save/load exactly, with and without compression."""
    ep = make_episode(n=5000, seed=3)
    path = save_episode(tmp_path / "episode_000.h5", ep, compression=compression)
    assert path == tmp_path / "episode_000.h5"
    assert_identical(load_episode(path), ep)
    assert_identical(load_episode(str(path)), ep)


def test_file_is_self_describing(saved: tuple[Path, Episode]) -> None:
    """Schema, version, rate, joints, metadata and units are readable with plain h5py."""
    path, ep = saved
    with h5py.File(path, "r") as f:
        assert f.attrs["schema"].decode() == SCHEMA
        assert int(f.attrs["schema_version"]) == SCHEMA_VERSION == 1
        assert float(f.attrs["sample_rate_hz"]) == 500.0
        assert [s.decode() for s in f.attrs["joint_names"]] == list(DEFAULT_JOINT_NAMES)
        assert float(f.attrs["f_label_hz"]) == 0.5
        assert int(f.attrs["seed"]) == 0
        assert json.loads(f.attrs["phases"].decode()) == {
            "approach": [0, 10],
            "press": [10, 20],
            "wipe": [20, 40],
        }
        assert json.loads(f.attrs["extra"].decode())["é"] == "ü"
        assert f.attrs["content_sha256"].decode() == episode_digest(ep)
        for name, loc in CHANNEL_PATHS.items():
            ds = f[loc]
            assert ds.attrs["units"].decode() == CHANNEL_UNITS[name]
            assert ds.fletcher32, f"{loc} lacks the fletcher32 checksum"
            assert ds.chunks is not None
        np.testing.assert_array_equal(f["follower_tau"][()], ep.follower_tau)


def test_no_pickle_and_no_variable_length_strings(saved: tuple[Path, Episode]) -> None:
    """Only numeric arrays and fixed-length strings: nothing to unpickle, no global-heap strings."""
    path, _ = saved
    seen: list[str] = []

    def check(obj: h5py.HLObject) -> None:
        for key in obj.attrs:
            dtype = obj.attrs.get_id(key).dtype
            assert dtype.kind in "fiSu", f"{obj.name}@{key} has dtype {dtype}"
            assert h5py.check_string_dtype(dtype) is None or dtype.kind == "S"
            seen.append(f"{obj.name}@{key}")
        if isinstance(obj, h5py.Dataset):
            assert obj.dtype.kind in "fu", f"{obj.name} has dtype {obj.dtype}"

    with h5py.File(path, "r") as f:
        check(f)
        f.visititems(lambda _, obj: check(obj))
    assert len(seen) > 20


def test_digest_depends_on_every_field() -> None:
    """episode_digest changes with any array value or metadata field."""
    ep = make_episode(n=10)
    base = episode_digest(ep)
    assert episode_digest(make_episode(n=10)) == base
    bumped = np.array(ep.follower_omega)
    bumped[9, 6] = np.nextafter(bumped[9, 6], np.inf)
    contact = ~ep.ground_truth.contact
    variants = [
        ep.replace(follower_omega=bumped),
        ep.replace(
            ground_truth=GroundTruth(contact=contact, hand_position=ep.channel("hand_position"))
        ),
        ep.replace(sample_rate_hz=1000.0),
        ep.replace(joint_names=("a", *ep.joint_names[1:])),
        ep.replace(meta=dataclasses.replace(ep.meta, seed=1)),
        ep.replace(meta=dataclasses.replace(ep.meta, extra={**ep.meta.extra, "cycles": 3.0})),
        ep.replace(meta=dataclasses.replace(ep.meta, phases={"wipe": (0, 10)})),
    ]
    digests = {episode_digest(v) for v in variants}
    assert base not in digests and len(digests) == len(variants)


names = st.text(
    alphabet=st.characters(codec="utf-8", exclude_characters="\x00"), min_size=1, max_size=6
)
scalars = st.one_of(
    st.text(alphabet=st.characters(codec="utf-8"), max_size=10),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=False, allow_infinity=False),
    st.booleans(),
)


@st.composite
def episodes(draw: st.DrawFn) -> Episode:
    """Random valid episodes: any shape, any finite float64 values, random metadata."""
    n = draw(st.integers(1, 30))
    n_joints = draw(st.integers(1, 8))
    finite = st.floats(allow_nan=False, allow_infinity=False)
    arr = hnp.arrays(np.float64, (n, n_joints), elements=finite)
    bounds = st.tuples(st.integers(0, n), st.integers(0, n)).map(lambda t: (min(t), max(t)))
    return Episode(
        sample_rate_hz=draw(st.floats(1.0, 1e5)),
        joint_names=tuple(draw(st.lists(names, min_size=n_joints, max_size=n_joints, unique=True))),
        **{name: draw(arr) for name in ARM_CHANNELS},
        ground_truth=GroundTruth(
            contact=draw(hnp.arrays(np.bool_, n)),
            hand_position=draw(hnp.arrays(np.float64, (n, 3), elements=finite)),
        ),
        meta=EpisodeMeta(
            f_label_hz=draw(st.floats(1e-3, 1e3)),
            board_height_m=draw(finite),
            seed=draw(st.integers(-(2**63), 2**63 - 1)),
            phases=draw(st.dictionaries(names, bounds, max_size=4)),
            extra=draw(st.dictionaries(names, scalars, max_size=5)),
        ),
    )


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(ep=episodes(), compression=st.sampled_from(["gzip", None]))
def test_random_episodes_round_trip(tmp_path: Path, ep: Episode, compression: Any) -> None:
    """Any valid episode (any shape, -0.0, subnormals, unicode metadata) round-trips exactly."""
    path = tmp_path / "random.h5"
    save_episode(path, ep, compression=compression)
    assert_identical(load_episode(path), ep)


# ======================================================================== atomic save


def test_save_leaves_no_temporary_files(tmp_path: Path) -> None:
    """A successful save (new file or replacement) leaves exactly the destination file."""
    path = tmp_path / "episode_000.h5"
    save_episode(path, make_episode(seed=1))
    save_episode(path, make_episode(seed=2))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["episode_000.h5"]
    assert load_episode(path).meta.seed == 2


def test_failed_save_keeps_previous_file(
    saved: tuple[Path, Episode], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A writer failing halfway leaves the previous file byte-identical and no temporary file."""
    path, ep = saved
    before = path.read_bytes()
    real_write = episode_file._write_h5

    def half_write(tmp: Path, episode: Episode, compression: Any) -> None:
        real_write(tmp, episode, compression)
        with open(tmp, "r+b") as fh:  # a partially written file, then the failure
            fh.truncate(os.path.getsize(tmp) // 2)
        raise OSError("disk full")

    monkeypatch.setattr(episode_file, "_write_h5", half_write)
    with pytest.raises(OSError, match="disk full"):
        save_episode(path, make_episode(seed=9))
    assert path.read_bytes() == before
    assert [p.name for p in path.parent.iterdir()] == [path.name]
    assert_identical(load_episode(path), ep)


def test_saving_tampered_episode_fails_before_writing(saved: tuple[Path, Episode]) -> None:
    """save_episode re-validates, so an instance altered behind the dataclass writes nothing."""
    path, ep = saved
    before = path.read_bytes()
    bad = make_episode(seed=5)
    tau = np.array(bad.follower_tau)
    tau[3, 2] = np.nan
    object.__setattr__(bad, "follower_tau", tau)
    with pytest.raises(DatasetError, match=r"demo_003\.h5: channel 'follower_tau' has non-finite"):
        save_episode(path, bad)
    assert path.read_bytes() == before
    with pytest.raises(DatasetError, match="expected an Episode"):
        save_episode(path, "not an episode")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="compression"):
        save_episode(path, ep, compression="lzma")  # type: ignore[arg-type]


# ======================================================================== load validation


def test_missing_file_and_directory(tmp_path: Path) -> None:
    """A missing path or a directory is a DatasetError naming it."""
    with pytest.raises(MissingFileError, match=r"nope\.h5: file does not exist"):
        load_episode(tmp_path / "nope.h5")
    with pytest.raises(DatasetError, match="not a regular file"):
        load_episode(tmp_path)


@pytest.mark.parametrize("content", [b"", b"garbage" * 100, b"\x89HDF\r\n\x1a\n" + b"\x00" * 64])
def test_not_hdf5_is_corrupt(tmp_path: Path, content: bytes) -> None:
    """Empty, garbage, or a bare signature: CorruptFileError naming the file, not an h5py error."""
    path = tmp_path / "demo_003.h5"
    path.write_bytes(content)
    with pytest.raises(CorruptFileError, match=r"demo_003\.h5: not a readable HDF5 file") as info:
        load_episode(path)
    assert info.value.path == str(path)


def test_foreign_hdf5_file(tmp_path: Path) -> None:
    """A valid HDF5 file without our schema attribute is a SchemaVersionError."""
    path = tmp_path / "other.h5"
    with h5py.File(path, "w") as f:
        f["x"] = np.zeros(3)
    with pytest.raises(SchemaVersionError, match=r"other\.h5: missing root attribute 'schema'"):
        load_episode(path)


def edit(path: Path, **attrs: Any) -> None:
    """Overwrite root attributes of a saved file with raw h5py."""
    with h5py.File(path, "r+") as f:
        for key, value in attrs.items():
            f.attrs[key] = value


def test_wrong_schema_name(saved: tuple[Path, Episode]) -> None:
    """A different schema name is refused, naming found and expected."""
    path, _ = saved
    edit(path, schema="vfil.trajectory")
    with pytest.raises(
        SchemaVersionError,
        match=r"demo_003\.h5: schema is 'vfil.trajectory', expected 'vfil.episode'",
    ):
        load_episode(path)


@pytest.mark.parametrize("version", [2, 0])
def test_wrong_schema_version(saved: tuple[Path, Episode], version: int) -> None:
    """Another schema version is refused, saying found vs supported."""
    path, _ = saved
    edit(path, schema_version=np.int64(version))
    with pytest.raises(
        SchemaVersionError,
        match=rf"demo_003\.h5: schema_version {version} found, this vfil supports 1",
    ):
        load_episode(path)


@pytest.mark.parametrize("name", list(CHANNEL_PATHS))
def test_missing_channel(saved: tuple[Path, Episode], name: str) -> None:
    """Each required dataset's absence is a MissingChannelError naming it and the file."""
    path, _ = saved
    with h5py.File(path, "r+") as f:
        del f[CHANNEL_PATHS[name]]
    with pytest.raises(MissingChannelError, match=rf"demo_003\.h5: missing channel '{name}'"):
        load_episode(path)


def test_missing_ground_truth_group(saved: tuple[Path, Episode]) -> None:
    """Without the ground_truth group, its first channel is reported missing."""
    path, _ = saved
    with h5py.File(path, "r+") as f:
        del f["ground_truth"]
    with pytest.raises(MissingChannelError, match="missing channel 'contact'"):
        load_episode(path)


# ---------------------------------------------------- recorded on real arms (no ground truth)


@pytest.fixture
def saved_on_arms(tmp_path: Path) -> tuple[Path, Episode]:
    """An episode without ground truth (as real arms record it) saved to tmp_path/arms.h5."""
    ep = make_episode(n=40).replace(ground_truth=None)
    path = tmp_path / "arms.h5"
    save_episode(path, ep)
    return path, ep


def test_episode_without_ground_truth_round_trips(saved_on_arms: tuple[Path, Episode]) -> None:
    """No ground_truth group on disk, the root attribute says so, and it loads bit-exact."""
    path, ep = saved_on_arms
    with h5py.File(path, "r") as f:
        assert "ground_truth" not in f
        assert f.attrs["ground_truth"].decode() == "none"
    loaded = load_episode(path)
    assert loaded.ground_truth is None and not loaded.has_ground_truth
    assert loaded == ep
    for name in ARM_CHANNELS:
        assert loaded.channel(name).tobytes() == ep.channel(name).tobytes()
    with pytest.raises(DatasetError, match="no ground-truth channel 'contact'"):
        loaded.channel("contact")
    # the digest covers the arm channels only: the same ones with ground truth hash otherwise
    assert episode_digest(ep) != episode_digest(make_episode(n=40))
    assert episode_digest(ep) == episode_digest(ep.replace(ground_truth=None))


def test_simulated_digest_is_unchanged_by_the_optional_ground_truth() -> None:
    """Files written before ground truth became optional still verify: the digest of an episode
    with ground truth is computed exactly as before (pinned)."""
    ep = make_episode(n=8, seed=1)
    assert episode_digest(ep) == PINNED_DIGEST


def test_ground_truth_dropped_from_a_simulated_file_is_corrupt(
    saved: tuple[Path, Episode],
) -> None:
    """Deleting the group and marking the file as recorded on arms does not pass the digest."""
    path, _ = saved
    with h5py.File(path, "r+") as f:
        del f["ground_truth"]
        f.attrs["ground_truth"] = np.bytes_(b"none")
    with pytest.raises(CorruptFileError, match="content digest mismatch"):
        load_episode(path)


def test_ground_truth_added_to_an_arms_file_is_corrupt(
    saved_on_arms: tuple[Path, Episode],
) -> None:
    """A ground_truth group in a file that says it has none is refused, naming the conflict."""
    path, _ = saved_on_arms
    with h5py.File(path, "r+") as f:
        f.create_group("ground_truth")
    with pytest.raises(CorruptFileError, match="holds no ground truth but has"):
        load_episode(path)


def test_bad_ground_truth_marker_is_named(saved_on_arms: tuple[Path, Episode]) -> None:
    path, _ = saved_on_arms
    with h5py.File(path, "r+") as f:
        f.attrs["ground_truth"] = np.bytes_(b"maybe")
    with pytest.raises(DatasetError, match="root attribute 'ground_truth' is 'maybe'"):
        load_episode(path)


def test_dataset_mixes_simulated_and_arms_episodes(tmp_path: Path) -> None:
    """A dataset directory holds both kinds; each loads as it was saved."""
    sim, arms = make_episode(n=30, seed=2), make_episode(n=30, seed=3).replace(ground_truth=None)
    append_episode(tmp_path / "ds", sim)
    append_episode(tmp_path / "ds", arms)
    loaded = load_dataset(tmp_path / "ds")
    assert [e.has_ground_truth for e in loaded] == [True, False]
    assert loaded == [sim, arms]


@pytest.mark.parametrize(
    "attr", ["sample_rate_hz", "joint_names", "f_label_hz", "seed", "phases", "content_sha256"]
)
def test_missing_root_attribute(saved: tuple[Path, Episode], attr: str) -> None:
    """Each required root attribute's absence is named."""
    path, _ = saved
    with h5py.File(path, "r+") as f:
        del f.attrs[attr]
    with pytest.raises(
        MissingChannelError, match=rf"demo_003\.h5: missing root attribute '{attr}'"
    ):
        load_episode(path)


def replace_dataset(path: Path, loc: str, data: np.ndarray) -> None:
    """Replace one dataset of a saved file with raw h5py."""
    with h5py.File(path, "r+") as f:
        del f[loc]
        f.create_dataset(loc, data=data)


def test_shape_mismatch(tmp_path: Path) -> None:
    """A channel with the wrong number of joints names channel, found and expected shapes, file."""
    path = tmp_path / "demo_003.h5"
    save_episode(path, make_episode(n=1000))
    replace_dataset(path, "follower_tau", np.zeros((1000, 6)))
    with pytest.raises(DatasetError) as info:
        load_episode(path)
    assert str(info.value) == (
        f"{path}: channel 'follower_tau' has shape (1000, 6), expected (1000, 7)"
    )


def test_ground_truth_shape_mismatch(saved: tuple[Path, Episode]) -> None:
    """Ground-truth sample count must match the arm channels."""
    path, _ = saved
    replace_dataset(path, "ground_truth/hand_position", np.zeros((39, 3)))
    with pytest.raises(
        DatasetError, match=r"'hand_position' has shape \(39, 3\), expected \(40, 3\)"
    ):
        load_episode(path)


def test_wrong_dtype(saved: tuple[Path, Episode]) -> None:
    """A float32 or integer channel is refused rather than silently converted."""
    path, ep = saved
    replace_dataset(path, "leader_omega", ep.leader_omega.astype(np.float32))
    with pytest.raises(DatasetError, match="'leader_omega' has dtype float32, expected float64"):
        load_episode(path)
    replace_dataset(path, "leader_omega", np.zeros((40, 7), np.int64))
    with pytest.raises(DatasetError, match="'leader_omega' has dtype int64, expected float64"):
        load_episode(path)


@pytest.mark.parametrize("name", [*ARM_CHANNELS, "hand_position"])
def test_nan_in_channel(saved: tuple[Path, Episode], name: str) -> None:
    """A NaN written by raw h5py names the channel, the first bad sample and the file."""
    path, _ = saved
    with h5py.File(path, "r+") as f:
        f[CHANNEL_PATHS[name]][5, 2] = np.nan
        f[CHANNEL_PATHS[name]][30, 0] = np.inf
    with pytest.raises(DatasetError) as info:
        load_episode(path)
    assert str(info.value) == (
        f"{path}: channel '{name}' has non-finite value nan at sample 5, column 2"
    )


def test_contact_values_must_be_boolean(saved: tuple[Path, Episode]) -> None:
    """A contact byte other than 0/1 is refused."""
    path, _ = saved
    with h5py.File(path, "r+") as f:
        f["ground_truth/contact"][7] = 2
    with pytest.raises(DatasetError, match=r"'contact' must be boolean \(0/1\), got 2 at sample 7"):
        load_episode(path)


@pytest.mark.parametrize("label", [0.0, -1.0, np.nan])
def test_label_must_be_positive(saved: tuple[Path, Episode], label: float) -> None:
    """A label <= 0 (or NaN) in the file is refused, naming the file."""
    path, _ = saved
    edit(path, f_label_hz=np.float64(label))
    with pytest.raises(DatasetError, match=r"demo_003\.h5: f_label_hz must be"):
        load_episode(path)


@pytest.mark.parametrize(
    ("phases", "message"),
    [
        ({"wipe": [30, 20]}, r"phase 'wipe' is \[30, 20\), expected 0 <= start <= stop"),
        ({"wipe": [20, 41]}, r"phase 'wipe' is \[20, 41\), beyond the episode's 40 samples"),
        ({"wipe": [-3, 4]}, r"phase 'wipe' is \[-3, 4\), expected 0 <= start <= stop"),
        ({"wipe": [0.5, 4]}, r"phase 'wipe' start must be an integer"),
        (["wipe"], r"root attributes 'phases' and 'extra' must be JSON objects"),
    ],
)
def test_inconsistent_phases(saved: tuple[Path, Episode], phases: Any, message: str) -> None:
    """Phases in the file must satisfy 0 <= start <= stop <= n_samples."""
    path, _ = saved
    edit(path, phases=json.dumps(phases))
    with pytest.raises(DatasetError, match=rf"demo_003\.h5: {message}"):
        load_episode(path)


def test_invalid_json_attribute(saved: tuple[Path, Episode]) -> None:
    """Unparseable JSON metadata is a CorruptFileError."""
    path, _ = saved
    edit(path, extra="{not json")
    with pytest.raises(CorruptFileError, match="root attribute 'extra' is not valid JSON"):
        load_episode(path)


@pytest.mark.parametrize(
    "change",
    [
        {"f_label_hz": np.float64(0.75)},
        {"board_height_m": np.float64(0.2)},
        {"seed": np.int64(1)},
        {"joint_names": np.array([b"a", b"b", b"c", b"d", b"e", b"f", b"g"])},
        {"extra": json.dumps({"operator": "sine"})},
    ],
)
def test_valid_looking_edit_fails_digest(
    saved: tuple[Path, Episode], change: dict[str, Any]
) -> None:
    """An edit that leaves the file valid but different is caught by the content digest."""
    path, _ = saved
    edit(path, **change)
    with pytest.raises(CorruptFileError, match=r"demo_003\.h5: content digest mismatch"):
        load_episode(path)


def test_valid_looking_data_edit_fails_digest(saved: tuple[Path, Episode]) -> None:
    """Rewriting a data value through HDF5 (checksums recomputed) is still caught."""
    path, _ = saved
    with h5py.File(path, "r+") as f:
        f["leader_theta"][3, 3] = 0.25
    with pytest.raises(CorruptFileError, match="content digest mismatch"):
        load_episode(path)


# ======================================================================== corruption


def flipped(data: bytes, offset: int, mask: int = 0xFF) -> bytes:
    """A copy of data with one byte XOR-ed by mask."""
    out = bytearray(data)
    out[offset] ^= mask
    return bytes(out)


@pytest.mark.parametrize("compression", ["gzip", None])
def test_flip_in_each_data_chunk_fails_checksum(tmp_path: Path, compression: Any) -> None:
    """A flipped byte in any channel's data chunk is caught by fletcher32, naming the channel."""
    path = tmp_path / "demo_003.h5"
    save_episode(path, make_episode(n=40), compression=compression)
    original = path.read_bytes()
    extents = data_extents(path)
    assert {name for name, _, _ in extents} == set(CHANNEL_PATHS)
    for name, offset, size in extents:
        for where in (offset, offset + size // 2, offset + size - 1):
            path.write_bytes(flipped(original, where, 0x01))
            with pytest.raises(
                CorruptFileError,
                match=rf"data checksum \(fletcher32\) mismatch reading channel '{name}'",
            ):
                load_episode(path)


def test_flip_in_superblock_is_corrupt(saved: tuple[Path, Episode]) -> None:
    """Any flipped bit in the (checksummed) 48-byte superblock gives CorruptFileError."""
    path, _ = saved
    original = path.read_bytes()
    for offset in range(48):
        for mask in (0x01, 0x80):
            path.write_bytes(flipped(original, offset, mask))
            with pytest.raises(CorruptFileError, match=r"demo_003\.h5: "):
                load_episode(path)


@pytest.mark.parametrize("name", list(CHANNEL_PATHS))
def test_flip_in_object_header_is_corrupt_not_missing(
    saved: tuple[Path, Episode], name: str
) -> None:
    """A damaged dataset header is reported as corruption, never as a missing channel."""
    path, _ = saved
    with h5py.File(path, "r") as f:
        header = h5py.h5o.get_info(f[CHANNEL_PATHS[name]].id).addr
    original = path.read_bytes()
    assert original[header : header + 4] == b"OHDR"
    for offset in (header, header + 5, header + 12):
        path.write_bytes(flipped(original, offset))
        with pytest.raises(
            CorruptFileError,
            match=rf"demo_003\.h5: [a-z ]+ reading channel '{name}': ",
        ):
            load_episode(path)


@pytest.fixture(scope="module")
def small_file(tmp_path_factory: pytest.TempPathFactory) -> tuple[bytes, Episode, list[range]]:
    """Bytes of a small saved episode, the episode, and the byte ranges of its data chunks."""
    ep = make_episode(n=12, seed=4)
    path = tmp_path_factory.mktemp("fuzz") / "small.h5"
    save_episode(path, ep)
    chunks = [range(off, off + size) for _, off, size in data_extents(path)]
    return path.read_bytes(), ep, chunks


@FUZZ
@given(where=st.floats(0.0, 1.0, exclude_max=True), mask=st.integers(1, 255))
def test_random_byte_flip_never_returns_wrong_data(
    tmp_path: Path, small_file: tuple[bytes, Episode, list[range]], where: float, mask: int
) -> None:
    """Any single-byte corruption raises CorruptFileError or (in unused bytes) loads identically."""
    data, ep, chunks = small_file
    offset = int(where * len(data))
    path = tmp_path / "flipped.h5"
    path.write_bytes(flipped(data, offset, mask))
    must_fail = offset < 48 or any(offset in r for r in chunks)
    try:
        loaded = load_episode(path)
    except CorruptFileError as err:
        assert str(path) in str(err)
        return
    assert not must_fail, f"corruption at byte {offset} (superblock or data chunk) went unnoticed"
    assert_identical(loaded, ep)


@FUZZ
@given(where=st.floats(0.0, 1.0, exclude_max=True))
def test_random_truncation_is_corrupt(
    tmp_path: Path, small_file: tuple[bytes, Episode, list[range]], where: float
) -> None:
    """A file cut short anywhere is a CorruptFileError naming it."""
    data, _, _ = small_file
    path = tmp_path / "truncated.h5"
    path.write_bytes(data[: int(where * len(data))])
    with pytest.raises(CorruptFileError, match=r"truncated\.h5: "):
        load_episode(path)


@pytest.mark.slow
def test_every_byte_flip_is_detected_or_harmless(
    tmp_path: Path, small_file: tuple[bytes, Episode, list[range]]
) -> None:
    """Exhaustive: flipping each byte of a small file in turn never yields a wrong Episode."""
    data, ep, _ = small_file
    path = tmp_path / "flipped.h5"
    for offset in range(len(data)):
        path.write_bytes(flipped(data, offset))
        try:
            loaded = load_episode(path)
        except CorruptFileError:
            continue
        assert loaded == ep, f"byte {offset}"


# ======================================================================== dataset directories


def manifest(root: Path) -> dict[str, Any]:
    """The parsed dataset.json of a dataset directory."""
    return json.loads((root / MANIFEST_NAME).read_text())


def generations(root: Path) -> list[str]:
    """Names of the episode-file generation subdirectories."""
    return sorted(p.name for p in root.iterdir() if p.is_dir())


@pytest.fixture
def dataset(tmp_path: Path) -> tuple[Path, list[Episode]]:
    """A 3-episode dataset saved to tmp_path/ds."""
    episodes = [make_episode(n=20 + i, seed=i, label=0.25 * (i + 1)) for i in range(3)]
    root = tmp_path / "ds"
    save_dataset(root, episodes, {"task": "wiping", "note": {"nested": [1, 2]}})
    return root, episodes


def test_dataset_round_trip_and_manifest(dataset: tuple[Path, list[Episode]]) -> None:
    """All episodes load identically; the manifest lists label, height, seed, n and each sha256."""
    root, episodes = dataset
    loaded = load_dataset(root)
    assert len(loaded) == 3
    for a, b in zip(loaded, episodes, strict=True):
        assert_identical(a, b)
    doc = manifest(root)
    assert doc["schema"] == "vfil.dataset" and doc["schema_version"] == 1
    assert doc["extra"] == {"task": "wiping", "note": {"nested": [1, 2]}}
    for row, ep in zip(doc["episodes"], episodes, strict=True):
        assert row["f_label_hz"] == ep.meta.f_label_hz
        assert row["board_height_m"] == ep.meta.board_height_m
        assert row["seed"] == ep.meta.seed
        assert row["n_samples"] == ep.n_samples
        file_bytes = (root / row["file"]).read_bytes()
        assert row["sha256"] == hashlib.sha256(file_bytes).hexdigest()
        assert row["size_bytes"] == len(file_bytes)
    assert [Path(r["file"]).name for r in doc["episodes"]] == [
        "episode_000.h5",
        "episode_001.h5",
        "episode_002.h5",
    ]


def test_index_is_lazy(dataset: tuple[Path, list[Episode]]) -> None:
    """open_dataset lists entries without opening episode files; loading then checks each file."""
    root, episodes = dataset
    index = open_dataset(root)
    index.path(1).unlink()
    assert len(index) == 3
    assert [e.f_label_hz for e in index] == [0.25, 0.5, 0.75]
    assert index[2].duration_s == 22 / 500
    assert index.extra["task"] == "wiping"
    assert_identical(index.load(0), episodes[0])
    it = iter_dataset(root)
    assert_identical(next(it), episodes[0])
    with pytest.raises(
        MissingFileError, match=r"episode_001\.h5: listed in dataset\.json but missing"
    ):
        next(it)


def test_sha256_mismatch_names_file(dataset: tuple[Path, list[Episode]]) -> None:
    """A changed episode file fails its manifest sha256 even where HDF5 would not notice."""
    root, _ = dataset
    path = open_dataset(root).path(2)
    with open(path, "ab") as fh:
        fh.write(b"\x00")  # trailing junk: HDF5 itself still reads this file
    with pytest.raises(
        CorruptFileError, match=r"episode_002\.h5: sha256 [0-9a-f]{64} does not match"
    ):
        load_dataset(root)


def test_manifest_must_agree_with_file(dataset: tuple[Path, list[Episode]]) -> None:
    """A manifest row that disagrees with its (intact) file is a CorruptFileError."""
    root, _ = dataset
    doc = manifest(root)
    doc["episodes"][1]["f_label_hz"] = 9.0
    (root / MANIFEST_NAME).write_text(json.dumps(doc))
    with pytest.raises(
        CorruptFileError, match=r"episode_001\.h5: disagrees with dataset\.json: f_label_hz 0\.5"
    ):
        load_dataset(root)


@pytest.mark.parametrize(
    ("mutate", "error", "message"),
    [
        (lambda d: "{broken", CorruptFileError, "not valid JSON"),
        (lambda d: {**d, "schema_version": 2}, SchemaVersionError, "schema_version 2 found"),
        (lambda d: {**d, "schema": "x"}, SchemaVersionError, "schema is 'x'"),
        (
            lambda d: {k: v for k, v in d.items() if k != "episodes"},
            DatasetError,
            "lacks key 'episodes'",
        ),
        (
            lambda d: {**d, "episodes": [{**d["episodes"][0], "file": "../x.h5"}]},
            DatasetError,
            "unsafe file path",
        ),
        (
            lambda d: {**d, "episodes": [{**d["episodes"][0], "sha256": "abc"}]},
            DatasetError,
            "expected 64 lowercase hex",
        ),
        (
            lambda d: {**d, "episodes": [d["episodes"][0], d["episodes"][0]]},
            DatasetError,
            "same file more than once",
        ),
    ],
)
def test_bad_manifest(
    dataset: tuple[Path, list[Episode]], mutate: Any, error: type[Exception], message: str
) -> None:
    """A damaged or foreign manifest is refused with a specific error naming dataset.json."""
    root, _ = dataset
    new = mutate(manifest(root))
    (root / MANIFEST_NAME).write_text(new if isinstance(new, str) else json.dumps(new))
    with pytest.raises(error, match=rf"dataset\.json: .*{message}"):
        open_dataset(root)


def test_no_manifest(tmp_path: Path) -> None:
    """A directory without dataset.json is a MissingFileError."""
    with pytest.raises(MissingFileError, match=r"dataset\.json: no dataset manifest here"):
        load_dataset(tmp_path)


def test_invalid_arguments_write_nothing(tmp_path: Path) -> None:
    """Non-Episode items and non-JSON manifest_extra are refused before anything is written."""
    with pytest.raises(DatasetError, match=r"episodes\[1\] is a str"):
        save_dataset(tmp_path / "a", [make_episode(), "x"])  # type: ignore[list-item]
    with pytest.raises(DatasetError, match="manifest_extra is not JSON-serializable"):
        save_dataset(tmp_path / "b", [make_episode()], {"k": object()})
    with pytest.raises(DatasetError, match="manifest_extra"):
        save_dataset(tmp_path / "c", [make_episode()], {"k": float("nan")})
    assert list(tmp_path.iterdir()) == []


def test_overwrite_replaces_dataset_and_cleans_old_files(
    dataset: tuple[Path, list[Episode]],
) -> None:
    """A successful rewrite replaces the dataset and removes the previous generation."""
    root, _ = dataset
    old_gen = generations(root)
    new = [make_episode(n=15, seed=10)]
    index = save_dataset(root, new)
    assert len(index) == 1 and generations(root) != old_gen and len(generations(root)) == 1
    assert_identical(load_dataset(root)[0], new[0])
    assert sorted(p.name for p in root.iterdir()) == sorted([MANIFEST_NAME, *generations(root)])


def assert_old_dataset_intact(
    root: Path, episodes: list[Episode], manifest_bytes: bytes, gens: list[str]
) -> None:
    """The directory still holds exactly the old dataset, loading completely and identically."""
    assert (root / MANIFEST_NAME).read_bytes() == manifest_bytes
    assert generations(root) == gens
    loaded = load_dataset(root)
    assert len(loaded) == len(episodes)
    for a, b in zip(loaded, episodes, strict=True):
        assert_identical(a, b)


def test_failure_after_first_file_keeps_old_dataset(
    dataset: tuple[Path, list[Episode]], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The writer dying after the first new episode file leaves the previous dataset whole."""
    root, episodes = dataset
    before, gens = (root / MANIFEST_NAME).read_bytes(), generations(root)
    real_save = dataset_directory.save_episode
    calls: list[Path] = []

    def dying_save(path: Any, episode: Episode, **kw: Any) -> Path:
        if calls:
            raise OSError("disk full")
        calls.append(Path(path))
        return real_save(path, episode, **kw)

    monkeypatch.setattr(dataset_directory, "save_episode", dying_save)
    new = [make_episode(n=30, seed=s) for s in (20, 21, 22)]
    with pytest.raises(OSError, match="disk full"):
        save_dataset(root, new)
    assert calls and not calls[0].exists()  # the written first file was rolled back
    monkeypatch.undo()
    assert_old_dataset_intact(root, episodes, before, gens)


def test_invalid_second_episode_keeps_old_dataset(dataset: tuple[Path, list[Episode]]) -> None:
    """An invalid (tampered) second episode aborts the rewrite midway; the old dataset survives."""
    root, episodes = dataset
    before, gens = (root / MANIFEST_NAME).read_bytes(), generations(root)
    bad = make_episode(n=30, seed=31)
    object.__setattr__(bad, "leader_theta", np.full((30, 7), np.nan))
    with pytest.raises(
        DatasetError, match=r"episode_001\.h5: channel 'leader_theta' has non-finite"
    ):
        save_dataset(root, [make_episode(n=30, seed=30), bad, make_episode(n=30, seed=32)])
    assert_old_dataset_intact(root, episodes, before, gens)


def test_failure_at_manifest_commit_keeps_old_dataset(
    dataset: tuple[Path, list[Episode]], monkeypatch: pytest.MonkeyPatch
) -> None:
    """All new files written but the manifest replace failing: the old dataset is still current."""
    root, episodes = dataset
    before, gens = (root / MANIFEST_NAME).read_bytes(), generations(root)

    def failing_replace(src: Any, dst: Any) -> None:
        raise OSError("rename failed")

    real_write = dataset_directory.write_bytes_atomically

    def write_manifest(path: Path, data: bytes) -> None:
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(os, "replace", failing_replace)
            real_write(path, data)

    monkeypatch.setattr(dataset_directory, "write_bytes_atomically", write_manifest)
    with pytest.raises(OSError, match="rename failed"):
        save_dataset(root, [make_episode(n=30, seed=40)])
    assert_old_dataset_intact(root, episodes, before, gens)
    assert sorted(p.name for p in root.iterdir()) == sorted([MANIFEST_NAME, *gens])


def test_crash_leftovers_are_ignored_then_swept(dataset: tuple[Path, list[Episode]]) -> None:
    """Leftovers of a killed writer (partial generation, temp manifest) never affect loading."""
    root, episodes = dataset
    before, gens = (root / MANIFEST_NAME).read_bytes(), generations(root)
    partial = root / "episodes-0123456789ab"
    partial.mkdir()
    (partial / "episode_000.h5").write_bytes(b"half a file")
    (root / ".dataset.json.tmp-deadbeef").write_text("{")
    for a, b in zip(load_dataset(root), episodes, strict=True):
        assert_identical(a, b)
    assert (root / MANIFEST_NAME).read_bytes() == before
    save_dataset(root, episodes[:1])
    assert len(generations(root)) == 1 and generations(root)[0] not in [*gens, partial.name]
    assert not (root / ".dataset.json.tmp-deadbeef").exists()


def test_user_files_are_never_touched(dataset: tuple[Path, list[Episode]]) -> None:
    """Rewriting a dataset leaves files and folders that are not ours alone."""
    root, episodes = dataset
    (root / "README.txt").write_text("notes")
    (root / "plots").mkdir()
    save_dataset(root, episodes)
    assert (root / "README.txt").read_text() == "notes" and (root / "plots").is_dir()


def test_empty_dataset(tmp_path: Path) -> None:
    """A dataset may hold no episodes."""
    save_dataset(tmp_path, [])
    assert load_dataset(tmp_path) == []


def test_append_episode(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Append creates or extends a dataset; a failed append leaves it unchanged."""
    root = tmp_path / "ds"
    eps = [make_episode(n=10 + i, seed=i) for i in range(3)]
    append_episode(root, eps[0])
    save_dataset(root, eps[:1], {"k": 1})
    entry = append_episode(root, eps[1])
    assert entry.file.endswith("episode_001.h5") and entry.seed == 1
    assert open_dataset(root).extra == {"k": 1}
    before = (root / MANIFEST_NAME).read_bytes()
    files_before = sorted(p.relative_to(root) for p in root.rglob("*"))

    def failing(path: Path, data: bytes) -> None:
        raise OSError("no space")

    monkeypatch.setattr(dataset_directory, "write_bytes_atomically", failing)
    with pytest.raises(OSError, match="no space"):
        append_episode(root, eps[2])
    monkeypatch.undo()
    assert (root / MANIFEST_NAME).read_bytes() == before
    assert sorted(p.relative_to(root) for p in root.rglob("*")) == files_before
    append_episode(root, eps[2])
    loaded = load_dataset(root)
    assert len(loaded) == 3
    for a, b in zip(loaded, eps, strict=True):
        assert_identical(a, b)
    assert len(generations(root)) == 1


def test_optional_operator_traces_round_trip(tmp_path) -> None:
    """The operator's target and felt force, when present, are stored, checked and restored."""
    import numpy as np

    from vfil.data import Episode, EpisodeMeta, GroundTruth, load_episode, save_episode

    n = 50
    rng = np.random.default_rng(0)
    arms = {
        name: rng.normal(size=(n, 7))
        for name in (
            "leader_theta",
            "leader_omega",
            "leader_tau",
            "follower_theta",
            "follower_omega",
            "follower_tau",
        )
    }
    gt = GroundTruth(
        contact=np.ones(n, bool),
        hand_position=rng.normal(size=(n, 3)),
        operator_target=rng.normal(size=(n, 3)),
        operator_felt_force=rng.normal(size=(n, 3)),
        eraser_normal_force=rng.uniform(0, 5, size=n),
        felt_gap=rng.normal(scale=1e-3, size=n),
    )
    ep = Episode(
        sample_rate_hz=500.0,
        joint_names=("a", "b", "c", "d", "e", "f", "g"),
        ground_truth=gt,
        meta=EpisodeMeta(f_label_hz=0.6, board_height_m=0.1, seed=1),
        **arms,
    )
    path = save_episode(tmp_path / "e.h5", ep)
    back = load_episode(path)
    assert back == ep
    np.testing.assert_array_equal(back.ground_truth.operator_target, gt.operator_target)
    np.testing.assert_array_equal(back.ground_truth.felt_gap, gt.felt_gap)
    assert back.ground_truth.eraser_normal_force.shape == (n,)
    plain = ep.replace(ground_truth=GroundTruth(contact=gt.contact, hand_position=gt.hand_position))
    assert plain != ep
    assert load_episode(save_episode(tmp_path / "p.h5", plain)).ground_truth.operator_target is None


def test_per_sample_ground_truth_channel_of_the_wrong_shape_is_refused() -> None:
    with pytest.raises(DatasetError, match="felt_gap"):
        GroundTruth(
            contact=np.ones(4, bool),
            hand_position=np.zeros((4, 3)),
            felt_gap=np.zeros((4, 3)),
        )


@pytest.mark.parametrize("count", [None, 5, -1, True, "2"])
def test_the_manifest_episode_count_must_be_present_and_right(tmp_path: Path, count: Any) -> None:
    root = tmp_path / "ds"
    save_dataset(root, [make_episode(n=10, seed=0), make_episode(n=11, seed=1)])
    manifest = root / "dataset.json"
    doc = json.loads(manifest.read_text())
    assert doc["n_episodes"] == 2
    if count is None:
        del doc["n_episodes"]
    else:
        doc["n_episodes"] = count
    manifest.write_text(json.dumps(doc))
    with pytest.raises(DatasetError, match="n_episodes"):
        open_dataset(root)


def test_a_write_that_hits_a_full_disk_is_an_os_error_and_leaves_nothing(tmp_path: Path) -> None:
    """libhdf5 writing to a full disk crashes or dumps its error stack; the file is built in
    memory, so the write fails as a plain OSError (here EFBIG: a file-size limit in a child
    process stands in for a full disk, without root) and the temporary file is gone."""
    import subprocess
    import sys

    script = f"""
import resource, signal, sys
sys.path.insert(0, {str(Path(__file__).parent)!r})
from test_storage import make_episode
from vfil.data import save_dataset
episode = make_episode(n=20000, seed=0)
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000))
try:
    save_dataset({str(tmp_path / "ds")!r}, [episode], compression=None)
except OSError as exc:
    print("OSError", exc.errno)
"""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split() == ["OSError", "27"]  # EFBIG, with its errno: one clear line
    leftovers = [p.name for p in (tmp_path / "ds").rglob("*") if p.is_file()]
    assert not [n for n in leftovers if n.endswith((".h5", ".json")) or ".tmp" in n]
