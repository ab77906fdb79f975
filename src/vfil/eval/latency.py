"""Measuring the follower's tracking lag at a label on the trials' rig, for the runtime's lead.

The known leader is the demonstration that the playback method replays (the first 0.6 Hz
demonstration at the board height), time-scaled to the label by :class:`PlaybackLeader`, run
on the follower-only world of a trial without its seeded variation (nominal start pose, eraser
place and board height; sensor-noise seed 0). From the start of its looped wiping segment
(second upward stroke) for ``strokes`` strokes, the lag of the follower's measured angles
behind the commanded ones is estimated (least squares over shifts) on the joints that carry
the motion (:func:`vfil.runtime.latency.tracking_lag_s`). The result depends on the rig, the
height and the label only, so it is cached per (rig configuration, label, demonstration) in a
JSON file.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from vfil.control.joint import JointState
from vfil.data import Episode
from vfil.data.episode_file import episode_digest
from vfil.eval.playback import playback_demonstration
from vfil.eval.trial import TrialConfig, TrialSpec, trial_rig_config
from vfil.rig import Rig, RigConfig
from vfil.robot.clock import Clock
from vfil.runtime.latency import LagCache, lag_key, motion_joints, tracking_lag_s
from vfil.runtime.leaders import PlaybackLeader
from vfil.runtime.loop import AutonomousLoop
from vfil.timebase import BASE_FREQUENCY_HZ


@dataclass(frozen=True)
class LagMeasurement:
    """How the lag is measured: strokes of the wiping loop (count), the search range (s)."""

    strokes: int = 3
    max_lag_s: float = 0.1
    joint_fraction: float = 0.25

    def __post_init__(self) -> None:
        if self.strokes < 1:
            raise ValueError(f"LagMeasurement.strokes={self.strokes}: must be >= 1")
        if not (0 < self.max_lag_s < 1):
            raise ValueError(f"LagMeasurement.max_lag_s={self.max_lag_s}: must lie in (0, 1) s")


def nominal_rig_config(height_m: float, f_label_hz: float, config: TrialConfig) -> RigConfig:
    """The trials' rig at this height without their seeded variation (lag measurements)."""
    still = replace(config, placement=config.placement.still())
    return trial_rig_config(TrialSpec("playback", height_m, f_label_hz, 0, 0), still)


def nearest_demonstrated_height(dataset: Path, height_m: float, base_frequency_hz: float) -> float:
    """The board height (m) of the dataset's f0 demonstrations nearest to ``height_m``."""
    from vfil.data import open_dataset

    heights = sorted(
        {
            e.board_height_m
            for e in open_dataset(dataset)
            if abs(e.f_label_hz - base_frequency_hz) < 1e-9
        }
    )
    if not heights:
        raise ValueError(f"{dataset}: no {base_frequency_hz:g} Hz demonstration to replay")
    return min(heights, key=lambda h: (abs(h - height_m), h))


def follower_tracking_lag(
    dataset: Path,
    height_m: float,
    f_label_hz: float,
    config: TrialConfig | None = None,
    base_frequency_hz: float = BASE_FREQUENCY_HZ,
    measurement: LagMeasurement | None = None,
    cache: LagCache | None = None,
) -> dict[str, object]:
    """The follower's tracking lag (s) at ``f_label_hz``, measured or read from ``cache``.

    Returns the record: ``lag_s``, the joints it was measured on, label, height and the key.
    Where the replayed demonstration cannot be run at this label (the supervisor stops it:
    time-scaled, it asks a joint for more than the arm may do) ``lag_s`` is 0 — no lead —
    and ``unmeasured`` says why (a RuntimeWarning too).
    """
    config = config or TrialConfig()
    measurement = measurement or LagMeasurement()
    # A board at a height no demonstration saw takes the lag at the nearest demonstrated
    # height: a leader replayed onto a board it was not recorded at presses into it or misses
    # it, and the lag it then shows is not tracking. (Measured, the lag hardly depends on the
    # height: -1.1 / -1.6 ms at 0.6 Hz, +7.3 / +6.7 ms at 1.4 Hz for 10 / 15 cm.)
    height_m = nearest_demonstrated_height(dataset, height_m, base_frequency_hz)
    demo, loop = playback_demonstration(dataset, height_m, base_frequency_hz)
    rig_config = nominal_rig_config(height_m, f_label_hz, config)
    key = lag_key(
        {
            "rig": asdict(rig_config),
            "f_label_hz": f_label_hz,
            "base_frequency_hz": base_frequency_hz,
            "leader": episode_digest(demo),
            "measurement": asdict(measurement),
        }
    )
    if cache is not None and (hit := cache.get(key)) is not None:
        return hit
    rig = Rig(rig_config)
    replay = replay_tracking_lag(rig, demo, loop, f_label_hz, base_frequency_hz, measurement)
    if replay.failure is not None:
        # The demonstration, time-scaled to this label, asks for more than the arm may do (the
        # supervisor stopped it): there is no tracking to measure, so no lead is applied.
        unmeasured = _lag_record(0.0, f_label_hz, height_m, [], [], key)
        unmeasured["unmeasured"] = f"the replay at {f_label_hz:g} Hz stopped: {replay.failure}"
        warnings.warn(
            f"no tracking lag at {f_label_hz:g} Hz (the replay stopped: {replay.failure}); "
            "its trials run without a lead",
            RuntimeWarning,
            stacklevel=2,
        )
        if cache is not None:
            cache.put(key, unmeasured)
        return unmeasured
    record_out = _lag_record(
        replay.lag_s, f_label_hz, height_m, list(replay.joints), list(replay.window_s), key
    )
    if cache is not None:
        cache.put(key, record_out)
    return record_out


@dataclass(frozen=True)
class ReplayLag:
    """What one replay measured: the lag (s), its joints, its window (trial s), or why not."""

    lag_s: float
    joints: tuple[int, ...]
    window_s: tuple[float, float]
    failure: str | None = None


def replay_tracking_lag(
    rig: Rig,
    demo: Episode,
    loop: tuple[float, float],
    f_label_hz: float,
    base_frequency_hz: float = BASE_FREQUENCY_HZ,
    measurement: LagMeasurement | None = None,
    clock: Clock | None = None,
) -> ReplayLag:
    """Replays the demonstration's leader, time-scaled to ``f_label_hz``, on ``rig``'s
    follower (a simulated one, or real arms on a wall ``clock``) and measures how far the
    follower's encoders lag the commanded angles over ``measurement.strokes`` strokes of the
    wiping loop (``loop``: recording s)."""
    measurement = measurement or LagMeasurement()
    robot = rig.pair
    control_period = robot.control_period_s
    speed = f_label_hz / base_frequency_hz
    start_s = loop[0] / speed  # trial time of the window (s)
    stop_s = (loop[0] + measurement.strokes / base_frequency_hz) / speed
    n = math.ceil(stop_s / control_period) + round(measurement.max_lag_s / control_period) + 1
    first = round(start_s / control_period)
    leader = PlaybackLeader(
        demo.leader_theta,
        demo.leader_omega,
        demo.leader_tau,
        demo.sample_rate_hz,
        f_label_hz,
        base_frequency_hz=base_frequency_hz,
        control_period_s=control_period,
        loop_s=loop,
    )
    commanded = np.zeros((n, demo.leader_theta.shape[1]))
    measured = np.zeros_like(commanded)

    def record(k: int, state: JointState, command: JointState) -> None:
        commanded[k] = command.theta
        measured[k] = state.theta  # the encoders read at the start of step k

    stats = AutonomousLoop(robot, rig.follower_controller(), leader).run(
        n, on_step=record, clock=clock
    )
    window_s = (round(float(start_s), 4), round(float(stop_s), 4))
    if stats.failure is not None:
        return ReplayLag(0.0, (), window_s, stats.failure)
    margin = round(measurement.max_lag_s / control_period)
    window = slice(max(first - margin, 0), n)  # the margin lets the reference shift in the record
    joints = motion_joints(commanded[first:], measurement.joint_fraction)
    lag = tracking_lag_s(
        commanded[window][:, joints],
        measured[window][:, joints],
        control_period,
        measurement.max_lag_s,
    )
    return ReplayLag(lag, joints, window_s)


def _lag_record(
    lag_s: float,
    f_label_hz: float,
    height_m: float,
    joints: list[int],
    window_s: list[float],
    key: str,
) -> dict[str, object]:
    """One tracking-lag record as :func:`follower_tracking_lag` returns and caches it."""
    return {
        "lag_s": lag_s,
        "f_label_hz": f_label_hz,
        "height_m": height_m,
        "joints": joints,
        "window_s": window_s,
        "key": key,
    }
