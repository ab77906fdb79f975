"""Autonomous trials: the success criterion on traces, trace files, and a real playback trial."""

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from vfil.eval.protocol import EvaluationPlan, Sources, playback_demonstration
from vfil.eval.run import recompute_from_traces, run_evaluation
from vfil.eval.trial import TrialConfig, TrialTrace, measure
from vfil.teleop.collect import CollectionPlan, collect_to_directory
from vfil.teleop.demonstration import CollectionConfig

RATE = 100


def synthetic_trace(
    *,
    grasp_at_s=5.0,
    palm_on_handle=True,
    eraser_moves=True,
    gap_at_s=None,
    f_hz=1.0,
    duration_s=20.0,
) -> TrialTrace:
    t = np.arange(int(duration_s * RATE)) / RATE
    grasped = t >= grasp_at_s
    y = np.where(grasped, 0.04 * np.sin(2 * np.pi * f_hz * (t - grasp_at_s)), 0.0)
    hand = np.stack([np.full_like(t, 0.28), y, np.full_like(t, 0.16)], axis=1)
    handle = hand.copy() if palm_on_handle else hand + np.array([0.0, 0.0, 0.05])
    if not eraser_moves:
        handle[:, 1] = 0.0
        hand[:, 2] = 0.2  # waving above the eraser
    gripper = np.where(grasped, -0.05, 0.6)
    contact = np.ones(int(duration_s * 500), dtype=bool)
    if gap_at_s is not None:
        contact[int(gap_at_s * 500) : int(gap_at_s * 500) + 20] = False  # 40 ms off the board
    return TrialTrace(t, hand, handle, gripper, contact, 500.0, np.arange(0, duration_s, 0.04))


def test_measure_a_good_trial():
    m = measure(synthetic_trace(), TrialConfig())
    assert m["grasped"] and m["contact_kept"] and m["wiped"]
    assert m["grasp_time_s"] == pytest.approx(5.0)
    assert m["achieved_frequency_hz"] == pytest.approx(1.0, rel=0.01)


def test_losing_contact_after_the_grasp_fails_but_before_it_does_not():
    assert not measure(synthetic_trace(gap_at_s=10.0), TrialConfig())["contact_kept"]
    assert measure(synthetic_trace(gap_at_s=2.0), TrialConfig())["contact_kept"]


def test_no_grasp_and_no_wiping_are_caught():
    assert not measure(synthetic_trace(palm_on_handle=False), TrialConfig())["grasped"]
    waving = measure(synthetic_trace(eraser_moves=False), TrialConfig())
    assert not waving["wiped"]


def test_trace_round_trip_without_pickle(tmp_path):
    trace = synthetic_trace(gap_at_s=7.0)
    path = trace.save(tmp_path / "t.npz")
    back = TrialTrace.load(path)
    np.testing.assert_array_equal(back.contact, trace.contact)
    np.testing.assert_array_equal(back.handle_top_m, trace.handle_top_m)
    assert not list(tmp_path.glob(".*tmp"))


@pytest.fixture(scope="module")
def demos(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("demos")
    config = CollectionConfig()
    short = replace(config, operator=replace(config.operator, trial_s=18.0))
    plan = CollectionPlan(frequencies_hz=(0.6,), heights_m=(0.10,), repeats=1, seed=2)
    collect_to_directory(out, plan, short, workers=1, show_progress=False)
    return out


def test_playback_evaluation_writes_results_tables_plots_and_traces(demos, tmp_path):
    plan = EvaluationPlan(
        methods=("playback",), heights_m=(0.10,), labels_hz=(0.6, 1.0), trials=1, seed=4
    )
    config = TrialConfig(duration_s=16.0)
    results, _ = run_evaluation(
        tmp_path, plan, Sources(dataset=demos), config, workers=2, show_progress=False
    )
    records = json.loads((tmp_path / "results.json").read_text())
    assert len(records) == 2
    for key in (
        "method",
        "height_cm",
        "f_label",
        "trial",
        "seed",
        "success",
        "achieved_frequency_hz",
    ):
        assert all(key in r for r in records)
    at_label = {r["f_label"]: r for r in records}
    assert at_label[0.6]["success"]  # replaying the demonstration at its own speed works
    assert at_label[0.6]["achieved_frequency_hz"] == pytest.approx(0.6, rel=0.03)
    table = (tmp_path / "table.md").read_text()
    assert "| Height (cm) | 0.6 Hz | 1 Hz | Total |" in table
    assert "| Total |" in table
    assert (tmp_path / "frequencies_playback.png").read_bytes()[:4] == b"\x89PNG"
    settings = json.loads((tmp_path / "settings.json").read_text())
    assert settings["plan"]["seed"] == 4
    recomputed = {row["trace"]: row for row in recompute_from_traces(tmp_path, config)}
    for r in results:
        row = recomputed[f"playback_h10_f{r.f_label:g}_t0.npz"]
        assert row["contact_kept"] == r.contact_kept
        assert row["achieved_frequency_hz"] == r.achieved_frequency_hz


def test_playback_needs_a_matching_demonstration(demos):
    with pytest.raises(ValueError, match=r"no 0\.6 Hz demonstration at 15 cm"):
        playback_demonstration(demos, 0.15, 0.6)


def test_plan_refuses_methods_without_a_source():
    with pytest.raises(ValueError, match=r"no source for vfil \(--vfil RUN\)"):
        Sources().check(("vfil",))
    with pytest.raises(ValueError, match="methods"):
        EvaluationPlan(methods=("dmp",))
