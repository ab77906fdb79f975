"""Kill -9 at every write point of ``vfil collect``: the kept demonstrations and the dataset
always read back, and ``--resume`` ends with the dataset an uninterrupted collection writes, bit
for bit (issue 11: "collect the same, per demonstration")."""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

import pytest

from killpoints import count_write_points, run_killed_at
from vfil.data import open_dataset
from vfil.teleop.collect import PARTIAL_DIR, CollectionPlan, collect_to_directory
from vfil.teleop.demonstration import CollectionConfig

PLAN = CollectionPlan(frequencies_hz=(0.6,), heights_m=(0.10, 0.15), repeats=1, seed=3)
CONFIG = replace(CollectionConfig(), operator=replace(CollectionConfig().operator, trial_s=10.0))


def _collect(out: Path, resume: bool = False) -> None:
    collect_to_directory(out, PLAN, CONFIG, workers=1, show_progress=False, resume=resume)


def assert_readable(out: Path) -> None:
    """The dataset (if committed) and the kept demonstrations (if any) load whole."""
    for root in (out, out / PARTIAL_DIR):
        if (root / "dataset.json").exists():
            open_dataset(root).load_all()


@pytest.mark.slow
def test_a_collection_killed_at_any_write_point_resumes_to_the_uninterrupted_dataset(tmp_path):
    reference_dir, out = tmp_path / "reference", tmp_path / "out"
    _collect(reference_dir)
    reference = open_dataset(reference_dir).load_all()
    n = count_write_points(lambda: _collect(out))
    assert n >= 5  # .partial's manifest, per demonstration its file and manifest, the dataset
    for k in range(1, n + 1):
        for moment in ("before", "after"):
            shutil.rmtree(out, ignore_errors=True)
            run_killed_at(lambda: _collect(out), k, moment)
            assert_readable(out)
            _collect(out, resume=True)
            assert open_dataset(out).load_all() == reference, (k, moment)
            assert not (out / PARTIAL_DIR).exists(), (k, moment)
            assert not [p for p in out.rglob("*") if ".tmp-" in p.name], (k, moment)
