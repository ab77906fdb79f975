"""Demonstrations on real arms, run on the emulated Dynamixel bus: the recording, its metronome,
the episode without ground truth, and `vfil collect --robot dynamixel` end to end."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from arms_testing import record_emulated
from vfil.cli import main
from vfil.data import Episode, load_episode, open_dataset
from vfil.tasks.wiping import WipingTask
from vfil.teleop.arms import ArmsRecording


@pytest.fixture(scope="module")
def recorded() -> tuple[Episode, list[tuple[int, float]]]:
    """A 3.5 s demonstration at 1 Hz on emulated arms (0.5 s lead-in), and its beats."""
    beats: list[tuple[int, float]] = []
    episode = record_emulated(
        ArmsRecording(1.0, 0.15, duration_s=3.5, lead_in_s=0.5),
        seed=5,
        metronome=lambda b, t: beats.append((b, t)),
        extra={"robot": "dynamixel-emulated"},
    )
    return episode, beats


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"f_label_hz": 0.0}, "f_label_hz=0.0"),
        ({"f_label_hz": float("nan")}, "f_label_hz=nan"),
        ({"board_height_m": 0.5}, "board_height_m=0.5"),
        ({"lead_in_s": -1.0}, "lead_in_s=-1.0"),
        ({"duration_s": 5.0, "lead_in_s": 5.0}, "must exceed the lead-in"),
    ],
)
def test_a_recording_refuses_bad_settings(kwargs, match) -> None:
    settings = {"f_label_hz": 0.6, "board_height_m": 0.15, **kwargs}
    with pytest.raises(ValueError, match=match):
        ArmsRecording(**settings)


def test_the_metronome_beats_once_per_stroke_from_the_end_of_the_lead_in(recorded) -> None:
    """At 1 Hz: 120 bpm, a beat every 0.5 s from 0.5 s, numbered from 0."""
    episode, beats = recorded
    assert [b for b, _ in beats] == list(range(6))
    np.testing.assert_allclose([t for _, t in beats], 0.5 + 0.5 * np.arange(6), atol=1e-9)
    assert episode.meta.extra["metronome_bpm"] == 120.0


def test_the_episode_has_no_ground_truth_and_the_sessions_phases(recorded) -> None:
    episode, _ = recorded
    assert episode.ground_truth is None and not episode.has_ground_truth
    assert dict(episode.meta.phases) == {"lead_in": (0, 250), "wipe": (250, 1750)}
    assert episode.n_samples == 1750 and episode.sample_rate_hz == 500.0
    extra = episode.meta.extra
    assert extra["recorded_on"] == "arms" and extra["robot"] == "dynamixel-emulated"
    assert extra["clock_overruns"] == 0 and episode.meta.seed == 5


def test_the_wipe_is_measured_from_the_follower_encoders(recorded) -> None:
    """The emulated hand swings the leader at 1 Hz; the follower follows through 4-channel
    control, and the frequency measured by forward kinematics of its encoders is the label."""
    episode, _ = recorded
    assert np.ptp(episode.leader_theta[250:, 0]) > 0.2  # the hand moved the leader
    follower_error = np.abs(episode.follower_theta[:, 0] - episode.leader_theta[:, 0])
    assert follower_error.max() < 0.02  # rad
    assert WipingTask().episode_frequency(episode) == pytest.approx(1.0, rel=0.03)


def test_forward_kinematics_agrees_with_the_simulators_hand(one_demo_dataset) -> None:
    """Where there is ground truth, the hand from the follower's encoders is the simulated
    hand to within a millimetre: the measure real arms use is the simulator's."""
    episode = open_dataset(one_demo_dataset(4.0, 11)).load(0)
    task = WipingTask()
    truth = episode.ground_truth.hand_position
    from_encoders = task.episode_hand_position(episode.replace(ground_truth=None))
    assert np.abs(from_encoders - truth).max() < 1e-3


def test_vfil_collect_on_emulated_arms_appends_and_goes_on(tmp_path: Path, capsys) -> None:
    """`vfil collect --robot dynamixel --emulate`: every demonstration of the plan is appended
    as it is recorded; a second run of the same plan records nothing again."""
    out = tmp_path / "arms"
    argv = [
        "collect", "--robot", "dynamixel", "--emulate", "--out", str(out),
        "--frequencies", "0.8", "--heights-cm", "15", "--repeats", "1",
        "--seconds", "1.5", "--lead-in", "0.25",
    ]  # fmt: skip
    assert main(argv) == 0
    index = open_dataset(out)
    assert len(index) == 1
    episode = load_episode(index.path(0))
    assert episode.ground_truth is None and episode.meta.f_label_hz == 0.8
    assert main(argv) == 0
    assert "already holds every demonstration" in capsys.readouterr().out
    assert main(["inspect", str(out)]) == 0
    assert "recorded on arms, without ground truth" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, match",
    [
        (["--emulate"], "--emulate: only with --robot dynamixel"),
        (["--follower", "/dev/ttyUSB0"], "--follower: only with --robot dynamixel"),
        (
            ["--robot", "dynamixel", "--emulate", "--workers", "2"],
            "--workers: only for --robot sim",
        ),
        (["--robot", "dynamixel", "--follower", "/dev/null"], "give --leader PORT"),
    ],
)
def test_collect_refuses_options_of_the_other_robot(tmp_path, capsys, argv, match) -> None:
    code = main(["collect", "--out", str(tmp_path / "x"), *argv])
    assert code == 2 and match in capsys.readouterr().err
    assert not (tmp_path / "x" / "dataset.json").exists()


def test_a_session_records_only_what_the_dataset_lacks(recorded, tmp_path: Path) -> None:
    """By label and height, as many of each as planned: one 1 Hz episode kept, the plan's
    second 1 Hz and its 0.6 Hz still to record, in plan order."""
    from vfil.data import append_episode
    from vfil.teleop.arms import still_to_record

    episode, _ = recorded
    plan = [ArmsRecording(1.0, 0.15), ArmsRecording(0.6, 0.15), ArmsRecording(1.0, 0.15)]
    assert still_to_record(tmp_path / "none", plan) == plan
    append_episode(tmp_path / "ds", episode)
    assert still_to_record(tmp_path / "ds", plan) == [plan[1], plan[2]]
    assert still_to_record(tmp_path / "ds", [ArmsRecording(1.0, 0.10)]) == [
        ArmsRecording(1.0, 0.10)
    ]
