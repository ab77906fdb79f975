"""Snapshots for closed-loop selection and the training device: kept, resumed, refused."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from train_testing import SMALL_GRID, smoke_config, write_dataset

from vfil.model import load_checkpoint
from vfil.train import TrainConfig, TrainingError, read_run_info, train
from vfil.train.config import resolve_device
from vfil.train.run_dir import _save_snapshot, snapshot_dirs

CONFIG = smoke_config(max_epochs=5, patience=5, val_demos=2, snapshot_every=2)


def same_weights(a: Path, b: Path) -> bool:
    """Returns True if two checkpoints hold bit-identical model tensors."""
    sa, sb = load_checkpoint(a).model.state_dict(), load_checkpoint(b).model.state_dict()
    return list(sa) == list(sb) and all(torch.equal(sa[k], sb[k]) for k in sa)


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Six short learnable synthetic demonstrations."""
    return write_dataset(tmp_path_factory.mktemp("snap") / "data", SMALL_GRID, duration_s=1.0)


@pytest.fixture(scope="module")
def reference(data: Path) -> Path:
    """One uninterrupted 5-epoch run with snapshots every 2 epochs."""
    run = data.parent / "reference"
    train(data, run, "vfil", CONFIG, progress=False)
    return run


def test_every_nth_epoch_and_the_last_are_snapshots(reference: Path) -> None:
    names = [d.name for d in snapshot_dirs(reference)]
    assert names == ["epoch_002", "epoch_004", "epoch_005"]
    for d in snapshot_dirs(reference):
        ckpt = load_checkpoint(d, expected_config=CONFIG.model)
        assert ckpt.extra["kind"] == "snapshot" and ckpt.method == "vfil"
        assert ckpt.extra["epoch"] == int(d.name[-3:])
        assert ckpt.extra["val_loss"] > 0 and ckpt.extra["train_device"] == "cpu"
    assert same_weights(reference / "snapshots" / "epoch_005", reference / "last")
    best = load_checkpoint(reference / "best").extra["epoch"]
    if best in (2, 4, 5):
        assert same_weights(reference / "snapshots" / f"epoch_{best:03d}", reference / "best")
    assert not [p for p in reference.rglob("*") if p.name.startswith(".")]


def test_snapshots_off_writes_none(data: Path, tmp_path: Path) -> None:
    off = dataclasses.replace(CONFIG, snapshot_every=0, max_epochs=2)
    train(data, tmp_path / "off", "cfil", off, progress=False)
    assert not (tmp_path / "off" / "snapshots").exists()
    assert snapshot_dirs(tmp_path / "off") == []


def test_resume_keeps_the_snapshots_of_an_uninterrupted_run(
    data: Path, reference: Path, tmp_path: Path
) -> None:
    run = tmp_path / "resumed"
    train(data, run, "vfil", CONFIG, progress=False, session_epochs=3)
    assert [d.name for d in snapshot_dirs(run)] == ["epoch_002"]  # 3 is not the last epoch
    # device and snapshot_every may change on resume, like threads
    later = dataclasses.replace(CONFIG, device="cpu", snapshot_every=1)
    result = train(data, run, "vfil", later, resume=True, progress=False)
    assert result.epochs_completed == 5
    assert [d.name for d in snapshot_dirs(run)] == ["epoch_002", "epoch_004", "epoch_005"]
    for name in ("epoch_002", "epoch_005"):
        assert same_weights(run / "snapshots" / name, reference / "snapshots" / name)
    assert read_run_info(run).config.snapshot_every == 2  # run.json keeps the first session's


def test_a_snapshot_saved_again_replaces_the_old_one_whole(reference: Path, tmp_path: Path) -> None:
    ckpt = load_checkpoint(reference / "last")
    for value in (1, 2):
        trained = {"method": ckpt.method, "normalization": ckpt.normalization}
        _save_snapshot(tmp_path, 7, ckpt.model, ckpt.scaler, {"epoch": 7, "v": value}, trained)
    assert [p.name for p in (tmp_path / "snapshots").iterdir()] == ["epoch_007"]
    assert load_checkpoint(tmp_path / "snapshots" / "epoch_007").extra["v"] == 2


def test_presets_snapshot_and_validate() -> None:
    assert TrainConfig.quick().snapshot_every == 5
    assert TrainConfig.smoke().snapshot_every == 2
    assert TrainConfig.quick().device == "cpu"
    with pytest.raises(ValueError, match=r"TrainConfig\.snapshot_every must be an integer ≥ 0"):
        dataclasses.replace(CONFIG, snapshot_every=-1)
    with pytest.raises(ValueError, match=r"TrainConfig\.device must be one of cpu, cuda, auto"):
        dataclasses.replace(CONFIG, device="tpu")
    old = TrainConfig.quick().to_dict()
    del old["device"], old["snapshot_every"]  # a run.json written before these fields existed
    assert TrainConfig.from_dict(old).snapshot_every == 0


def test_cuda_is_refused_clearly_when_absent(
    data: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(TrainingError, match=r"no CUDA GPU is available.*--device cpu"):
        resolve_device("cuda")
    with pytest.raises(TrainingError, match="no CUDA GPU"):
        train(data, tmp_path / "gpu", "vfil", dataclasses.replace(CONFIG, device="cuda"))
    assert not (tmp_path / "gpu").exists()
    assert resolve_device("auto") == torch.device("cpu")
    assert resolve_device("cpu") == torch.device("cpu")


def test_auto_without_a_gpu_trains_exactly_as_cpu(
    data: Path, reference: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    train(data, tmp_path / "auto", "vfil", dataclasses.replace(CONFIG, device="auto"))
    assert same_weights(tmp_path / "auto" / "last", reference / "last")
    assert same_weights(tmp_path / "auto" / "best", reference / "best")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")
def test_cuda_training_saves_cpu_checkpoints_that_resume(data: Path, tmp_path: Path) -> None:
    gpu = dataclasses.replace(CONFIG, device="cuda")
    run = tmp_path / "cuda"
    train(data, run, "vfil", gpu, progress=False, session_epochs=2)
    assert load_checkpoint(run / "last").extra["train_device"] == "cuda"
    for d in (run / "best", run / "last", *snapshot_dirs(run)):
        assert all(t.device.type == "cpu" for t in load_checkpoint(d).model.state_dict().values())
    assert train(data, run, "vfil", CONFIG, resume=True, progress=False).epochs_completed == 5


def test_cli_refuses_cuda_in_one_line(data: Path, tmp_path: Path) -> None:
    if torch.cuda.is_available():
        pytest.skip("a GPU is present")
    argv = ["train", "--data", str(data), "--method", "vfil", "--preset", "smoke"]
    argv += ["--out", str(tmp_path / "run"), "--device", "cuda", "--quiet"]
    done = subprocess.run(
        [sys.executable, "-m", "vfil.cli", *argv], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 2
    assert done.stderr.strip().count("\n") == 0
    assert "vfil train: error: device 'cuda' was asked for but no CUDA GPU" in done.stderr


def test_checkpoints_record_their_training_labels(data: Path, reference: Path, tmp_path: Path):
    """Every checkpoint of a run names its training labels; an older one (without the record)
    finds them in its run's run.json; one found nowhere is refused with the way out."""
    from vfil.model import CheckpointError, save_checkpoint
    from vfil.train import training_labels_hz

    best = load_checkpoint(reference / "best")
    assert best.extra["train_labels_hz"] == [0.4, 0.6, 0.8]
    snapshot = load_checkpoint(snapshot_dirs(reference)[0])
    assert training_labels_hz(snapshot) == (0.4, 0.6, 0.8)

    def rewrite(where: Path, extra: dict) -> Path:
        save_checkpoint(
            where, best.model, best.scaler, extra, method="vfil", normalization=best.normalization
        )
        return where

    older = {k: v for k, v in best.extra.items() if k != "train_labels_hz"}
    run = tmp_path / "run"
    run.mkdir()
    (run / "run.json").write_text((reference / "run.json").read_text())
    assert training_labels_hz(load_checkpoint(rewrite(run / "best", older))) == (0.4, 0.6, 0.8)
    alone = rewrite(tmp_path / "alone", older)
    with pytest.raises(CheckpointError, match="--label-input commanded"):
        training_labels_hz(load_checkpoint(alone))
    for bad in (["fast"], [0.4, -0.6], "0.4"):
        with pytest.raises(CheckpointError, match="bad training labels"):
            training_labels_hz(
                load_checkpoint(rewrite(tmp_path / "bad", {**older, "train_labels_hz": bad}))
            )
    other = {**older, "dataset": {**older["dataset"], "manifest_sha256": "0" * 64}}
    with pytest.raises(CheckpointError, match="does not record"):
        training_labels_hz(load_checkpoint(rewrite(run / "snapshots" / "epoch_001", other)))
