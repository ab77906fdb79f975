"""Demonstrations on real arms: a person teleoperates the leader in time with a metronome.

The same recording loop as the simulator's (:class:`~vfil.teleop.recording.TeleoperationLoop`)
on any arm pair with a leader, paced by the clock the caller gives (a wall clock on hardware).
There is no operator model and no ground truth: the person's hand acts on the leader by itself,
and the episode is stored without ``ground_truth`` (:attr:`vfil.data.Episode.ground_truth` is
None). What the simulator's operator does by phases, the session does by time: a lead-in
(``lead_in_s``: approach, press on the eraser, grasp it) and then the wipe, one stroke per
metronome beat (``2 f_label`` beats per second, 72 bpm at 0.6 Hz, as the operator model
counts). The episode's phases are ``lead_in`` and ``wipe``; its measured frequency comes from
the follower's forward kinematics (:meth:`vfil.tasks.wiping.WipingTask.episode_frequency`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

import vfil
from vfil.data import Episode, EpisodeMeta, ExtraValue, append_episode, open_dataset
from vfil.rig import ControlConfig, Rig
from vfil.robot.clock import Clock
from vfil.robot.interface import ArmPair
from vfil.teleop.recording import HandOnLeader, TeleoperationLoop

__all__ = [
    "ArmsRecording",
    "EmulatedWipingHand",
    "Metronome",
    "record_on_arms",
    "record_session",
    "still_to_record",
]

Metronome = Callable[[int, float], None]
"""Called on each beat ``b`` (0 = the first stroke) at session time ``t`` (s)."""


@dataclass(frozen=True)
class ArmsRecording:
    """One demonstration on arms: label (Hz), board height (m), length and lead-in (s)."""

    f_label_hz: float
    board_height_m: float
    duration_s: float = 40.0
    lead_in_s: float = 8.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.f_label_hz) and self.f_label_hz > 0):
            raise ValueError(f"f_label_hz={self.f_label_hz!r}: must be a finite number > 0")
        if not (0 < self.board_height_m < 0.4):
            raise ValueError(f"board_height_m={self.board_height_m!r}: must lie in (0, 0.4) m")
        if not (math.isfinite(self.lead_in_s) and self.lead_in_s >= 0):
            raise ValueError(f"lead_in_s={self.lead_in_s!r}: must be ≥ 0 s")
        if not (math.isfinite(self.duration_s) and self.duration_s > self.lead_in_s):
            raise ValueError(
                f"duration_s={self.duration_s!r}: must exceed the lead-in ({self.lead_in_s} s)"
            )

    @property
    def beat_s(self) -> float:
        """Metronome period (s): one stroke, half a wiping cycle."""
        return 0.5 / self.f_label_hz

    @property
    def bpm(self) -> float:
        """Metronome tempo, beats per minute."""
        return 60.0 / self.beat_s


def record_on_arms(
    rig: Rig,
    recording: ArmsRecording,
    clock: Clock,
    *,
    seed: int,
    hand: HandOnLeader | None = None,
    metronome: Metronome | None = None,
    extra: Mapping[str, ExtraValue] | None = None,
) -> Episode:
    """Records one demonstration on ``rig``'s arm pair and returns it (no ground truth).

    ``metronome`` is called on every beat from the end of the lead-in; ``hand`` acts on the
    leader before each period (None on hardware: the person's hand needs no call; an emulated
    bus takes :class:`EmulatedWipingHand`). ``seed`` identifies the episode (nothing random is
    drawn); ``extra`` adds free metadata (the robot, its ports).
    """
    period = rig.pair.control_period_s
    n = round(recording.duration_s / period)
    first_wipe = round(recording.lead_in_s / period)
    beat = [-1]

    def tick(k: int, t: float) -> None:
        if hand is not None:
            hand(k, t)
        if metronome is not None and k >= first_wipe:
            b = math.floor((k - first_wipe) * period / recording.beat_s + 1e-9)
            if b != beat[0]:
                beat[0] = b
                metronome(b, t)

    arrays = TeleoperationLoop(rig, clock).run(n, hand=tick)
    phases = {"wipe": (first_wipe, n)}
    if first_wipe > 0:
        phases = {"lead_in": (0, first_wipe), **phases}
    meta_extra: dict[str, ExtraValue] = {
        "recorded_on": "arms",
        "metronome_bpm": recording.bpm,
        "lead_in_s": recording.lead_in_s,
        "clock_overruns": clock.overruns,
        "vfil_version": vfil.__version__,
        **dict(extra or {}),
    }
    return Episode(
        sample_rate_hz=1.0 / period,
        joint_names=rig.pair.follower.joint_names,
        **arrays,
        ground_truth=None,
        meta=EpisodeMeta(
            f_label_hz=recording.f_label_hz,
            board_height_m=recording.board_height_m,
            seed=seed,
            phases=phases,
            extra=meta_extra,
        ),
    )


def still_to_record(out: Path, recordings: Sequence[ArmsRecording]) -> list[ArmsRecording]:
    """The planned recordings that the dataset at ``out`` does not hold yet (by label and
    board height, as many of each as the plan asks): a session goes on where one stopped."""
    have: list[tuple[float, float]] = []
    if (out / "dataset.json").is_file():
        have = [(e.f_label_hz, e.board_height_m) for e in open_dataset(out)]
    todo = []
    for recording in recordings:
        key = (recording.f_label_hz, recording.board_height_m)
        if key in have:
            have.remove(key)
        else:
            todo.append(recording)
    return todo


def record_session(
    out: Path,
    pair: ArmPair,
    recordings: Sequence[ArmsRecording],
    clock_factory: Callable[[float], Clock],
    *,
    control: ControlConfig | None = None,
    seed: int = 0,
    before: Callable[[int, ArmsRecording], None] | None = None,
    hand_for: Callable[[ArmsRecording], HandOnLeader | None] | None = None,
    metronome: Metronome | None = None,
    extra: Mapping[str, ExtraValue] | None = None,
    log: Callable[[str], None] = print,
) -> int:
    """Records on the connected ``pair`` each planned demonstration ``out`` still lacks, one
    after another, appending each to the dataset as it ends (atomically), so an interrupted
    session loses only the demonstration under way; returns the number of episodes in ``out``.

    ``before(i, recording)`` is where the person gets ready; ``hand_for(recording)`` the hand
    on the leader (None: a person's); episode k gets the seed ``seed + k``.
    """
    todo = still_to_record(out, recordings)
    index = len(open_dataset(out)) if (out / "dataset.json").is_file() else 0
    for i, recording in enumerate(todo, start=1):
        if before is not None:
            before(i, recording)
        episode = record_on_arms(
            Rig(pair, control),
            recording,
            clock_factory(pair.control_period_s),
            seed=seed + index,
            hand=None if hand_for is None else hand_for(recording),
            metronome=metronome,
            extra=extra,
        )
        append_episode(out, episode)
        log(
            f"saved episode {index} to {out}: {recording.f_label_hz:g} Hz, board at "
            f"{recording.board_height_m * 100:g} cm, {episode.duration_s:.1f} s, "
            f"{episode.meta.extra['clock_overruns']} late periods"
        )
        index += 1
    return index


class _HeldServo(Protocol):
    theta: float
    omega: float
    external_torque_nm: float


class EmulatedWipingHand:
    """A stand-in for the person on an emulated bus: after the lead-in it moves the leader's
    j1 like a hand would, a spring (N·m/rad) and damper (N·m·s/rad) pulling it toward a
    target that swings ``amplitude_rad`` about where it stood at the label's frequency."""

    def __init__(
        self,
        servo: _HeldServo,
        recording: ArmsRecording,
        amplitude_rad: float = 0.15,
        stiffness_nm_per_rad: float = 1.0,
        damping_nm_s_per_rad: float = 0.1,
    ) -> None:
        self.servo = servo
        self.recording = recording
        self.amplitude_rad = amplitude_rad
        self.stiffness = stiffness_nm_per_rad
        self.damping = damping_nm_s_per_rad
        self._centre: float | None = None

    def __call__(self, k: int, t: float) -> None:
        """Sets the hand's torque on j1 for the period starting at ``t`` (s)."""
        since = t - self.recording.lead_in_s
        servo = self.servo
        if since < 0:
            servo.external_torque_nm = 0.0
            return
        if self._centre is None:
            self._centre = float(servo.theta)
        swing = np.sin(2 * np.pi * self.recording.f_label_hz * since)
        target = self._centre + self.amplitude_rad * float(swing)
        servo.external_torque_nm = (
            self.stiffness * (target - servo.theta) - self.damping * servo.omega
        )
