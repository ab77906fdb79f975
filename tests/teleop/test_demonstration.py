"""One teleoperated demonstration: it looks like teleoperation, not playback, and it succeeds."""

from dataclasses import replace

import numpy as np
import pytest

from vfil.robot.crane_x7 import CONTROLLED_JOINTS
from vfil.robot.scene import SceneConfig
from vfil.teleop.demonstration import (
    CollectionConfig,
    DemonstrationSpec,
    simulate_demonstration,
)
from vfil.teleop.report import summarize

PRESSING = [CONTROLLED_JOINTS.index(j) for j in ("j2", "j4")]


@pytest.fixture(scope="module")
def episode():
    return simulate_demonstration(DemonstrationSpec(f_label_hz=0.6, board_height_m=0.10, seed=11))


def test_demonstration_succeeds_at_its_label(episode):
    summary = summarize(0, episode)
    assert summary.success
    assert abs(summary.frequency_error_percent) < 5.0
    assert episode.n_samples == 20_000  # 40 s at 500 Hz
    assert list(episode.meta.phases) == ["settle", "approach", "press", "grasp", "wipe"]


def test_operator_finds_the_height_by_pressing(episode):
    eraser_top = 0.10 + SceneConfig().eraser_height_m
    found = episode.meta.extra["operator_found_contact_height_m"]
    assert found == pytest.approx(eraser_top, abs=0.005)


def test_operator_target_lies_below_the_board_during_contact(episode):
    wipe = episode.phase("wipe")
    target_z = episode.ground_truth.operator_target[wipe, 2]
    hand_z = episode.ground_truth.hand_position[wipe, 2]
    assert (target_z < episode.meta.board_height_m).all()  # below the board surface itself
    assert (hand_z - target_z > 0.05).all()  # the hand is held up by the eraser and board
    felt_up = episode.ground_truth.operator_felt_force[wipe, 2]
    assert np.median(felt_up) > 2.0  # and the operator feels the board push back


def test_arms_stay_close(episode):
    err = episode.follower_theta - episode.leader_theta
    rms = np.sqrt(np.mean(err**2, axis=0))
    assert (rms < 0.01).all(), dict(zip(CONTROLLED_JOINTS, rms.round(4), strict=True))


def test_torques_mirror_on_the_pressing_joints(episode):
    wipe = episode.phase("wipe")
    tau_l = episode.leader_tau[wipe][:, PRESSING]
    tau_f = episode.follower_tau[wipe][:, PRESSING]
    assert (np.abs(tau_f.mean(axis=0)) > 0.3).all()  # real pressing torque
    imbalance = np.abs((tau_l + tau_f).mean(axis=0)) / np.abs(tau_f).mean(axis=0)
    assert (imbalance < 0.05).all(), imbalance
    # Over time, too, where the torque swings with the strokes (j1 drives them, j4 presses);
    # j2's swings are within its sensing noise. A 50 ms moving average removes that noise.
    kernel = np.ones(25) / 25
    for name in ("j1", "j4"):
        j = CONTROLLED_JOINTS.index(name)
        leader = np.convolve(episode.leader_tau[wipe, j], kernel, "valid")
        follower = np.convolve(episode.follower_tau[wipe, j], kernel, "valid")
        assert np.corrcoef(leader, -follower)[0, 1] > 0.9, name


def test_gripper_holds_the_eraser_handle(episode):
    wipe = episode.phase("wipe")
    gripper = episode.follower_theta[wipe, CONTROLLED_JOINTS.index("gripper")]
    # The 14 mm handle between fingers 18 mm apart at 0 rad: closed a little past parallel.
    assert np.all((gripper > -0.08) & (gripper < 0.0))


def test_same_seed_same_demonstration_bit_for_bit():
    config = CollectionConfig()
    short = replace(config, operator=replace(config.operator, trial_s=6.0))
    spec = DemonstrationSpec(f_label_hz=0.8, board_height_m=0.15, seed=5)
    a = simulate_demonstration(spec, short)
    assert a == simulate_demonstration(spec, short)
    other = simulate_demonstration(replace(spec, seed=6), short)
    assert not np.array_equal(a.follower_theta, other.follower_theta)


def test_spec_refuses_bad_labels_and_heights():
    with pytest.raises(ValueError, match="f_label_hz"):
        DemonstrationSpec(f_label_hz=-0.6, board_height_m=0.1, seed=0)
    with pytest.raises(ValueError, match="board_height_m"):
        DemonstrationSpec(f_label_hz=0.6, board_height_m=0.0, seed=0)
