"""`vfil reproduce --train-seeds 2 --select --ensemble`, smoke scale: layout, pooled statistics,
selection, and the ensembles of the seeds."""

import json

import pytest

from vfil.cli import main
from vfil.eval.statistics import wilson_interval


@pytest.fixture(scope="module")
def seeds_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce-seeds")
    argv = ["reproduce", "--out", str(out), "--preset", "smoke", "--seed", "5"]
    assert main([*argv, "--train-seeds", "2", "--select", "--ensemble", "--quiet"]) == 0
    return out


def test_each_seed_is_trained_selected_and_evaluated_on_the_same_trials(seeds_run):
    for method in ("vfil", "cfil"):
        for seed in (5, 6):
            run = seeds_run / "runs" / method / f"seed_{seed}"
            assert json.loads((run / "run.json").read_text())["config"]["seed"] == seed
            assert (run / "selected" / "checkpoint.json").is_file()
            probe = json.loads((run / "selection.json").read_text())["probe"]
            assert probe["labels_hz"] == [0.6] and probe["evaluation_seed_avoided"] == 5
    a = json.loads((seeds_run / "eval" / "seed_5" / "results.json").read_text())
    b = json.loads((seeds_run / "eval" / "seed_6" / "results.json").read_text())
    assert {r["method"] for r in a} == {"vfil", "cfil", "playback"}
    assert {r["method"] for r in b} == {"vfil", "cfil"}  # playback once
    learned = [
        (r["method"], r["f_label"], r["trial"], r["seed"]) for r in a if r["method"] != "playback"
    ]
    assert learned == [(r["method"], r["f_label"], r["trial"], r["seed"]) for r in b]
    settings = json.loads((seeds_run / "eval" / "seed_6" / "settings.json").read_text())
    assert "selected" in settings["sources"]["vfil_checkpoint"]


def test_pooled_table_and_statistics_agree_with_the_per_seed_results(seeds_run):
    stats = json.loads((seeds_run / "eval" / "statistics.json").read_text())
    assert stats["train_seeds"] == [5, 6] and stats["bootstrap"]["seed"] == 0
    records = {
        s: json.loads((seeds_run / "eval" / f"seed_{s}" / "results.json").read_text())
        for s in (5, 6)
    }
    for method in ("vfil", "cfil"):
        rows = [r for s in (5, 6) for r in records[s] if r["method"] == method]
        total = stats["methods"][method]["total"]["success"]
        k = sum(r["success"] for r in rows)
        assert (total["k"], total["n"]) == (k, len(rows)) == (k, 4)
        assert total["wilson_95"] == pytest.approx(list(wilson_interval(k, 4)))
        lo, hi = total["bootstrap_95"]
        assert 0 <= lo <= k / 4 <= hi <= 1
        assert set(stats["methods"][method]["per_seed"]) == {"5", "6"}
    table = (seeds_run / "eval" / "table.md").read_text()
    assert "pooled over 2 training seeds (5, 6)" in table
    assert "| method | seed 5 | seed 6 |" in table
    assert table.count(", W ") > 0 and table.count(", B ") > 0
    assert table.count("\n| Total | ") == 3 * 3  # per method: success, on tempo, reasons


def test_report_names_the_seeds_the_selection_and_its_wall_time(seeds_run):
    report = (seeds_run / "report.md").read_text()
    for needle in (
        "--train-seeds 2 --select --ensemble",
        "2 training seeds per method (5–6)",
        "## Closed-loop model selection",
        "| select vfil seed 5 |",
        "| select cfil seed 6 |",
        "| evaluate seed 6 |",
        "| train cfil seed 6 |",
        "eval/frequencies_vfil.png",
        "runtime (Algorithm 2's delivery): interpolation `ramp`",
    ):
        assert needle in report
    assert (seeds_run / "eval" / "frequencies_cfil.png").read_bytes()[:4] == b"\x89PNG"


def test_zero_training_seeds_is_refused_in_one_line(tmp_path, capsys):
    assert main(["reproduce", "--out", str(tmp_path / "x"), "--train-seeds", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "train_seeds=0: must be >= 1" in err
    assert not (tmp_path / "x").exists()


def test_each_methods_ensemble_is_its_evaluated_checkpoints_on_the_same_trials(seeds_run):
    """--ensemble: runs/<method>/ensemble names the checkpoints each seed was evaluated with
    (here RUN/selected), and eval/ensemble runs both on the per-seed evaluations' trial seeds."""
    from vfil.model.ensemble import load_policy

    per_seed = json.loads((seeds_run / "eval" / "seed_5" / "results.json").read_text())
    records = json.loads((seeds_run / "eval" / "ensemble" / "results.json").read_text())
    settings = json.loads((seeds_run / "eval" / "ensemble" / "settings.json").read_text())
    for method in ("vfil", "cfil"):
        ensemble = seeds_run / "runs" / method / "ensemble"
        manifest = json.loads((ensemble / "ensemble.json").read_text())
        members = [(ensemble / m["path"]).resolve() for m in manifest["members"]]
        assert members == [
            (seeds_run / "runs" / method / f"seed_{s}" / "selected").resolve() for s in (5, 6)
        ]
        assert len(load_policy(ensemble)[0].members) == 2
        assert settings["sources"][f"{method}_checkpoint"] == str(ensemble)
        keys = [(r["f_label"], r["trial"], r["seed"]) for r in records if r["method"] == method]
        assert keys == [
            (r["f_label"], r["trial"], r["seed"]) for r in per_seed if r["method"] == method
        ]
    assert {r["method"] for r in records} == {"vfil", "cfil"}  # no playback: it has no model
    report = (seeds_run / "report.md").read_text()
    assert "## The ensembles of the 2 training seeds" in report
    assert "| evaluate the ensembles of 2 seeds |" in report
    assert (seeds_run / "eval" / "ensemble" / "table.md").read_text() in report


def test_an_ensemble_of_one_seed_is_refused_before_anything_is_written(tmp_path, capsys):
    assert main(["reproduce", "--out", str(tmp_path / "x"), "--ensemble"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "an ensemble needs at least 2 training seeds" in err
    assert not (tmp_path / "x").exists()
