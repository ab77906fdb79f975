"""The evaluation's runtime wiring: the offset guard for both methods, the tempo servo for VFIL."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).parents[1] / "train"))  # the training tests' helpers
from train_testing import SMALL_GRID, smoke_config, write_dataset

from vfil.eval.protocol import (
    Sources,
    demonstrated_offset_rad,
    guard_slow_factor,
    guard_speed_factor,
    make_leader,
)
from vfil.eval.trial import TrialSpec
from vfil.runtime.interpolation import DEFAULT_OFFSET_GUARD, DEFAULT_TEMPO_GAIN, RuntimeConfig
from vfil.train import train


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Path]]:
    root = tmp_path_factory.mktemp("wiring")
    data = write_dataset(root / "data", SMALL_GRID, duration_s=1.0)
    torch.set_num_threads(1)
    out = {}
    for method in ("vfil", "cfil"):
        train(data, root / method, method, smoke_config(max_epochs=1, val_demos=2), progress=False)
        out[method] = root / method / "best"
    return data, out


def _leader(
    runs, method: str, runtime: RuntimeConfig, dataset: bool = True, f_label_hz: float = 1.4
):
    data, checkpoints = runs
    sources = Sources(
        vfil_checkpoint=checkpoints["vfil"],
        cfil_checkpoint=checkpoints["cfil"],
        dataset=data if dataset else None,
        runtime=runtime,
    )
    return make_leader(TrialSpec(method, 0.10, f_label_hz, 0, 7), sources, 0.002)


def test_the_defaults_guard_both_methods_and_time_vfil_alone(runs) -> None:
    assert (DEFAULT_OFFSET_GUARD, DEFAULT_TEMPO_GAIN) == (1.0, 0.5)
    runtime = RuntimeConfig(lead=0.0)  # a fixed lead: nothing to measure
    bound = demonstrated_offset_rad(runs[0])
    vfil = _leader(runs, "vfil", runtime)
    cfil = _leader(runs, "cfil", runtime)
    np.testing.assert_array_equal(vfil.offset_limit_rad, bound)
    np.testing.assert_array_equal(cfil.offset_limit_rad, bound)
    assert vfil.tempo_gain == 0.5 and cfil.tempo_gain == 0.0
    assert "tempo" in vfil.diagnostics() and "tempo" not in cfil.diagnostics()
    wide = _leader(runs, "cfil", RuntimeConfig(lead=0.0, offset_guard=2.5))
    np.testing.assert_allclose(wide.offset_limit_rad, 2.5 * bound)


def test_off_is_the_previous_runtime_and_a_guard_needs_the_data(runs) -> None:
    off = RuntimeConfig(lead=0.0, offset_guard=0.0, tempo_gain=0.0)
    for method in ("vfil", "cfil"):
        leader = _leader(runs, method, off, dataset=False)
        assert leader.offset_limit_rad is None and leader.tempo_gain == 0.0
    with pytest.raises(ValueError, match="give --data"):
        _leader(runs, "vfil", RuntimeConfig(lead=0.0), dataset=False)


def test_speed_scaling_widens_vfils_bound_beyond_the_fastest_demonstration_only(runs) -> None:
    data = runs[0]  # labels 0.4, 0.6 and 0.8 Hz
    assert guard_speed_factor(1.4, data) == pytest.approx(1.75)
    assert guard_speed_factor(0.8, data) == guard_speed_factor(0.2, data) == 1.0
    bound = demonstrated_offset_rad(data)
    speed = RuntimeConfig(lead=0.0, guard_scaling="speed", offset_guard=2.0)
    np.testing.assert_allclose(_leader(runs, "vfil", speed).offset_limit_rad, 3.5 * bound)
    for f in (0.2, 0.6, 0.8):  # at and below the demonstrated speeds: the fixed bound
        leader = _leader(runs, "vfil", speed, f_label_hz=f)
        np.testing.assert_array_equal(leader.offset_limit_rad, 2.0 * bound)
    # CFIL's motion keeps the demonstrations' speed whatever its label: its bound stays
    np.testing.assert_array_equal(_leader(runs, "cfil", speed).offset_limit_rad, 2.0 * bound)


def test_slow_scaling_narrows_vfils_bound_below_the_slowest_demonstration_only(runs) -> None:
    """The default: VFIL's bound × min(1, f / f_slowest), so at 0.2 Hz half the fixed bound on
    0.4–0.8 Hz data; at and above 0.4 Hz, and for CFIL, the fixed bound bit for bit."""
    data = runs[0]  # labels 0.4, 0.6 and 0.8 Hz
    assert RuntimeConfig().guard_scaling == "slow"
    assert guard_slow_factor(0.2, data) == pytest.approx(0.5)
    assert guard_slow_factor(0.1, data) == pytest.approx(0.25)
    assert guard_slow_factor(0.4, data) == guard_slow_factor(1.4, data) == 1.0
    bound = demonstrated_offset_rad(data)
    slow = RuntimeConfig(lead=0.0, offset_guard=2.0)
    np.testing.assert_allclose(
        _leader(runs, "vfil", slow, f_label_hz=0.3).offset_limit_rad, 1.5 * bound
    )
    for f in (0.4, 0.6, 1.4):
        leader = _leader(runs, "vfil", slow, f_label_hz=f)
        np.testing.assert_array_equal(leader.offset_limit_rad, 2.0 * bound)
    np.testing.assert_array_equal(
        _leader(runs, "cfil", slow, f_label_hz=0.2).offset_limit_rad, 2.0 * bound
    )
    fixed = RuntimeConfig(lead=0.0, offset_guard=2.0, guard_scaling="fixed")
    np.testing.assert_array_equal(
        _leader(runs, "vfil", fixed, f_label_hz=0.2).offset_limit_rad, 2.0 * bound
    )


def test_the_tempo_limit_reaches_the_servo_and_bad_settings_are_refused(runs) -> None:
    leader = _leader(runs, "vfil", RuntimeConfig(lead=0.0, tempo_limit=1.6, tempo_first_gain=1))
    assert leader.tempo_limit == 1.6 and leader._tempo.limit == 1.6
    assert leader._tempo.first_gain == 1
    assert _leader(runs, "vfil", RuntimeConfig(lead=0.0))._tempo.first_gain is None
    assert RuntimeConfig().to_dict()["tempo_limit"] == 2.0
    assert RuntimeConfig().to_dict()["guard_scaling"] == "slow"
    for bad in (1.0, 0.5, float("inf"), True):
        with pytest.raises(ValueError, match="tempo_limit"):
            RuntimeConfig(tempo_limit=bad)
    with pytest.raises(ValueError, match="guard_scaling"):
        RuntimeConfig(guard_scaling="label")


def test_the_guard_release_reaches_vfil_below_the_slowest_label_alone(runs) -> None:
    runtime = RuntimeConfig(lead=0.0)
    assert runtime.guard_release_s == 1.0 and runtime.to_dict()["guard_release_s"] == 1.0
    for f, expected in ((0.2, 1.0), (0.39, 1.0), (0.4, 0.0), (0.6, 0.0), (1.4, 0.0)):
        vfil = _leader(runs, "vfil", runtime, f_label_hz=f)  # data labelled 0.4-0.8 Hz
        assert vfil.guard_release_s == expected
        assert vfil._release_rate == (pytest.approx(0.002) if expected else 0.0)
        assert _leader(runs, "cfil", runtime, f_label_hz=f).guard_release_s == 0.0
    unguarded = RuntimeConfig(lead=0.0, offset_guard=0, guard_release_s=1)
    assert _leader(runs, "vfil", unguarded, f_label_hz=0.2).guard_release_s == 0.0
    off = RuntimeConfig(lead=0.0, guard_release_s=0.0)
    assert _leader(runs, "vfil", off, f_label_hz=0.2).guard_release_s == 0.0
    for bad in (-1.0, float("nan"), float("inf"), True):
        with pytest.raises(ValueError, match="guard_release_s"):
            RuntimeConfig(guard_release_s=bad)


def test_at_and_above_the_slowest_label_the_release_changes_no_command(runs) -> None:
    """The same commands, bit for bit, with and without the release at 0.4 and 1.4 Hz; below
    the slowest label (0.2 Hz) a follower that lags the command gets a narrower bound."""
    from vfil.control.joint import JointState

    def commands(runtime: RuntimeConfig, f: float) -> np.ndarray:
        leader = _leader(runs, "vfil", runtime, f_label_hz=f)
        still = JointState(np.zeros(7), np.zeros(7), np.zeros(7))  # a follower that never moves
        leader.start(still)
        return np.array([leader.command(k, still).theta.copy() for k in range(3000)])

    on, off = RuntimeConfig(lead=0.0), RuntimeConfig(lead=0.0, guard_release_s=0.0)
    for f in (0.4, 1.4):
        np.testing.assert_array_equal(commands(on, f), commands(off, f))
    released, held = commands(on, 0.2), commands(off, 0.2)
    assert (np.abs(released[-1]) < np.abs(held[-1])).any()


def test_the_approach_scope_releases_vfil_above_the_slowest_label_until_the_stroke(runs) -> None:
    from vfil.eval.protocol import guard_release

    data = runs[0]  # labels 0.4-0.8 Hz
    approach = RuntimeConfig(lead=0.0, guard_release_scope="approach")
    assert RuntimeConfig().guard_release_scope == "slow"
    assert guard_release(approach, "vfil", 0.2, data) == (1.0, False)  # below: throughout
    assert guard_release(approach, "vfil", 0.6, data) == (1.0, True)
    assert guard_release(approach, "vfil", 1.4, data) == (1.0, True)
    assert guard_release(approach, "cfil", 1.4, data) == (0.0, False)
    assert guard_release(RuntimeConfig(lead=0.0), "vfil", 1.4, data) == (0.0, False)
    no_servo = RuntimeConfig(lead=0.0, guard_release_scope="approach", tempo_gain=0.0)
    assert guard_release(no_servo, "vfil", 1.4, data) == (0.0, False)
    leader = _leader(runs, "vfil", approach, f_label_hz=1.4)
    assert leader.guard_release_s == 1.0 and leader.release_until_stroke
    assert approach.to_dict()["guard_release_scope"] == "approach"
    with pytest.raises(ValueError, match="guard_release_scope"):
        RuntimeConfig(guard_release_scope="always")
