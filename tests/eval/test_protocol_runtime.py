"""The evaluation's runtime wiring: the offset guard for both methods, the tempo servo for VFIL."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).parents[1] / "train"))  # the training tests' helpers
from train_testing import SMALL_GRID, smoke_config, write_dataset

from vfil.eval.protocol import Sources, demonstrated_offset_rad, make_leader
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


def _leader(runs, method: str, runtime: RuntimeConfig, dataset: bool = True):
    data, checkpoints = runs
    sources = Sources(
        vfil_checkpoint=checkpoints["vfil"],
        cfil_checkpoint=checkpoints["cfil"],
        dataset=data if dataset else None,
        runtime=runtime,
    )
    return make_leader(TrialSpec(method, 0.10, 1.4, 0, 7), sources, 0.002)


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
