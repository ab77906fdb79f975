"""ChannelScaler: fitting, round trips, constant channels and refusals."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from vfil.model import ChannelScaler
from vfil.model.scaling import DEFAULT_STD_FLOOR


def _data(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    xs = rng.normal(3.0, 2.0, (500, 22))
    ys = rng.normal(-1.0, 0.5, (500, 42))
    return xs, ys


def test_fit_gives_zero_mean_unit_std_on_the_training_data() -> None:
    xs, ys = _data()
    scaler = ChannelScaler.fit(xs, ys)
    zx, zy = scaler.transform_input(xs), scaler.transform_output(ys)
    np.testing.assert_allclose(zx.mean(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(zx.std(axis=0), 1.0, rtol=1e-12)
    np.testing.assert_allclose(zy.mean(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(zy.std(axis=0), 1.0, rtol=1e-12)
    assert scaler.num_samples == 500
    assert (scaler.input_size, scaler.output_size) == (22, 42)


def test_episode_lists_equal_the_concatenated_array() -> None:
    xs, ys = _data()
    a = ChannelScaler.fit(xs, ys)
    b = ChannelScaler.fit([xs[:100], xs[100:]], [ys[:321], ys[321:]])
    np.testing.assert_allclose(b.input_mean, a.input_mean, rtol=1e-13)
    np.testing.assert_allclose(b.output_std, a.output_std, rtol=1e-13)
    c = ChannelScaler.fit(xs.reshape(20, 25, 22), ys.reshape(5, 100, 42))
    np.testing.assert_allclose(c.input_std, a.input_std, rtol=1e-13)


def test_inverse_round_trip_and_float32_kept() -> None:
    xs, ys = _data()
    scaler = ChannelScaler.fit(xs, ys)
    np.testing.assert_allclose(scaler.inverse_transform_input(scaler.transform_input(xs)), xs)
    np.testing.assert_allclose(scaler.inverse_transform_output(scaler.transform_output(ys)), ys)
    z32 = scaler.transform_input(xs.astype(np.float32))
    assert z32.dtype == np.float32
    assert scaler.transform_input(np.ones((2, 22), dtype=np.int64)).dtype == np.float64


@settings(max_examples=40, deadline=None)
@given(
    mean=st.floats(-1e3, 1e3),
    log_std=st.floats(-3, 3),
    seed=st.integers(0, 2**16),
)
def test_round_trip_property(mean: float, log_std: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    xs = rng.normal(mean, 10.0**log_std, (50, 22))
    ys = rng.normal(-mean, 10.0**log_std, (50, 42))
    scaler = ChannelScaler.fit(xs, ys)
    back = scaler.inverse_transform_output(scaler.transform_output(ys))
    np.testing.assert_allclose(back, ys, rtol=1e-9, atol=1e-9 * (abs(mean) + 1.0))


def test_constant_channel_uses_the_floor_and_maps_to_zero() -> None:
    xs, ys = _data()
    xs[:, 2] = 0.7  # e.g. the locked 3rd joint
    ys[:, 40] = -4.0
    scaler = ChannelScaler.fit(xs, ys)
    assert scaler.input_std[2] == DEFAULT_STD_FLOOR
    assert scaler.output_std[40] == DEFAULT_STD_FLOOR
    z = scaler.transform_input(xs)
    assert np.isfinite(z).all()
    np.testing.assert_array_equal(z[:, 2], 0.0)  # exact mean of a constant
    np.testing.assert_allclose(scaler.inverse_transform_input(z)[:, 2], 0.7)
    assert ChannelScaler.fit(xs, ys, std_floor=0.5).input_std[2] == 0.5


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_training_data_is_refused(bad: float) -> None:
    xs, ys = _data()
    xs[17, 5] = bad
    with pytest.raises(
        ValueError, match=r"inputs\[0\] has a non-finite value at row/channel \(17, 5\)"
    ):
        ChannelScaler.fit(xs, ys)
    xs[17, 5] = 0.0
    ys[3, 41] = bad
    with pytest.raises(ValueError, match=r"outputs\[1\].*\(2, 41\)"):  # row 2 of episode 1
        ChannelScaler.fit(xs, [ys[:1], ys[1:]])


def test_bad_fit_inputs_are_refused() -> None:
    xs, ys = _data()
    with pytest.raises(ValueError, match="empty"):
        ChannelScaler.fit([], ys)
    with pytest.raises(ValueError, match="no samples"):
        ChannelScaler.fit(xs[:0], ys)
    with pytest.raises(ValueError, match=r"inputs\[1\] must have shape \(\.\.\., 22\)"):
        ChannelScaler.fit([xs, xs[:, :21]], ys)


def test_non_finite_or_misshapen_transform_input_is_refused() -> None:
    xs, ys = _data()
    scaler = ChannelScaler.fit(xs, ys)
    x = xs[:3].copy()
    x[1, 4] = np.nan
    with pytest.raises(ValueError, match=r"transform_input: non-finite value at index \(1, 4\)"):
        scaler.transform_input(x)
    with pytest.raises(
        ValueError, match=r"inverse_transform_output: expected shape \(\.\.\., 42\)"
    ):
        scaler.inverse_transform_output(np.zeros((3, 22)))


def test_non_finite_or_non_positive_statistics_are_refused() -> None:
    scaler = ChannelScaler.fit(*_data())
    d = scaler.to_dict()
    for field, value, msg in [
        ("input_mean", np.nan, "input_mean has a non-finite value at channel 3"),
        ("output_std", np.inf, "output_std has a non-finite value at channel 3"),
        ("input_std", 0.0, "input_std must be > 0, channel 3"),
        ("output_std", -1.0, "output_std must be > 0, channel 3"),
    ]:
        bad = dict(d)
        bad[field] = list(d[field])
        bad[field][3] = value
        with pytest.raises(ValueError, match=msg):
            ChannelScaler.from_dict(bad)
    with pytest.raises(ValueError, match="std_floor"):
        ChannelScaler.fit(*_data(), std_floor=0.0)
    with pytest.raises(ValueError, match="differ"):
        ChannelScaler.from_dict({**d, "input_std": d["input_std"][:-1]})


def test_dict_and_tensor_round_trips_are_exact() -> None:
    scaler = ChannelScaler.fit(*_data())
    via_json = ChannelScaler.from_dict(json.loads(json.dumps(scaler.to_dict())))
    assert via_json.equals(scaler)
    tensors = scaler.to_tensors()
    assert all(t.dtype == torch.float64 for t in tensors.values())
    assert ChannelScaler.from_tensors(tensors, scaler.metadata()).equals(scaler)
    with pytest.raises(ValueError, match="missing tensors"):
        ChannelScaler.from_tensors({"input_mean": tensors["input_mean"]}, {})
    with pytest.raises(ValueError, match="input_size=21"):
        ChannelScaler.from_tensors(tensors, {**scaler.metadata(), "input_size": 21})


def test_statistics_are_read_only_copies() -> None:
    xs, ys = _data()
    scaler = ChannelScaler.fit(xs, ys)
    with pytest.raises(ValueError):
        scaler.input_mean[0] = 1.0
    mean = np.zeros(22)
    s = ChannelScaler(
        input_mean=mean, input_std=np.ones(22), output_mean=np.zeros(42), output_std=np.ones(42)
    )
    mean[0] = 5.0
    assert s.input_mean[0] == 0.0
