"""Open-loop validation: one-step beats autoregression, JSON and PNG, StepPolicy == batch model."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from train_testing import SMALL_GRID, smoke_config, wiping_episode, write_dataset

from vfil.model import F2FL, ModelConfig, StepPolicy
from vfil.train import (
    TrainingError,
    autoregress_batch,
    autoregress_policy,
    build_sequences,
    fit_scaler,
    one_step_predictions,
    train,
    validate_run,
)
from vfil.train.validate import channel_errors


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A VFIL smoke run trained long enough to predict one step well."""
    root = tmp_path_factory.mktemp("validate")
    data = write_dataset(root / "data", SMALL_GRID)
    config = smoke_config(max_epochs=8, patience=8, val_demos=2)
    train(data, root / "run", "vfil", config, progress=False)
    return root / "run"


def test_one_step_error_is_below_autoregressive_error(run: Path) -> None:
    report = validate_run(run)
    assert report.demos == (3, 4)  # the run's own validation split
    assert report.one_step.scaled_mse < report.autoregressive.scaled_mse
    assert report.one_step.scaled_mse < 0.3
    follower_theta = report.one_step.quantity("follower", "theta")
    assert follower_theta.shape == (7,)
    assert (follower_theta < report.autoregressive.quantity("follower", "theta")).sum() >= 4
    assert report.one_step.num_steps == report.autoregressive.num_steps > 0


def test_report_json_fields_and_png(run: Path, tmp_path: Path) -> None:
    report = validate_run(run, out_dir=tmp_path / "v", engine="batch")
    doc = json.loads((tmp_path / "v" / "validation.json").read_text())
    assert doc == json.loads(json.dumps(report.to_dict()))
    for key in ("run_dir", "checkpoint", "epoch", "method", "demos", "one_step", "autoregressive"):
        assert key in doc
    assert doc["method"] == "vfil" and doc["checkpoint"] == "best"
    for kind in ("one_step", "autoregressive"):
        for arm in ("follower", "leader"):
            for quantity, unit in (("theta", "rad"), ("omega", "rad/s"), ("tau", "N m")):
                entry = doc[kind][arm][quantity]
                assert entry["unit"] == unit
                assert list(entry["per_joint"]) == ["j1", "j2", "j4", "j5", "j6", "j7", "gripper"]
                assert entry["rms"] >= 0
    assert [d["index"] for d in doc["per_demo"]] == [3, 4]
    assert (tmp_path / "v" / "validation.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "one-step" in report.summary() and "autoregressive" in report.summary()


def test_all_demos_of_another_dataset_but_not_its_val_split(run: Path, tmp_path: Path) -> None:
    other = write_dataset(tmp_path / "other", SMALL_GRID[:2], seed=50)
    report = validate_run(run, other, demos="all", out_dir=tmp_path / "v", plot=False)
    assert report.demos == (0, 1) and report.figure is None
    with pytest.raises(TrainingError, match="use demos 'all'"):
        validate_run(run, other, out_dir=tmp_path / "v")
    with pytest.raises(TrainingError, match=r"demonstrations \[7\] are not in dataset"):
        validate_run(run, other, demos=[7], out_dir=tmp_path / "v")


def test_step_policy_autoregression_equals_batch_autoregression() -> None:
    torch.manual_seed(3)
    model = F2FL(ModelConfig(num_layers=2, hidden_size=16)).eval()
    seqs = build_sequences(wiping_episode(0.8, duration_s=1.0), "vfil", 0)[:3]
    scaler = fit_scaler(seqs)
    batch = autoregress_batch(model, scaler, seqs)
    policy = StepPolicy(model, scaler)
    for s, b in zip(seqs, batch, strict=True):
        p = autoregress_policy(policy, s)
        assert p.shape == b.shape == (s.length, 42)
        scale = scaler.output_std
        np.testing.assert_allclose(p / scale, b / scale, atol=1e-4)
        assert not np.allclose(p, one_step_predictions(model, scaler, [s])[0])  # fed back


def test_teacher_forced_predictions_equal_the_step_policy_run() -> None:
    torch.manual_seed(4)
    model = F2FL(ModelConfig.smoke()).eval()
    seq = build_sequences(wiping_episode(0.4, duration_s=1.0), "cfil", 0)[0]
    scaler = fit_scaler([seq])
    policy = StepPolicy(model, scaler)
    np.testing.assert_allclose(
        policy.run(seq.inputs) / scaler.output_std,
        one_step_predictions(model, scaler, [seq])[0] / scaler.output_std,
        atol=1e-5,
    )


@pytest.mark.parametrize(
    ("method", "label", "factor"),
    [("vfil", 0.8, 0.8 / 0.6), ("vfil", 0.4, 0.4 / 0.6), ("cfil", 0.8, 1.0)],
)
def test_velocity_errors_are_in_real_time_units(method: str, label: float, factor: float) -> None:
    seqs = build_sequences(wiping_episode(label, duration_s=1.0), method, 0)[:2]
    scaler = fit_scaler(seqs)
    predictions = [s.targets + 0.1 for s in seqs]  # 0.1 off on every channel, model units
    errors = channel_errors(seqs, predictions, scaler, method, 0.6)
    np.testing.assert_allclose(errors.quantity("follower", "theta"), 0.1)
    np.testing.assert_allclose(errors.quantity("leader", "omega"), 0.1 * factor)
    np.testing.assert_allclose(errors.quantity("follower", "tau"), 0.1)
