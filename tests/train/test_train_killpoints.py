"""Kill -9 at every write point of a training run: the run directory is loadable at every instant,
and ``--resume`` (or, before the run's first file, a fresh start) ends bit-identical to a run
never killed (issue 11: "a training run directory is loadable at every instant")."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import pytest
import torch
from train_testing import SMALL_GRID, smoke_config, write_dataset

from killpoints import count_write_points, run_killed_at
from vfil.atomic import is_temporary
from vfil.model import load_checkpoint
from vfil.train import read_run_info, train
from vfil.train.run_dir import RUN_FILE, snapshot_dirs

CONFIGS = {
    1: smoke_config(max_epochs=1, patience=1, val_demos=2, snapshot_every=1),
    3: smoke_config(max_epochs=3, patience=3, val_demos=2, snapshot_every=1),
}
"""One epoch: every file's first commit; three: the rewrites in place too (slow layer)."""
CONFIG = CONFIGS[1]  # the model shapes are the same in both


def _tensors(run: Path, name: str) -> tuple[dict[str, torch.Tensor], object]:
    ckpt = load_checkpoint(run / name, expected_config=CONFIG.model)
    return ckpt.model.state_dict(), ckpt.scaler


def _losses(run: Path) -> list[dict[str, str]]:
    rows = list(csv.DictReader((run / "loss.csv").open()))
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


def assert_loadable(run: Path) -> None:
    """Everything a reader finds in RUN loads: run.json, every checkpoint, loss.csv."""
    if not run.exists():
        return
    if (run / RUN_FILE).exists():
        read_run_info(run)
    for name in ("best", "last"):
        if (run / name).exists():
            load_checkpoint(run / name, expected_config=CONFIG.model)
    for snapshot in snapshot_dirs(run):
        load_checkpoint(snapshot, expected_config=CONFIG.model)
    if (run / "loss.csv").exists():
        _losses(run)
    if (run / "loss.png").exists():
        assert (run / "loss.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for path in run.rglob("*"):  # anything else is a temporary of the one atomic writer
        if path.name.startswith("."):
            assert is_temporary(path.name) or path.name.startswith((".tmp-", ".old-")), path


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_dataset(tmp_path_factory.mktemp("killed") / "data", SMALL_GRID)


@pytest.mark.parametrize(
    ("epochs", "stride"),
    [
        (1, 3),  # default layer: every third write point of one epoch, both moments
        pytest.param(1, 1, marks=pytest.mark.slow),
        pytest.param(3, 1, marks=pytest.mark.slow),
    ],
    ids=["1-epoch-every-third", "1-epoch", "3-epochs"],
)
def test_a_training_run_killed_at_any_write_point_is_loadable_and_resumes_bit_identically(
    data: Path, tmp_path: Path, epochs: int, stride: int
) -> None:
    config = CONFIGS[epochs]
    reference, run = tmp_path / "reference", tmp_path / "run"
    train(data, reference, "vfil", config, progress=False)

    def job() -> None:
        torch.set_num_threads(1)
        train(data, run, "vfil", config, progress=False)

    n = count_write_points(job)
    assert n >= 7 * epochs  # run.json; per epoch best, snapshot, last (3), loss.csv, loss.png
    shutil.rmtree(run)
    want_best, want_last = _tensors(reference, "best"), _tensors(reference, "last")
    for k in range(1, n + 1, stride):
        for moment in ("before", "after"):
            shutil.rmtree(run, ignore_errors=True)
            run_killed_at(job, k, moment)
            assert_loadable(run)
            resume = (run / RUN_FILE).exists()
            train(data, run, "vfil", config, resume=resume, progress=False)
            for name, (want, scaler) in (("best", want_best), ("last", want_last)):
                got, got_scaler = _tensors(run, name)
                assert list(got) == list(want), (k, moment, name)
                assert all(torch.equal(got[t], want[t]) for t in want), (k, moment, name)
                assert got_scaler.equals(scaler), (k, moment, name)
            assert _losses(run) == _losses(reference), (k, moment)
            snapshots = [f"epoch_{e:03d}" for e in range(1, epochs + 1)]
            assert [d.name for d in snapshot_dirs(run)] == snapshots, (k, moment)
            assert not [p for p in run.rglob("*") if p.name.startswith(".")], (k, moment)
