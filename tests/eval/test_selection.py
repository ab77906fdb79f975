"""Closed-loop model selection: training labels only, disjoint seeds, the ranking, the files."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).parents[1] / "train"))  # the training tests' helpers
from train_testing import SMALL_GRID, smoke_config, write_dataset

import vfil.eval.selection as selection
from vfil.cli import main, resolve_checkpoint
from vfil.eval.protocol import EvaluationPlan
from vfil.eval.selection import SelectionConfig, probe_plan, score, select_checkpoint
from vfil.eval.trial import TrialResult
from vfil.model import load_checkpoint
from vfil.train import train

TINY = SelectionConfig(labels_hz=(0.6,), heights_m=(0.10,), trials=1, duration_s=3.0)


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A 3-epoch CFIL smoke run on synthetic data with a snapshot of every epoch."""
    root = tmp_path_factory.mktemp("select")
    data = write_dataset(root / "data", SMALL_GRID, duration_s=1.0)
    run = root / "run"
    config = smoke_config(max_epochs=3, patience=3, val_demos=2, snapshot_every=1)
    torch.set_num_threads(1)
    train(data, run, "cfil", config, progress=False)
    return data, run


def fake(
    label: float, success: bool, on_tempo: bool, achieved: float | None, height_cm: float = 10.0
) -> TrialResult:
    """A trial result with only what the score reads set."""
    return TrialResult(
        method="cfil",
        height_cm=height_cm,
        f_label=label,
        trial=0,
        seed=1,
        success=success,
        achieved_frequency_hz=achieved,
        contact_kept=success,
        grasped=success,
        wiped=success,
        grasp_time_s=None,
        first_loss_time_s=None,
        stroke_amplitude_m=None,
        model_steps=0,
        failure=None,
        real_time_factor=1.0,
        on_tempo=on_tempo,
    )


def test_default_probe_uses_training_labels_and_seeds_disjoint_from_the_evaluation(
    trained: tuple[Path, Path],
) -> None:
    _, run = trained
    plan = probe_plan(run, "cfil", SelectionConfig())
    assert plan.labels_hz == (0.4, 0.6, 0.8) and plan.heights_m == (0.15, 0.10)
    assert plan.trials == 2 and plan.seed == 1_000_003 and len(plan.specs()) == 12
    probe = {s.seed for s in plan.specs()}
    assert len(probe) == 12
    assert not probe & {s.seed for s in EvaluationPlan(seed=0).specs()}
    assert not {s.f_label_hz for s in plan.specs()} & {0.2, 1.0, 1.4}


def test_probe_refuses_unseen_labels_and_the_evaluation_seeds(trained: tuple[Path, Path]) -> None:
    _, run = trained
    with pytest.raises(ValueError, match=r"\[1\.4\] Hz are not training labels"):
        probe_plan(run, "cfil", SelectionConfig(labels_hz=(0.6, 1.4)))
    with pytest.raises(ValueError, match=r"that the evaluation .seed 0. uses"):
        probe_plan(run, "cfil", SelectionConfig(probe_seed=0))
    with pytest.raises(ValueError, match="trials must be an integer ≥ 1, got 0"):
        SelectionConfig(trials=0)


def test_score_is_on_tempo_then_successes_then_tempo_error() -> None:
    on = fake(0.6, True, True, 0.62)
    off = fake(0.6, True, False, 0.45)
    fail = fake(0.6, False, False, None)
    assert score([on, fail]) > score([off, off])  # on tempo beats more successes
    assert score([off, off]) > score([off, fail])
    assert score([fake(0.6, True, False, 0.7)]) > score([fake(0.6, True, False, 0.75)])
    assert score([fail])[2] == float("-inf")


def test_the_winner_is_chosen_by_closed_loop_not_by_validation_loss(
    trained: tuple[Path, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    data, run = trained
    losses = {d.name: load_checkpoint(d).extra["val_loss"] for d in (run / "snapshots").iterdir()}
    worst = max(losses, key=losses.get)  # the epoch open-loop MSE would never pick

    def probe(plan, sources, config, workers=None, progress=None):
        path = sources.cfil_checkpoint
        good = path.name == worst
        out = [fake(s.f_label_hz, good, good, s.f_label_hz, 100 * s.height_m) for s in plan.specs()]
        for i, r in enumerate(out, start=1):
            progress(i, len(out), r)
        return out

    monkeypatch.setattr(selection, "evaluate", probe)
    result = select_checkpoint(run, data, SelectionConfig(trials=1), show_progress=False)
    assert result.winner.name == f"snapshots/{worst}"
    doc = json.loads((run / "selection.json").read_text())
    assert doc["selected"]["selected_from"] == f"snapshots/{worst}"
    assert doc["probe"]["labels_hz"] == [0.4, 0.6, 0.8] and doc["probe"]["probe_seed"] == 1_000_003
    assert len(doc["probe"]["trial_seeds"]) == 6
    assert {c["name"] for c in doc["candidates"]} == {f"snapshots/{n}" for n in losses}
    assert [c["rank"] for c in doc["candidates"]] == [1, 2, 3]
    assert all(c["val_loss"] == losses[c["name"].split("/")[1]] for c in doc["candidates"])
    assert any(c["also"] == ["best"] for c in doc["candidates"])  # best is one of the epochs
    top = doc["candidates"][0]
    assert top["score"]["on_tempo"] == 6 and top["cells"][0]["trials"] == 1
    selected = load_checkpoint(run / "selected")
    assert selected.extra["kind"] == "selected"
    assert selected.extra["selection"]["selected_from"] == f"snapshots/{worst}"
    assert selected.extra["epoch"] == int(worst[-3:])
    sw, ww = selected.model.state_dict(), load_checkpoint(run / "snapshots" / worst).model
    assert all(torch.equal(sw[k], v) for k, v in ww.state_dict().items())
    assert resolve_checkpoint(str(run / "selected")) == run / "selected"
    assert not [p for p in run.iterdir() if p.name.startswith(".")]


def test_ties_go_to_the_lower_validation_loss_in_a_real_closed_loop_probe(
    trained: tuple[Path, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    data, run = trained
    argv = ["select", str(run), "--data", str(data), "--labels", "0.6", "--heights-cm", "10"]
    argv += ["--trials", "1", "--duration", "3", "--workers", "1", "--lead", "none", "--quiet"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "| rank | candidate |" in out and "selected snapshots/epoch_" in out
    doc = json.loads((run / "selection.json").read_text())
    assert len(doc["candidates"]) == 3 and doc["probe"]["duration_s"] == 3.0
    scores = [tuple(c["score"].values()) for c in doc["candidates"]]
    if len(set(scores)) == 1:  # a 3 s smoke model does not wipe: all tie
        vals = [c["val_loss"] for c in doc["candidates"]]
        assert vals == sorted(vals)
    assert all(c["results"][0]["seed"] == doc["probe"]["trial_seeds"][0] for c in doc["candidates"])


def test_clear_errors_for_a_missing_run_no_snapshots_or_another_dataset(
    trained: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data, run = trained
    assert main(["select", str(tmp_path / "nowhere"), "--data", str(data), "--quiet"]) == 2
    assert "not a training run" in capsys.readouterr().err
    bare = tmp_path / "bare"
    train(data, bare, "vfil", smoke_config(max_epochs=1, snapshot_every=0), progress=False)
    with pytest.raises(ValueError, match=r"has no snapshots.*--snapshot-every"):
        select_checkpoint(bare, data, TINY, show_progress=False)
    other = write_dataset(tmp_path / "other", SMALL_GRID, duration_s=1.0, seed=50)
    with pytest.raises(ValueError, match="is not the dataset"):
        select_checkpoint(run, other, TINY, show_progress=False)
