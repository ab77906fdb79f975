"""Ensembles: the mean of the members' steps, on disk by digest, refused when members disagree."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from model_testing import make_model, make_scaler, raw_inputs

from vfil.data.normalization import NormalizationConfig
from vfil.model import CheckpointError, ModelConfig, StepPolicy, load_checkpoint, save_checkpoint
from vfil.model.ensemble import (
    ENSEMBLE_FILE,
    EnsemblePolicy,
    is_ensemble,
    load_ensemble,
    load_policy,
    write_ensemble,
)

NORM = NormalizationConfig()
EXTRA = {"train_labels_hz": [0.4, 0.6, 0.8]}


def _save(directory: Path, seed: int, method: str = "vfil", **changes) -> Path:
    cfg = ModelConfig.preset(changes.pop("preset", "smoke"))
    extra = {**EXTRA, **changes.pop("extra", {})}
    save_checkpoint(
        directory,
        make_model(cfg, seed),
        make_scaler(cfg, seed),
        extra,
        method=method,
        normalization=changes.pop("normalization", NORM),
    )
    return directory


def _policy(directory: Path) -> StepPolicy:
    checkpoint = load_checkpoint(directory)
    return StepPolicy(checkpoint.model, checkpoint.scaler)


def test_the_ensemble_steps_every_member_and_returns_the_mean_of_their_outputs(tmp_path):
    members = [_save(tmp_path / f"m{s}", s) for s in range(3)]
    write_ensemble(tmp_path / "ens", members)
    ensemble, checkpoint = load_ensemble(tmp_path / "ens")
    assert checkpoint.method == "vfil" and len(ensemble.members) == 3
    singles = [_policy(m) for m in members]
    xs = raw_inputs(load_checkpoint(members[0]).scaler, 40)
    for _ in range(2):  # reset() starts every member's episode again
        ensemble.reset()
        for s in singles:
            s.reset()
        for k, x in enumerate(xs):
            outputs = [s.step(x).copy() for s in singles]
            want = (outputs[0] + outputs[1] + outputs[2]) / 3.0
            np.testing.assert_array_equal(ensemble.step(x, prepare_next=k % 2 == 0), want)


def test_an_ensemble_of_one_is_the_member_bit_for_bit(tmp_path):
    member = _save(tmp_path / "m", 4, preset="quick")
    write_ensemble(tmp_path / "ens", [member])
    ensemble, _ = load_policy(tmp_path / "ens")
    single, _ = load_policy(member)
    assert isinstance(ensemble, EnsemblePolicy) and isinstance(single, StepPolicy)
    for x in raw_inputs(load_checkpoint(member).scaler, 30):
        np.testing.assert_array_equal(ensemble.step(x), single.step(x))


class _RefusesOnRequest(StepPolicy):
    """A real member that refuses its step when asked, as on a non-finite output."""

    refuse = False

    def step(self, x: np.ndarray, *, prepare_next: bool = False) -> np.ndarray:
        if self.refuse:
            raise ValueError("StepPolicy.step: non-finite output")
        return super().step(x, prepare_next=prepare_next)


def test_a_refused_step_leaves_every_member_as_it_was(tmp_path):
    """The second member refuses: the first, already stepped, is put back too."""
    cfg = ModelConfig.preset("smoke")
    scaler = make_scaler(cfg, 0)
    second = _RefusesOnRequest(make_model(cfg, 1), scaler)
    ensemble = EnsemblePolicy([StepPolicy(make_model(cfg, 0), scaler), second])
    reference = StepPolicy(make_model(cfg, 0), scaler)
    xs = raw_inputs(scaler, 4)
    for x in xs[:2]:
        ensemble.step(x)
        reference.step(x)
    before = [m.get_state() for m in ensemble.members]
    second.refuse = True
    with pytest.raises(ValueError, match="non-finite"):
        ensemble.step(xs[2])
    for member, (h, c) in zip(ensemble.members, before, strict=True):
        np.testing.assert_array_equal(member.get_state()[0], h)
        np.testing.assert_array_equal(member.get_state()[1], c)
    np.testing.assert_array_equal(ensemble.members[0].step(xs[2]), reference.step(xs[2]))


def test_the_file_names_members_relative_to_it_with_their_digests(tmp_path):
    members = [_save(tmp_path / "runs" / f"m{s}" / "best", s) for s in range(2)]
    manifest = write_ensemble(tmp_path / "ens", members)
    assert manifest == tmp_path / "ens" / ENSEMBLE_FILE and is_ensemble(tmp_path / "ens")
    record = json.loads(manifest.read_text())
    assert [m["path"] for m in record["members"]] == ["../runs/m0/best", "../runs/m1/best"]
    assert all(len(m["checkpoint_sha256"]) == 64 for m in record["members"])
    assert record["method"] == "vfil"
    (tmp_path / "moved").mkdir()
    for name in ("runs", "ens"):  # the tree moves as a whole
        (tmp_path / name).rename(tmp_path / "moved" / name)
    assert len(load_ensemble(tmp_path / "moved" / "ens")[0].members) == 2


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"method": "cfil"}, "method"),
        ({"normalization": NormalizationConfig(average_observations=True)}, "normalization"),
        ({"extra": {"train_labels_hz": [0.6]}}, "training labels"),
    ],
)
def test_members_that_disagree_on_what_the_runtime_needs_are_refused(tmp_path, change, message):
    first = _save(tmp_path / "a", 0)
    other = _save(tmp_path / "b", 1, **change)
    with pytest.raises(CheckpointError, match=message):
        write_ensemble(tmp_path / "ens", [first, other])
    assert not (tmp_path / "ens").exists()


def test_a_member_that_does_not_record_its_training_labels_is_not_compared_on_them(tmp_path):
    # Checkpoints written before the record have no train_labels_hz; the others must agree.
    old = _save(tmp_path / "old", 0, extra={"train_labels_hz": None})
    members = [old, _save(tmp_path / "a", 1), _save(tmp_path / "b", 2)]
    write_ensemble(tmp_path / "ens", members)
    assert len(load_policy(tmp_path / "ens")[0].members) == 3
    other = _save(tmp_path / "c", 3, extra={"train_labels_hz": [0.6]})
    with pytest.raises(CheckpointError, match="training labels"):
        write_ensemble(tmp_path / "ens2", [old, members[1], other])
    assert not (tmp_path / "ens2").exists()


def test_members_of_other_sizes_may_join(tmp_path):
    members = [_save(tmp_path / "a", 0), _save(tmp_path / "b", 1, preset="quick")]
    write_ensemble(tmp_path / "ens", members)
    ensemble, _ = load_ensemble(tmp_path / "ens")
    x = raw_inputs(load_checkpoint(members[0]).scaler, 1)[0]
    assert np.isfinite(ensemble.step(x)).all()


def test_a_member_changed_afterwards_is_refused_when_the_ensemble_loads(tmp_path):
    members = [_save(tmp_path / f"m{s}", s) for s in range(2)]
    write_ensemble(tmp_path / "ens", members)
    _save(members[1], 7)  # retrained in place
    with pytest.raises(CheckpointError, match="changed since the ensemble was written"):
        load_ensemble(tmp_path / "ens")
    (tmp_path / "ens" / ENSEMBLE_FILE).write_text('{"format": 1, "members": [')
    with pytest.raises(CheckpointError, match="not an ensemble file"):
        load_ensemble(tmp_path / "ens")


def test_bad_member_lists_are_refused(tmp_path):
    member = _save(tmp_path / "m", 0)
    with pytest.raises(ValueError, match="distinct"):
        write_ensemble(tmp_path / "ens", [member, member])
    with pytest.raises(ValueError, match="1–32 members"):
        write_ensemble(tmp_path / "ens", [])
    with pytest.raises(CheckpointError):
        write_ensemble(tmp_path / "ens", [member, tmp_path / "nowhere"])
    assert not (tmp_path / "ens").exists()
