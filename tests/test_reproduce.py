"""`vfil reproduce --preset smoke`: the whole pipeline, and the files and schema it writes."""

import json
from pathlib import Path

import pytest

from vfil.cli import main
from vfil.data import open_dataset


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    assert main(["reproduce", "--out", str(out), "--preset", "smoke", "--quiet"]) == 0
    return out


def test_demonstrations_are_a_valid_dataset(smoke_run):
    index = open_dataset(smoke_run / "demos")
    assert len(index) == 3
    assert sorted(e.f_label_hz for e in index) == [0.4, 0.6, 0.8]


def test_both_methods_trained_with_checkpoints_and_logs(smoke_run):
    for method in ("vfil", "cfil"):
        run = smoke_run / "runs" / method
        assert (run / "best" / "checkpoint.json").is_file()
        assert (run / "loss.csv").read_text().startswith("epoch,train_loss,val_loss")
        assert (run / "loss.png").read_bytes()[:4] == b"\x89PNG"
        manifest = json.loads((run / "best" / "checkpoint.json").read_text())
        assert manifest["method"] == method


def test_results_json_schema(smoke_run):
    records = json.loads((smoke_run / "eval" / "results.json").read_text())
    assert {r["method"] for r in records} == {"vfil", "cfil", "playback"}
    assert len(records) == 6  # 3 methods x 1 height x 2 labels x 1 trial
    types = {
        "method": str,
        "height_cm": float,
        "f_label": float,
        "trial": int,
        "seed": int,
        "success": bool,
    }
    for r in records:
        for key, kind in types.items():
            assert isinstance(r[key], kind), (key, r[key])
        assert r["achieved_frequency_hz"] is None or isinstance(r["achieved_frequency_hz"], float)
    traces = sorted(p.name for p in (smoke_run / "eval" / "traces").glob("*.npz"))
    assert len(traces) == 6


def test_tables_plots_and_report(smoke_run):
    table = (smoke_run / "eval" / "table.md").read_text()
    for title in ("(VFIL)", "baseline, CFIL)", "Playback"):
        assert title in table
    # Each method: the paper's table, the on-tempo table and the failure reasons, with Totals.
    assert table.count("\n| Total | ") == 9
    assert table.count(", on tempo** (successes") == 3
    assert table.count("**Failure reasons: ") == 3
    results = json.loads((smoke_run / "eval" / "results.json").read_text())
    assert all((r["reason"] is None) == r["on_tempo"] for r in results)
    assert all(r["success"] or r["reason"] not in (None, "off tempo") for r in results)
    for method in ("vfil", "cfil", "playback"):
        assert (smoke_run / "eval" / f"frequencies_{method}.png").read_bytes()[:4] == b"\x89PNG"
    report = (smoke_run / "report.md").read_text()
    for needle in (
        "## Success rates",
        "## Settings",
        "preset: `smoke`",
        "torch",
        "mujoco",
        "eval/frequencies_vfil.png",
        "## Wall time",
        "success criterion: contact lost when the normal force is below",
        "operator pace `natural`",
        "training recipes (docs/training.md): VFIL teacher forcing, sampled observations",
    ):
        assert needle in report


def test_report_shows_contact_sheets_and_a_whole_trial_video(smoke_run):
    import imageio_ffmpeg

    watch = smoke_run / "eval" / "watch"
    results = json.loads((smoke_run / "eval" / "results.json").read_text())
    report = (smoke_run / "report.md").read_text()
    assert "## What the trials looked like" in report
    for method in ("vfil", "cfil", "playback"):
        rows = [r for r in results if r["method"] == method]
        for kind, won in (("success", True), ("failure", False)):
            sheet = watch / f"{method}_{kind}.png"
            assert sheet.is_file() == any(r["success"] == won for r in rows), sheet
            if sheet.is_file():
                assert sheet.read_bytes()[:4] == b"\x89PNG"
                assert f"eval/watch/{method}_{kind}.png" in report
    (video,) = watch.glob("*.mp4")
    frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(video))
    assert seconds >= 10.0 and frames >= 250  # the whole 14 s smoke trial at 25 fps
    assert f"eval/watch/{video.name}" in report


def test_sweep_command_writes_figure_table_and_ranges(smoke_run, tmp_path, capsys):
    out = tmp_path / "sweep"
    argv = ["sweep", "--vfil", str(smoke_run / "runs" / "vfil"), "--data", str(smoke_run / "demos")]
    argv += ["--start", "0.5", "--stop", "0.7", "--step", "0.2", "--trials", "1"]
    argv += ["--lead", "none", "--workers", "2", "--quiet", "--out", str(out)]
    assert main(argv) == 0
    doc = json.loads((out / "sweep.json").read_text())
    assert [p["f_label_hz"] for p in doc["points"]] == [0.5, 0.7]
    assert "vfil" in doc["within_5_percent"]
    assert (out / "sweep.png").read_bytes()[:4] == b"\x89PNG"
    assert "# Frequency sweep at 15 cm" in (out / "sweep.md").read_text()


def test_sweep_refuses_an_empty_grid(smoke_run, tmp_path, capsys):
    argv = ["sweep", "--vfil", str(smoke_run / "runs" / "vfil"), "--data", str(smoke_run / "demos")]
    argv += ["--start", "1.0", "--stop", "0.5", "--out", str(tmp_path / "s")]
    assert main(argv) == 2
    assert "start <= stop" in capsys.readouterr().err


def test_the_operator_pace_reaches_the_collection_and_is_checked(tmp_path):
    from vfil.reproduce import ReproduceConfig, pipeline_stages

    for pace in ("natural", "beat"):
        stages = pipeline_stages(ReproduceConfig(out=tmp_path, operator_pace=pace))
        assert stages.collection.operator.pace == pace
    with pytest.raises(ValueError, match="operator_pace='brisk'"):
        ReproduceConfig(out=tmp_path, operator_pace="brisk")


def test_reproduce_again_into_its_own_output_is_refused_before_it_touches_anything(
    smoke_run, capsys
):
    manifest = smoke_run / "demos" / "dataset.json"
    before = {p: p.stat().st_mtime_ns for p in smoke_run.rglob("*") if p.is_file()}
    assert main(["reproduce", "--out", str(smoke_run), "--preset", "smoke", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "holds an earlier reproduction" in err
    assert {p: p.stat().st_mtime_ns for p in smoke_run.rglob("*") if p.is_file()} == before
    assert manifest.is_file()


@pytest.mark.parametrize(
    "changes",
    [
        {},
        {"operator_pace": "beat"},
        {"train_seeds": 3, "select": True, "seed": 7, "trials": 2, "preset": "smoke"},
        {"train_seeds": 2, "ensemble": True},
        {"feedback_passes": 4, "feedback_prob": 0.75},
        {"feedback_passes": 0},
        {"label_noise": 1.0},
    ],
)
def test_the_reports_command_line_makes_the_same_run(tmp_path, changes):
    """Parsed back by the CLI, the command the report prints gives every setting that changes
    a result (a beat-paced campaign once printed a command without --operator-pace)."""
    import shlex

    from vfil.cli import build_parser
    from vfil.reproduce import ReproduceConfig, reproduce_command

    config = ReproduceConfig(out=tmp_path / "r", **changes)
    argv = shlex.split(reproduce_command(config.out, config))
    assert argv[:2] == ["vfil", "reproduce"]
    args = build_parser().parse_args(argv[1:])
    for name in (
        "preset",
        "seed",
        "trials",
        "train_seeds",
        "select",
        "ensemble",
        "operator_pace",
        "feedback_passes",
        "feedback_prob",
        "label_noise",
    ):
        assert getattr(args, name) == getattr(config, name), name
    assert Path(args.out) == config.out


def test_the_feedback_options_reach_both_methods_training_and_keep_the_rest_of_each_recipe(
    smoke_run, tmp_path
):
    """`--feedback-passes` / `--feedback-prob` replace those two fields for both methods; each
    method keeps the rest of its recipe (quick CFIL its averaged observations)."""
    from vfil.reproduce import ReproduceConfig, _train_both, pipeline_stages

    quick = pipeline_stages(ReproduceConfig(out=tmp_path, feedback_passes=4, feedback_prob=0.75))
    for method in ("vfil", "cfil"):
        c = quick.training(method, seed=1)
        assert (c.feedback_passes, c.feedback_prob, c.seed) == (4, 0.75, 1)
    assert quick.training("cfil").normalization.average_observations
    assert not quick.training("vfil").normalization.average_observations
    default = pipeline_stages(ReproduceConfig(out=tmp_path))
    assert [default.training(m).feedback_passes for m in ("vfil", "cfil")] == [2, 0]
    # --label-noise likewise replaces each method's label noise (quick: 3.0 VFIL, 1.0 CFIL).
    assert [default.training(m).label_noise_std for m in ("vfil", "cfil")] == [3.0, 1.0]
    previous = pipeline_stages(ReproduceConfig(out=tmp_path, label_noise=1.0))
    for method in ("vfil", "cfil"):
        c = previous.training(method)
        assert (c.label_noise_std, c.feedback_passes) == (
            1.0,
            default.training(method).feedback_passes,
        )

    config = ReproduceConfig(
        out=tmp_path, preset="smoke", workers=1, feedback_passes=1, show_progress=False
    )
    _train_both(smoke_run / "demos", tmp_path, 0, False, config)
    for method in ("vfil", "cfil"):
        run = json.loads((tmp_path / "runs" / method / "run.json").read_text())
        assert run["config"]["feedback_passes"] == 1, method


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"feedback_passes": -1}, "feedback_passes"),
        ({"feedback_prob": 1.5}, "feedback_prob"),
        ({"label_noise": -1.0}, "label_noise_std"),
    ],
)
def test_a_bad_recipe_option_is_refused_before_anything_is_written(tmp_path, changes, message):
    from vfil.reproduce import ReproduceConfig

    out = tmp_path / "r"
    with pytest.raises(ValueError, match=message):
        ReproduceConfig(out=out, **changes)
    ((name, value),) = changes.items()
    flag = "--" + name.replace("_", "-")
    argv = ["reproduce", "--out", str(out), "--preset", "smoke", "--quiet", flag, str(value)]
    assert main(argv) == 2
    assert not out.exists()


def _records(path: Path) -> list[dict]:
    """results.json without the wall-clock field."""
    records = json.loads(path.read_text())
    for record in records:
        record.pop("real_time_factor")
    return records


def test_trials_run_ahead_of_an_evaluation_are_the_records_and_traces_it_makes(smoke_run, tmp_path):
    """reproduce runs CFIL's and playback's trials while VFIL still trains: run so, and then
    joined by `run_evaluation(ahead=...)`, they make the records and traces of one evaluation."""
    from concurrent.futures import ProcessPoolExecutor

    import numpy as np

    from vfil.eval.protocol import Sources
    from vfil.eval.run import run_evaluation, run_trials_while
    from vfil.reproduce import ReproduceConfig, pipeline_stages

    stages = pipeline_stages(ReproduceConfig(out=tmp_path, preset="smoke"))
    plan, trial = stages.evaluation_plan, stages.trial
    runs, demos = smoke_run / "runs", smoke_run / "demos"
    cfil = Sources(cfil_checkpoint=runs / "cfil" / "best", dataset=demos, lag_cache=tmp_path / "l")
    specs = [s for s in plan.specs() if s.method in ("cfil", "playback")]
    out = tmp_path / "eval"
    with ProcessPoolExecutor(max_workers=1) as pool:
        answers = iter([True, True, True, False])  # the check before, then one per trial
        stopped = run_trials_while(lambda: next(answers), pool.submit, out, specs, cfil, trial)
        assert list(stopped) == [specs[0].name, specs[1].name]
        for trace in (out / "traces").glob("*.npz"):
            trace.unlink()
        early = run_trials_while(lambda: True, pool.submit, out, specs, cfil, trial)
    assert sorted(early) == sorted(s.name for s in specs)
    both = Sources(
        vfil_checkpoint=runs / "vfil" / "best",
        cfil_checkpoint=runs / "cfil" / "best",
        dataset=demos,
        lag_cache=tmp_path / "l",
    )
    results, _ = run_evaluation(out, plan, both, trial, workers=1, show_progress=False, ahead=early)
    assert [r.method for r in results] == [s.method for s in plan.specs()]
    assert _records(out / "results.json") == _records(smoke_run / "eval" / "results.json")
    for spec in plan.specs():
        ours = np.load(out / "traces" / f"{spec.name}.npz")
        theirs = np.load(smoke_run / "eval" / "traces" / f"{spec.name}.npz")
        assert ours.files == theirs.files
        for key in ours.files:
            assert np.array_equal(ours[key], theirs[key]), (spec.name, key)


def test_trials_ahead_that_the_plan_cannot_keep_are_refused_before_anything_changes(
    smoke_run, tmp_path
):
    from vfil.eval.protocol import Sources
    from vfil.eval.run import run_evaluation
    from vfil.eval.trial import TrialResult
    from vfil.reproduce import ReproduceConfig, pipeline_stages

    stages = pipeline_stages(ReproduceConfig(out=tmp_path, preset="smoke"))
    record = json.loads((smoke_run / "eval" / "results.json").read_text())[0]
    sources = Sources(
        vfil_checkpoint=smoke_run / "runs" / "vfil" / "best",
        cfil_checkpoint=smoke_run / "runs" / "cfil" / "best",
        dataset=smoke_run / "demos",
    )
    out = tmp_path / "eval"
    for name in ("vfil_h10_f0.6_t0", "vfil_h99_f0.6_t0"):  # no trace there; not in the plan
        with pytest.raises(ValueError, match=name):
            run_evaluation(
                out,
                stages.evaluation_plan,
                sources,
                stages.trial,
                workers=1,
                show_progress=False,
                ahead={name: TrialResult(**record)},
            )
    assert not out.exists()


def test_an_ensemble_of_trained_runs_evaluates_as_one_policy(smoke_run, tmp_path, capsys):
    """`vfil ensemble` then `vfil evaluate --vfil ENS`: an ensemble of one member makes that
    member's records; of two, its own, with the ensemble file's digest in settings.json."""
    run, demos = smoke_run / "runs" / "vfil", smoke_run / "demos"
    cell = ["--methods", "vfil", "--data", str(demos), "--labels", "0.6", "--heights-cm", "10"]
    cell += ["--trials", "1", "--quiet", "--workers", "1", "--lag-cache", str(tmp_path / "lag")]
    assert main(["ensemble", str(run), "--out", str(tmp_path / "one")]) == 0
    assert (
        main(["ensemble", str(run / "best"), str(run / "last"), "--out", str(tmp_path / "two")])
        == 0
    )
    for name, source in (("single", run), ("one", tmp_path / "one"), ("two", tmp_path / "two")):
        out = tmp_path / f"eval_{name}"
        assert main(["evaluate", "--vfil", str(source), *cell, "--out", str(out)]) == 0
    assert _records(tmp_path / "eval_one" / "results.json") == _records(
        tmp_path / "eval_single" / "results.json"
    )
    settings = json.loads((tmp_path / "eval_two" / "settings.json").read_text())
    assert settings["setup"]["sources"]["vfil_checkpoint"] == str(tmp_path / "two")
    assert len(settings["setup"]["sources"]["vfil_checkpoint_sha256"]) == 64
    capsys.readouterr()
    assert (
        main(["ensemble", str(run), str(smoke_run / "runs" / "cfil"), "--out", str(tmp_path / "x")])
        == 2
    )
    assert "method" in capsys.readouterr().err and not (tmp_path / "x").exists()


def test_the_reports_runtime_line_names_the_guard_release_with_any_scaling(tmp_path):
    import json

    from vfil.reproduce import _runtime_line
    from vfil.runtime.interpolation import RuntimeConfig

    settings = tmp_path / "settings.json"
    for scaling in ("fixed", "speed", "slow"):
        for release in (0.0, 1.0):
            runtime = RuntimeConfig(lead=0.0, guard_scaling=scaling, guard_release_s=release)
            settings.write_text(json.dumps({"sources": {"runtime": runtime.to_dict()}}))
            line = _runtime_line(settings)
            named = "VFIL's released below the slowest demonstration where a joint was beyond"
            assert (named in line) == bool(release)
            assert ("most of the last 1 s" in line) == bool(release)
            assert line.count("offset guard 1 x") == 1
            assert "until the stroke starts" not in line
    approach = RuntimeConfig(lead=0.0, guard_release_scope="approach")
    settings.write_text(json.dumps({"sources": {"runtime": approach.to_dict()}}))
    assert "(and above it until the stroke starts) where a joint" in _runtime_line(settings)
