"""`vfil train` / `vfil validate` subcommands: help, a real run end to end, clear errors."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest
from train_testing import SMALL_GRID, write_dataset

from vfil.train import ResumeMismatchError, TrainingError, add_train_parser, add_validate_parser


def parser() -> argparse.ArgumentParser:
    """Returns a `vfil`-like parser with only the two training subcommands."""
    p = argparse.ArgumentParser(prog="vfil")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    add_train_parser(sub)
    add_validate_parser(sub)
    return p


def run(argv: list[str]) -> int:
    """Parses argv and calls the handler, as vfil.cli.main does."""
    args = parser().parse_args(argv)
    return args.func(args)


def test_help_texts_name_every_option(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        parser().parse_args(["train", "--help"])
    text = capsys.readouterr().out
    for option in ("--data", "--method", "--preset", "--out", "--resume", "--seed", "--epochs"):
        assert option in text
    assert "--val-demos" in text and "quick" in text
    with pytest.raises(SystemExit):
        parser().parse_args(["validate", "--help"])
    text = capsys.readouterr().out
    for option in ("RUN", "--data", "--out", "--json", "--demos"):
        assert option in text


def test_train_then_validate_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = write_dataset(tmp_path / "data", SMALL_GRID, duration_s=1.0)
    out = tmp_path / "run"
    argv = ["train", "--data", str(data), "--method", "cfil", "--preset", "smoke"]
    argv += ["--out", str(out), "--epochs", "2", "--val-demos", "2", "--seed", "3", "--quiet"]
    assert run(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["method"] == "cfil" and summary["epochs"] == 2
    assert summary["stop_reason"] == "max_epochs" and len(summary["val_demos"]) == 2
    assert (out / "best" / "checkpoint.json").is_file()

    assert run([*argv, "--resume"]) == 0  # finished: nothing to do, still fine
    captured = capsys.readouterr()
    assert "already complete" in captured.err
    with pytest.raises(ResumeMismatchError, match=r"config\.seed: run has 3, now 0"):
        run([a for a in argv if a not in ("--seed", "3")] + ["--resume"])

    assert run(["validate", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["method"] == "cfil" and doc["demos"] == summary["val_demos"]
    assert (out / "validation" / "validation.png").is_file()
    assert run(["validate", str(out), "--demos", "0,1", "--out", str(tmp_path / "v")]) == 0
    text = capsys.readouterr().out
    assert "one-step" in text and "[0, 1]" in text


def test_bad_method_is_an_argparse_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        parser().parse_args(["train", "--data", "d", "--out", "r", "--method", "dtw"])
    assert exc.value.code == 2
    assert "'dtw' is not a method; use vfil" in capsys.readouterr().err


def test_missing_dataset_and_bad_demos_raise_value_errors(tmp_path: Path) -> None:
    with pytest.raises(TrainingError, match="does not exist"):
        run(["train", "--data", str(tmp_path / "x"), "--method", "vfil", "--out", str(tmp_path)])
    with pytest.raises(TrainingError, match="is not a training run"):
        run(["validate", str(tmp_path)])
    with pytest.raises(ValueError, match="--demos 'a,b'"):
        run(["validate", str(tmp_path), "--demos", "a,b"])


def test_each_method_gets_its_own_recipe_of_the_preset():
    from vfil.train.config import METHOD_RECIPES, TrainConfig

    vfil = TrainConfig.from_preset("quick", "vfil")
    cfil = TrainConfig.from_preset("quick", "cfil")
    assert vfil.feedback_passes == METHOD_RECIPES[("quick", "vfil")]["feedback_passes"] > 0
    assert vfil.normalization == TrainConfig.from_preset("quick").normalization
    # VFIL's label noise is its own (a probe far beyond the labels chose 3.0); CFIL keeps the
    # preset's, as its label is its only cue of speed.
    assert vfil.label_noise_std == 3.0 > TrainConfig.from_preset("quick").label_noise_std
    assert cfil.label_noise_std == TrainConfig.from_preset("quick").label_noise_std
    assert cfil.feedback_passes == 0
    assert (
        cfil.normalization.average_observations
        is METHOD_RECIPES[("quick", "cfil")]["average_observations"]
    )
    assert TrainConfig.from_preset("smoke", "cfil") == TrainConfig.from_preset("smoke")
