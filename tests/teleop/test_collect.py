"""Collecting a set: the plan, parallel collection into a dataset, inspect and plot-demos."""

import json
from dataclasses import replace

import numpy as np
import pytest

from vfil.cli import main
from vfil.data import open_dataset
from vfil.teleop.collect import CollectionPlan, collect_to_directory, parse_list
from vfil.teleop.demonstration import CollectionConfig


def test_default_plan_is_the_papers_18():
    specs = CollectionPlan().specs()
    assert len(specs) == 18
    combos = {(s.f_label_hz, s.board_height_m) for s in specs}
    assert combos == {(f, h) for f in (0.4, 0.6, 0.8) for h in (0.10, 0.15)}
    assert len({s.seed for s in specs}) == 18
    assert CollectionPlan().specs() == specs  # reproducible from the base seed
    assert CollectionPlan(seed=1).specs() != specs


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"frequencies_hz": (0.4, -0.6)}, "frequency -0.6 Hz"),
        ({"frequencies_hz": (1e9,)}, r"frequency 1e\+09 Hz: outside the allowed range 0.1–2 Hz"),
        ({"frequencies_hz": (1e-9,)}, "frequency 1e-09 Hz: outside the allowed range"),
        ({"frequencies_hz": (float("nan"),)}, "frequency nan Hz"),
        ({"frequencies_hz": ()}, "at least one"),
        ({"heights_m": (0.5,)}, "board height 50 cm: outside the allowed range 5–20 cm"),
        ({"heights_m": (0.00001,)}, "board height 0.001 cm"),
        ({"repeats": 0}, "repeats"),
        ({"repeats": 10**6}, "repeats=1000000: must lie in 1–100"),
        ({"seed": -1}, "seed"),
    ],
)
def test_plan_refuses_bad_values(kwargs, message):
    with pytest.raises(ValueError, match=message):
        CollectionPlan(**kwargs)


def test_parse_list():
    assert parse_list("10, 15", "heights-cm", 0.01) == pytest.approx((0.10, 0.15))
    with pytest.raises(ValueError, match="comma-separated"):
        parse_list("ten", "heights-cm")


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory):
    """Two short demonstrations collected by two worker processes."""
    out = tmp_path_factory.mktemp("demos")
    config = CollectionConfig()
    short = replace(config, operator=replace(config.operator, trial_s=16.0))
    plan = CollectionPlan(frequencies_hz=(0.8,), heights_m=(0.10, 0.15), repeats=1, seed=3)
    episodes, _ = collect_to_directory(out, plan, short, workers=2, show_progress=False)
    return out, episodes


def test_parallel_collection_writes_a_valid_dataset(small_dataset):
    out, episodes = small_dataset
    index = open_dataset(out)
    assert len(index) == 2
    assert index.extra["seed"] == 3
    loaded = index.load_all()
    assert loaded == episodes
    assert [e.meta.board_height_m for e in loaded] == [0.10, 0.15]
    assert loaded[0].ground_truth.operator_target is not None  # the operator's trace travels


def test_a_collection_resumes_with_the_demonstrations_it_kept(small_dataset, tmp_path):
    """As after a kill between two demonstrations: OUT/.partial holds the first (as the
    collection keeps each as it finishes); --resume collects only the second and writes the
    same dataset as the uninterrupted run."""
    from vfil.data import save_dataset
    from vfil.teleop.collect import PARTIAL_DIR, _plan_record

    _, episodes = small_dataset
    config = CollectionConfig()
    short = replace(config, operator=replace(config.operator, trial_s=16.0))
    plan = CollectionPlan(frequencies_hz=(0.8,), heights_m=(0.10, 0.15), repeats=1, seed=3)
    out = tmp_path / "ds"
    save_dataset(out / PARTIAL_DIR, [episodes[0]], {"plan": _plan_record(plan, short)})
    resumed, _ = collect_to_directory(out, plan, short, workers=1, show_progress=False, resume=True)
    assert resumed == episodes  # bit-identical, in plan order
    assert open_dataset(out).load_all() == episodes
    assert not (out / PARTIAL_DIR).exists()
    other = CollectionPlan(frequencies_hz=(0.6,), heights_m=(0.10,), repeats=1, seed=3)
    save_dataset(out / PARTIAL_DIR, [episodes[0]], {"plan": _plan_record(plan, short)})
    before = open_dataset(out).load_all()
    with pytest.raises(ValueError, match=r"kept 1 finished demonstration in .*; pass --resume"):
        collect_to_directory(out, plan, short, workers=1, show_progress=False)  # not --resume
    assert open_dataset(out / PARTIAL_DIR).load_all() == [episodes[0]]  # nothing deleted
    assert open_dataset(out).load_all() == before
    with pytest.raises(ValueError, match=r"another plan; remove .*partial to start over"):
        collect_to_directory(out, other, short, workers=1, show_progress=False, resume=True)
    beat = replace(short, operator=replace(short.operator, pace="beat"))  # another operator
    with pytest.raises(ValueError, match=r"another plan; remove .*partial to start over"):
        collect_to_directory(out, plan, beat, workers=1, show_progress=False, resume=True)


def test_inspect_json_reports_success_and_frequency(small_dataset, capsys):
    out, _ = small_dataset
    assert main(["inspect", str(out), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["board_height_cm"] for r in rows] == [10.0, 15.0]
    for r in rows:
        assert r["success"] is True
        assert r["samples"] == 8000
        assert abs(r["measured_frequency_hz"] - 0.8) / 0.8 < 0.05
        assert 2.0 < r["wipe_start_s"] < 8.0  # settle, approach, press and grasp come first
        assert r["wipe_start_normalized_s"] == pytest.approx(r["wipe_start_s"] * 0.8 / 0.6)


def test_inspect_table_and_plot_demos(small_dataset, tmp_path, capsys):
    out, _ = small_dataset
    assert main(["inspect", str(out)]) == 0
    assert "2/2 succeed" in capsys.readouterr().out
    assert main(["plot-demos", str(out), "--episode", "1", "--out", str(tmp_path)]) == 0
    for name in ("demo_001.png", "demo_frequencies.png"):
        assert (tmp_path / name).read_bytes()[:4] == b"\x89PNG"
    assert main(["plot-demos", str(out), "--episode", "5"]) == 2


def test_inspect_names_a_broken_file(small_dataset, tmp_path, capsys):
    import shutil

    broken = tmp_path / "broken"
    shutil.copytree(small_dataset[0], broken)
    victim = sorted(broken.glob("episodes-*/episode_001.h5"))[0]
    data = bytearray(victim.read_bytes())
    data[len(data) // 2] ^= 0xFF
    victim.write_bytes(bytes(data))
    assert main(["inspect", str(broken)]) == 2
    err = capsys.readouterr().err
    assert "episode_001.h5" in err


@pytest.mark.slow
def test_default_collection_all_succeed_at_their_labels(tmp_path, capsys):
    """The issue's acceptance run: `vfil collect` with defaults, then `vfil inspect --json`."""
    assert main(["collect", "--out", str(tmp_path), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["inspect", str(tmp_path), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) == 18
    assert all(r["success"] for r in rows)
    errors = np.array([abs(r["frequency_error_percent"]) for r in rows])
    assert (errors < 5.0).all(), errors
