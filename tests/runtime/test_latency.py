"""The tracking-lag estimator on known delays, and its cache."""

import json

import numpy as np
import pytest

from vfil.runtime.latency import LagCache, lag_key, motion_joints, tracking_lag_s

TS = 0.002


def wiping(t: np.ndarray, f_hz: float) -> np.ndarray:
    """Two joints of a wiping-like motion with harmonics and an offset (rad)."""
    w = 2 * np.pi * f_hz * t
    j1 = 0.12 * np.sin(w) + 0.02 * np.sin(3 * w + 0.4) + 0.3
    j7 = 0.15 * np.sin(w + 0.2) + 0.01 * np.cos(2 * w)
    return np.stack([j1, j7], axis=1)


@pytest.mark.parametrize("f_hz", [0.2, 0.6, 1.4])
@pytest.mark.parametrize("delay_s", [0.0, 0.0033, 0.0071, 0.0125, -0.004])
def test_lag_of_a_known_delay_comes_out_right(f_hz, delay_s):
    t = np.arange(round(3 / f_hz / TS)) * TS
    reference = wiping(t, f_hz)
    response = 0.97 * wiping(t - delay_s, f_hz) - 0.01  # a little gain error and sag
    lag = tracking_lag_s(reference, response, TS, max_lag_s=0.05)
    assert lag == pytest.approx(delay_s, abs=5e-5)


def test_lag_survives_encoder_quantization_and_noise():
    rng = np.random.default_rng(0)
    t = np.arange(4000) * TS
    reference = wiping(t, 1.0)
    q = 2 * np.pi / 4096
    response = np.round(wiping(t - 0.006, 1.0) / q) * q + rng.normal(0, 5e-4, (4000, 2))
    assert tracking_lag_s(reference, response, TS) == pytest.approx(0.006, abs=3e-4)


def test_lag_needs_enough_samples():
    with pytest.raises(ValueError, match="too few"):
        tracking_lag_s(np.zeros(50), np.zeros(50), TS, max_lag_s=0.1)


def test_motion_joints_are_the_moving_ones():
    x = np.zeros((100, 7))
    x[:, 0] = np.linspace(0, 1, 100)
    x[:, 5] = np.linspace(0, 0.5, 100)
    x[:, 3] = np.linspace(0, 0.1, 100)
    assert motion_joints(x) == (0, 5)
    with pytest.raises(ValueError, match="does not move"):
        motion_joints(np.zeros((10, 7)))


def test_cache_stores_by_key_and_survives_other_versions(tmp_path):
    path = tmp_path / "lag.json"
    cache = LagCache(path)
    a = lag_key({"rig": {"kp": [1, 2]}, "f_label_hz": 0.6})
    b = lag_key({"rig": {"kp": [1, 2]}, "f_label_hz": 1.4})
    assert a != b and a == lag_key({"f_label_hz": 0.6, "rig": {"kp": [1, 2]}})
    assert cache.get(a) is None
    cache.put(a, {"lag_s": 0.003})
    cache.put(b, {"lag_s": 0.007})
    assert LagCache(path).get(a)["lag_s"] == 0.003 and LagCache(path).get(b)["lag_s"] == 0.007
    assert not list(tmp_path.glob(".*tmp"))  # the atomic writer left nothing behind
    path.write_text(json.dumps({"version": 0, "entries": {a: {"lag_s": 1.0}}}))
    assert cache.get(a) is None  # another version's cache is not trusted
    path.write_text("{not json")
    with pytest.raises(ValueError, match="unreadable"):
        cache.get(a)
