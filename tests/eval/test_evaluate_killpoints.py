"""Kill -9 at every write point of ``vfil evaluate``: what is on disk always reads back, no
finished trial is lost, and ``--resume`` ends with the records an uninterrupted run writes
(issue 11: "a crash, a kill or a late error keeps every finished trial")."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from killpoints import count_write_points, run_killed_at
from vfil.eval.protocol import EvaluationPlan, Sources
from vfil.eval.run import run_evaluation
from vfil.eval.trial import TrialConfig
from vfil.tasks.wiping import TrialTrace

PLAN = EvaluationPlan(methods=("playback",), heights_m=(0.10,), labels_hz=(0.6, 1.0), trials=1)
CONFIG = TrialConfig(duration_s=3.0)


def _records(out: Path) -> list[dict[str, object]]:
    """results.json without the wall-clock figure (the only field a rerun may change)."""
    return [
        {k: v for k, v in r.items() if k != "real_time_factor"}
        for r in json.loads((out / "results.json").read_text())
    ]


def assert_readable(out: Path, reference: list[dict[str, object]]) -> int:
    """Everything in OUT reads back; every recorded trial is one of the reference's and has its
    trace. Returns how many trials are recorded."""
    if not out.exists():
        return 0
    if (out / "settings.json").exists():
        json.loads((out / "settings.json").read_text())
    if not (out / "results.json").exists():
        return 0
    records = _records(out)
    for record in records:
        assert record in reference
        name = f"playback_h10_f{record['f_label']:g}_t0.npz"
        TrialTrace.load(out / "traces" / name)
    return len(records)


@pytest.fixture(scope="module")
def demos(one_demo_dataset) -> Path:
    return one_demo_dataset(14.0, 7)


@pytest.mark.slow
def test_an_evaluation_killed_at_any_write_point_keeps_its_trials_and_resumes(demos, tmp_path):
    sources = Sources(dataset=demos)
    reference_dir, out = tmp_path / "reference", tmp_path / "out"
    run_evaluation(reference_dir, PLAN, sources, CONFIG, workers=1, show_progress=False)
    reference = _records(reference_dir)

    def job() -> None:
        run_evaluation(out, PLAN, sources, CONFIG, workers=1, show_progress=False)

    n = count_write_points(job)
    assert n >= 6  # settings, per trial a trace and results.json, the tables and figures
    kept_most = 0
    for k in range(1, n + 1):
        for moment in ("before", "after"):
            shutil.rmtree(out, ignore_errors=True)
            run_killed_at(job, k, moment)
            kept = assert_readable(out, reference)
            kept_most = max(kept_most, kept)
            run_evaluation(out, PLAN, sources, CONFIG, workers=1, show_progress=False, resume=True)
            assert _records(out) == reference, (k, moment)
            assert (out / "table.md").read_text() == (reference_dir / "table.md").read_text()
            assert not [p for p in out.rglob("*") if p.name.startswith(".tmp")], (k, moment)
    assert kept_most == len(reference)  # some kill came after every trial had been recorded


def test_a_fresh_evaluation_killed_over_an_earlier_one_leaves_no_record_without_its_trace(
    demos, tmp_path
):
    """A rerun without --resume into a finished evaluation supersedes it: killed at any write
    point, what is left is the old run whole, or records that all have their traces."""
    sources = Sources(dataset=demos)
    out = tmp_path / "out"
    run_evaluation(out, PLAN, sources, CONFIG, workers=1, show_progress=False)
    reference = _records(out)

    def job() -> None:
        run_evaluation(out, PLAN, sources, CONFIG, workers=1, show_progress=False)

    for k in (1, 2, 3):  # before the first trial ends: settings.json, a trace, results.json
        run_killed_at(job, k, "before")
        assert_readable(out, reference)


def test_a_fresh_evaluation_refuses_to_delete_an_interrupted_ones_trials(demos, tmp_path):
    """Killed after its first trial was recorded, an evaluation's finished trial is not deleted
    by a rerun without --resume (refused in one line); --resume keeps it and runs the rest."""
    sources = Sources(dataset=demos)
    out = tmp_path / "out"

    def job() -> None:
        run_evaluation(out, PLAN, sources, CONFIG, workers=1, show_progress=False)

    run_killed_at(job, 3, "after")  # settings.json, the first trace, then its record
    first = _records(out)
    assert len(first) == 1
    with pytest.raises(ValueError, match="recorded 1 finished trial there; pass --resume"):
        job()
    assert _records(out) == first
    run_evaluation(out, PLAN, sources, CONFIG, workers=1, show_progress=False, resume=True)
    assert len(_records(out)) == 2 and _records(out)[0] == first[0]
