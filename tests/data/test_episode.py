"""Tests of the in-memory Episode: validation, coercion, immutability, accessors and errors."""

from __future__ import annotations

import dataclasses
import pickle
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vfil.data import (
    ARM_CHANNELS,
    ARMS,
    CHANNEL_UNITS,
    DEFAULT_JOINT_NAMES,
    GROUND_TRUTH_CHANNELS,
    OPTIONAL_GROUND_TRUTH_CHANNELS,
    CorruptFileError,
    DatasetError,
    Episode,
    EpisodeMeta,
    GroundTruth,
    MissingChannelError,
    SchemaVersionError,
)


def make_kwargs(n: int = 100, n_joints: int = 7, seed: int = 0) -> dict[str, Any]:
    """Constructor arguments of a valid random episode with n samples of n_joints joints."""
    rng = np.random.default_rng(seed)
    names = DEFAULT_JOINT_NAMES if n_joints == 7 else tuple(f"q{i}" for i in range(n_joints))
    kwargs: dict[str, Any] = {name: rng.standard_normal((n, n_joints)) for name in ARM_CHANNELS}
    kwargs.update(
        sample_rate_hz=500.0,
        joint_names=names,
        ground_truth=GroundTruth(
            contact=rng.random(n) < 0.5, hand_position=rng.standard_normal((n, 3))
        ),
        meta=EpisodeMeta(
            f_label_hz=0.5,
            board_height_m=0.12,
            seed=seed,
            phases={"approach": (0, n // 4), "wipe": (n // 4, n)},
            extra={"operator": "sine", "amplitude_m": 0.05, "cycles": 3, "real": False},
        ),
    )
    return kwargs


def make_episode(n: int = 100, n_joints: int = 7, seed: int = 0) -> Episode:
    """A valid random episode."""
    return Episode(**make_kwargs(n, n_joints, seed))


# ------------------------------------------------------------------------ valid construction


def test_valid_episode_accessors() -> None:
    """n_samples, n_joints, duration (s), arm(), channel(), phase() and time_s agree with inputs."""
    kw = make_kwargs(n=1000)
    ep = Episode(**kw)
    assert ep.n_samples == 1000
    assert ep.n_joints == 7
    assert ep.duration_s == pytest.approx(2.0)
    np.testing.assert_array_equal(ep.time_s[:3], [0.0, 0.002, 0.004])
    theta, omega, tau = ep.arm("follower")
    np.testing.assert_array_equal(theta, kw["follower_theta"])
    np.testing.assert_array_equal(omega, kw["follower_omega"])
    np.testing.assert_array_equal(tau, kw["follower_tau"])
    assert ep.arm("leader")[2] is ep.leader_tau
    assert ep.channel("hand_position") is ep.ground_truth.hand_position
    assert ep.phase("wipe") == slice(250, 1000)
    with pytest.raises(ValueError, match="arm must be one of"):
        ep.arm("middle")
    with pytest.raises(ValueError, match="unknown channel"):
        ep.channel("leader_accel")
    with pytest.raises(KeyError, match="no phase 'press'"):
        ep.phase("press")


def test_channel_constants() -> None:
    """Six arm channels, two ground-truth channels and two optional ones, each with a unit."""
    assert len(ARM_CHANNELS) == 6
    assert ARMS == ("leader", "follower")
    assert set(CHANNEL_UNITS) == (
        set(ARM_CHANNELS) | set(GROUND_TRUTH_CHANNELS) | set(OPTIONAL_GROUND_TRUTH_CHANNELS)
    )
    assert CHANNEL_UNITS["follower_omega"] == "rad/s"
    assert CHANNEL_UNITS["hand_position"] == "m"


def test_coerces_dtypes_and_copies_inputs() -> None:
    """Int/list inputs become float64 copies; later edits of the caller's arrays do not leak in."""
    kw = make_kwargs(n=5, n_joints=2)
    kw["leader_theta"] = [[1, 2], [3, 4], [5, 6], [7, 8], [9, 10]]
    source = np.ones((5, 2), dtype=np.float32)
    kw["follower_tau"] = source
    kw["joint_names"] = ["a", "b"]
    kw["ground_truth"] = GroundTruth(contact=[0, 1, 1, 0, 1], hand_position=np.zeros((5, 3)))
    ep = Episode(**kw)
    assert ep.leader_theta.dtype == np.float64
    assert ep.follower_tau.dtype == np.float64
    assert ep.joint_names == ("a", "b")
    assert ep.ground_truth.contact.dtype == np.bool_
    assert ep.ground_truth.contact.tolist() == [False, True, True, False, True]
    source[:] = 99.0
    assert np.all(ep.follower_tau == 1.0)
    assert source.flags.writeable  # the caller's array is not frozen


def test_immutable() -> None:
    """Fields cannot be reassigned and arrays, phases and extra cannot be written."""
    ep = make_episode(n=10)
    with pytest.raises(dataclasses.FrozenInstanceError):
        ep.leader_theta = np.zeros((10, 7))  # type: ignore[misc]
    for name in ARM_CHANNELS:
        with pytest.raises(ValueError, match="read-only"):
            getattr(ep, name)[0, 0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        ep.ground_truth.contact[0] = True
    with pytest.raises(ValueError, match="read-only"):
        ep.ground_truth.hand_position[0, 0] = 1.0
    with pytest.raises(TypeError):
        ep.meta.phases["new"] = (0, 1)  # type: ignore[index]
    with pytest.raises(TypeError):
        ep.meta.extra["new"] = 1  # type: ignore[index]


def test_meta_copies_mappings_and_coerces_numpy_scalars() -> None:
    """Phases/extra are copied; numpy scalars become plain Python values of the right type."""
    phases = {"approach": (np.int64(0), np.int32(5))}
    extra = {"i": np.int64(3), "f": np.float32(0.5), "b": np.bool_(True), "s": "x"}
    meta = EpisodeMeta(
        f_label_hz=np.float64(1.0), board_height_m=0, seed=np.uint8(4), phases=phases, extra=extra
    )
    phases["late"] = (1, 2)
    assert dict(meta.phases) == {"approach": (0, 5)}
    assert [type(v) for v in meta.extra.values()] == [int, float, bool, str]
    assert type(meta.seed) is int and type(meta.f_label_hz) is float
    assert meta.to_dict()["phases"] == {"approach": [0, 5]}


def test_equality_is_by_value() -> None:
    """Equal data compares equal; one changed sample, label or name makes it unequal."""
    a, b = make_episode(seed=1), make_episode(seed=1)
    assert a == b and a is not b
    changed = a.leader_omega.copy()
    changed[3, 4] += 1e-12
    assert a != a.replace(leader_omega=changed)
    assert a != a.replace(meta=dataclasses.replace(a.meta, f_label_hz=0.6))
    assert a != a.replace(joint_names=("x", *a.joint_names[1:]))
    assert a != "episode"
    with pytest.raises(TypeError):
        hash(a)


def test_replace_revalidates() -> None:
    """Episode.replace() runs validation again."""
    ep = make_episode(n=10)
    with pytest.raises(DatasetError, match=r"channel 'leader_tau' has shape \(9, 7\)"):
        ep.replace(leader_tau=np.zeros((9, 7)))


def test_repr_is_short() -> None:
    """repr summarises instead of dumping arrays."""
    text = repr(make_episode(n=5000))
    assert "n_samples=5000" in text and len(text) < 400


# ------------------------------------------------------------------------ invalid construction


@pytest.mark.parametrize("name", ARM_CHANNELS)
def test_shape_mismatch_names_channel(name: str) -> None:
    """A channel with a wrong number of joints names itself, the found and the expected shape."""
    kw = make_kwargs(n=1000)
    kw[name] = np.zeros((1000, 6))
    with pytest.raises(DatasetError) as info:
        Episode(**kw)
    assert str(info.value) == f"channel {name!r} has shape (1000, 6), expected (1000, 7)"


def test_sample_count_mismatch() -> None:
    """Channels of different lengths are rejected; 1-D channels too."""
    kw = make_kwargs(n=50)
    kw["follower_omega"] = np.zeros((49, 7))
    with pytest.raises(
        DatasetError, match=r"'follower_omega' has shape \(49, 7\), expected \(50, 7\)"
    ):
        Episode(**kw)
    kw = make_kwargs(n=50)
    kw["leader_theta"] = np.zeros(50)
    with pytest.raises(DatasetError, match=r"'leader_theta' has shape \(50,\)"):
        Episode(**kw)


def test_ground_truth_shape_mismatch() -> None:
    """Ground truth must have as many samples as the arm channels, and 3 position columns."""
    kw = make_kwargs(n=20)
    kw["ground_truth"] = GroundTruth(contact=np.zeros(19, bool), hand_position=np.zeros((19, 3)))
    with pytest.raises(DatasetError, match=r"'contact' has shape \(19,\), expected \(20,\)"):
        Episode(**kw)
    with pytest.raises(
        DatasetError, match=r"'hand_position' has shape \(5, 2\), expected \(5, 3\)"
    ):
        GroundTruth(contact=np.zeros(5, bool), hand_position=np.zeros((5, 2)))


@pytest.mark.parametrize("name", ARM_CHANNELS)
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_names_channel_and_first_sample(name: str, bad: float) -> None:
    """NaN/inf anywhere names the channel and the first bad sample index (and column)."""
    kw = make_kwargs(n=30)
    arr = np.array(kw[name])
    arr[17, 3] = bad
    arr[25, 0] = bad
    kw[name] = arr
    with pytest.raises(DatasetError) as info:
        Episode(**kw)
    assert str(info.value) == (
        f"channel {name!r} has non-finite value {float(bad)!r} at sample 17, column 3"
    )


def test_non_finite_hand_position() -> None:
    """Ground truth is checked for finiteness too."""
    hand = np.zeros((4, 3))
    hand[2, 1] = np.nan
    with pytest.raises(DatasetError, match="'hand_position' has non-finite value nan at sample 2"):
        GroundTruth(contact=np.zeros(4, bool), hand_position=hand)


def test_bad_dtypes() -> None:
    """Complex, string and object arrays are rejected rather than silently converted."""
    for bad in (np.zeros((3, 7), complex), np.full((3, 7), "1.0"), [[1, 2], [3]]):
        kw = make_kwargs(n=3)
        kw["leader_omega"] = bad
        with pytest.raises(DatasetError, match="channel 'leader_omega'"):
            Episode(**kw)


def test_contact_must_be_boolean() -> None:
    """Contact values other than 0/1 name the first bad sample."""
    with pytest.raises(DatasetError, match=r"'contact' must be boolean \(0/1\), got 2 at sample 1"):
        GroundTruth(contact=np.array([0, 2, 1]), hand_position=np.zeros((3, 3)))


def test_empty_episode_rejected() -> None:
    """An episode needs at least one sample."""
    with pytest.raises(DatasetError, match="no samples"):
        make_episode(n=0)


@pytest.mark.parametrize("label", [0.0, -0.5, np.nan, np.inf, True, "1.0"])
def test_label_must_be_positive_finite(label: object) -> None:
    """The frequency label must be a finite real number > 0."""
    with pytest.raises(DatasetError, match="f_label_hz"):
        EpisodeMeta(f_label_hz=label, board_height_m=0.1, seed=0)  # type: ignore[arg-type]


@pytest.mark.parametrize("rate", [0.0, -500.0, np.nan])
def test_sample_rate_must_be_positive(rate: float) -> None:
    """The sample rate must be finite and > 0."""
    kw = make_kwargs(n=5)
    kw["sample_rate_hz"] = rate
    with pytest.raises(DatasetError, match="sample_rate_hz"):
        Episode(**kw)


def test_other_meta_fields() -> None:
    """Height must be finite; seed an int64 integer; extra only JSON scalars with finite floats."""
    with pytest.raises(DatasetError, match="board_height_m must be finite"):
        EpisodeMeta(f_label_hz=1.0, board_height_m=np.inf, seed=0)
    with pytest.raises(DatasetError, match="seed must be an integer"):
        EpisodeMeta(f_label_hz=1.0, board_height_m=0.0, seed=1.5)  # type: ignore[arg-type]
    with pytest.raises(DatasetError, match="seed must fit in int64"):
        EpisodeMeta(f_label_hz=1.0, board_height_m=0.0, seed=2**63)
    with pytest.raises(DatasetError, match=r"extra\['gains'\] must be str, int, float or bool"):
        EpisodeMeta(f_label_hz=1.0, board_height_m=0.0, seed=0, extra={"gains": [1, 2]})
    with pytest.raises(DatasetError, match=r"extra\['k'\] must be finite"):
        EpisodeMeta(f_label_hz=1.0, board_height_m=0.0, seed=0, extra={"k": float("nan")})
    with pytest.raises(DatasetError, match="extra key must be a str"):
        EpisodeMeta(f_label_hz=1.0, board_height_m=0.0, seed=0, extra={1: "x"})  # type: ignore[dict-item]


@pytest.mark.parametrize(
    ("phases", "message"),
    [
        ({"wipe": (60, 40)}, r"phase 'wipe' is \[60, 40\), expected 0 <= start <= stop"),
        ({"wipe": (-1, 40)}, r"phase 'wipe' is \[-1, 40\), expected 0 <= start <= stop"),
        ({"wipe": (10, 101)}, r"phase 'wipe' is \[10, 101\), beyond the episode's 100 samples"),
        ({"wipe": (1.0, 5)}, r"phase 'wipe' start must be an integer"),
        ({"wipe": (1, 2, 3)}, r"phase 'wipe' must be a \(start, stop\) pair"),
        ({"": (1, 2)}, r"phase name must not be empty"),
    ],
)
def test_inconsistent_phases(phases: dict[str, Any], message: str) -> None:
    """Phase bounds must satisfy 0 <= start <= stop <= n_samples."""
    kw = make_kwargs(n=100)
    with pytest.raises(DatasetError, match=message):
        kw["meta"] = dataclasses.replace(kw["meta"], phases=phases)
        Episode(**kw)


def test_empty_and_full_phases_allowed() -> None:
    """Empty phases and a phase spanning all samples are valid."""
    kw = make_kwargs(n=100)
    kw["meta"] = dataclasses.replace(kw["meta"], phases={"grasp": (7, 7), "all": (0, 100)})
    assert Episode(**kw).phase("all") == slice(0, 100)


@pytest.mark.parametrize("names", [("a", "a", "b"), ("a", "", "b"), ("a", "b\x00", "c"), ()])
def test_bad_joint_names(names: tuple[str, ...]) -> None:
    """Joint names must be non-empty, unique, NUL-free, and one per column."""
    kw = make_kwargs(n=4, n_joints=3)
    kw["joint_names"] = names
    with pytest.raises(DatasetError, match="joint"):
        Episode(**kw)


def test_joint_count_must_match_columns() -> None:
    """A joint-name tuple of the wrong length is a shape error on the first channel."""
    kw = make_kwargs(n=4, n_joints=3)
    kw["joint_names"] = ("a", "b")
    with pytest.raises(DatasetError, match=r"'leader_theta' has shape \(4, 3\), expected \(4, 2\)"):
        Episode(**kw)


def test_validate_catches_tampering() -> None:
    """validate() re-checks an instance altered behind the frozen dataclass's back."""
    ep = make_episode(n=10)
    bad = np.array(ep.follower_theta)
    bad[4, 1] = np.nan
    object.__setattr__(ep, "follower_theta", bad)
    with pytest.raises(DatasetError, match="'follower_theta' has non-finite value nan at sample 4"):
        ep.validate()


# ------------------------------------------------------------------------ errors


def test_error_hierarchy_and_path() -> None:
    """Errors are ValueErrors, carry problem and file, survive pickling, and at() adds the file."""
    for cls in (SchemaVersionError, MissingChannelError, CorruptFileError):
        assert issubclass(cls, DatasetError)
    assert issubclass(DatasetError, ValueError)
    err = MissingChannelError("missing channel 'x'")
    located = err.at("demo_003.h5")
    assert type(located) is MissingChannelError
    assert str(located) == "demo_003.h5: missing channel 'x'"
    assert located.path == "demo_003.h5" and located.problem == "missing channel 'x'"
    clone = pickle.loads(pickle.dumps(located))
    assert type(clone) is MissingChannelError and str(clone) == str(located)


# ------------------------------------------------------------------------ properties


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(1, 60),
    n_joints=st.integers(1, 9),
    seed=st.integers(0, 2**32 - 1),
    cut=st.floats(0.0, 1.0),
)
def test_valid_random_episodes(n: int, n_joints: int, seed: int, cut: float) -> None:
    """Random valid shapes construct, keep their values exactly, and report consistent sizes."""
    kw = make_kwargs(n, n_joints, seed)
    k = int(cut * n)
    kw["meta"] = dataclasses.replace(kw["meta"], phases={"a": (0, k), "b": (k, n)})
    ep = Episode(**kw)
    assert ep.n_samples == n and ep.n_joints == n_joints
    assert ep.duration_s == n / 500.0
    for name in ARM_CHANNELS:
        assert getattr(ep, name).tobytes() == np.asarray(kw[name]).tobytes()
        assert not getattr(ep, name).flags.writeable


@settings(max_examples=40, deadline=None)
@given(n=st.integers(2, 40), row=st.data(), bad=st.sampled_from([np.nan, np.inf, -np.inf]))
def test_any_non_finite_value_is_found(n: int, row: st.DataObject, bad: float) -> None:
    """Wherever a single non-finite value lands, the error names its channel and sample."""
    name = row.draw(st.sampled_from(ARM_CHANNELS))
    i, j = row.draw(st.integers(0, n - 1)), row.draw(st.integers(0, 6))
    kw = make_kwargs(n)
    arr = np.array(kw[name])
    arr[i, j] = bad
    kw[name] = arr
    with pytest.raises(DatasetError, match=rf"channel '{name}' .* at sample {i}, column {j}$"):
        Episode(**kw)


def test_ground_truth_is_optional_but_must_be_ground_truth_when_given() -> None:
    """None is an episode recorded on real arms; anything else than a GroundTruth is refused."""
    kw = make_kwargs(n=20)
    ep = Episode(**{**kw, "ground_truth": None})
    assert not ep.has_ground_truth and make_episode(20).has_ground_truth
    assert ep != Episode(**kw)
    with pytest.raises(DatasetError, match="no ground-truth channel 'hand_position'"):
        ep.channel("hand_position")
    with pytest.raises(DatasetError, match="must be a GroundTruth or None, got dict"):
        Episode(**{**kw, "ground_truth": {"contact": np.zeros(20, bool)}})
