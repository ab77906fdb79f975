"""One autonomous trial: 40 s on the simulated scene; the robot must press, grasp and wipe itself.

Seeded per-trial variation: the follower's start pose, the eraser's place, a small jitter of the
board height, and the sensor-noise stream. The trial records success, the achieved wiping
frequency and a compact trace (hand position and gripper angle at 100 Hz, the eraser–board
contact at 500 Hz, the control steps at which the model stepped) from which anyone can recompute
both.

Success. The paper: a trial fails if the eraser loses contact with the board at any time after
the pressing phase. An autonomous run has no phase labels, so the pressing phase is taken to end
at the grasp: the first moment the follower's gripper is closed (angle below
``grasp_angle_rad``) with its palm on the handle (within ``grasp_distance_m`` of the handle's
top). A run that never grasps, or never wipes (the *eraser* carried back and forth, at least
two strokes of ``min_stroke_m``), fails too — "the robot must press, grasp and wipe by itself";
a hand waving in the air next to a resting eraser keeps "contact" but wipes nothing.
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np

from vfil.control.joint import JointState
from vfil.rig import Rig, RigConfig
from vfil.robot.crane_x7 import N_CONTROLLED
from vfil.robot.scene import SceneConfig
from vfil.runtime.leaders import LeaderSource
from vfil.runtime.loop import AutonomousLoop, LoopStats
from vfil.tasks.measures import stroke_amplitude, wiping_frequency, wiping_success
from vfil.teleop.demonstration import ERASER_XY_M, START_POSE_RAD

TrialMethod = Literal["vfil", "cfil", "playback"]
METHODS: tuple[str, ...] = ("vfil", "cfil", "playback")
WIPING_AXIS = 1
TRACE_RATE_HZ = 100.0


@dataclass(frozen=True)
class TrialSpec:
    """Which trial: method, board height (m), commanded frequency (Hz), index and seed."""

    method: str
    height_m: float
    f_label_hz: float
    trial: int
    seed: int

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method={self.method!r}: expected one of {METHODS}")
        if not (self.f_label_hz > 0 and math.isfinite(self.f_label_hz)):
            raise ValueError(f"f_label_hz={self.f_label_hz!r}: must be a finite number > 0")

    @property
    def name(self) -> str:
        """File-name-safe identifier, e.g. ``vfil_h10_f1.4_t3``."""
        return f"{self.method}_h{self.height_m * 100:g}_f{self.f_label_hz:g}_t{self.trial}"


@dataclass(frozen=True)
class TrialConfig:
    """How trials run: duration (s), variation (rad, m), and the measures' thresholds."""

    duration_s: float = 40.0
    rig: RigConfig = field(default_factory=RigConfig)
    start_pose_std_rad: float = 0.01
    eraser_xy_scatter_m: float = 0.002
    board_height_jitter_m: float = 0.002
    grasp_angle_rad: float = 0.15
    grasp_distance_m: float = 0.012
    wipe_settle_s: float = 1.0
    min_stroke_m: float = 0.01


@dataclass(frozen=True)
class TrialResult:
    """What one trial achieved (one record of results.json)."""

    method: str
    height_cm: float
    f_label: float
    trial: int
    seed: int
    success: bool
    achieved_frequency_hz: float | None
    contact_kept: bool
    grasped: bool
    wiped: bool
    grasp_time_s: float | None
    first_loss_time_s: float | None
    stroke_amplitude_m: float | None
    model_steps: int
    failure: str | None
    real_time_factor: float
    runtime: dict[str, object] | None = None  # the model leader's diagnostics(), if any

    def to_dict(self) -> dict[str, object]:
        """JSON-able record."""
        return dict(self.__dict__)


@dataclass
class TrialTrace:
    """The compact trace of a trial: enough to recompute success and frequency."""

    time_s: np.ndarray  # (m,) at TRACE_RATE_HZ
    hand_position_m: np.ndarray  # (m, 3)
    handle_top_m: np.ndarray  # (m, 3) centre of the eraser handle's top face
    gripper_rad: np.ndarray  # (m,)
    contact: np.ndarray  # (n,) bool at the control rate
    control_rate_hz: float
    model_step_times_s: np.ndarray

    def save(self, path: Path) -> Path:
        """Writes the trace as a .npz of plain arrays (no pickle), atomically."""
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez_compressed(
                    f,
                    time_s=self.time_s,
                    hand_position_m=self.hand_position_m,
                    handle_top_m=self.handle_top_m,
                    gripper_rad=self.gripper_rad,
                    contact_packed=np.packbits(self.contact),
                    n_contact=np.array(len(self.contact)),
                    control_rate_hz=np.array(self.control_rate_hz),
                    model_step_times_s=self.model_step_times_s,
                )
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
        return path

    @classmethod
    def load(cls, path: Path) -> TrialTrace:
        """Reads a trace written by :meth:`save` (refusing pickled objects)."""
        with np.load(path, allow_pickle=False) as z:
            n = int(z["n_contact"])
            return cls(
                time_s=z["time_s"],
                hand_position_m=z["hand_position_m"],
                handle_top_m=z["handle_top_m"],
                gripper_rad=z["gripper_rad"],
                contact=np.unpackbits(z["contact_packed"])[:n].astype(bool),
                control_rate_hz=float(z["control_rate_hz"]),
                model_step_times_s=z["model_step_times_s"],
            )


def measure(trace: TrialTrace, config: TrialConfig) -> dict[str, object]:
    """Success and achieved frequency recomputed from a trace (the figures come from here)."""
    near = np.linalg.norm(trace.hand_position_m - trace.handle_top_m, axis=1)
    grasped_at = np.flatnonzero(
        (trace.gripper_rad < config.grasp_angle_rad) & (near < config.grasp_distance_m)
    )
    out: dict[str, object] = {
        "grasped": bool(len(grasped_at)),
        "grasp_time_s": None,
        "contact_kept": False,
        "first_loss_time_s": None,
        "wiped": False,
        "achieved_frequency_hz": None,
        "stroke_amplitude_m": None,
    }
    if not len(grasped_at):
        return out
    t_grasp = float(trace.time_s[grasped_at[0]])
    out["grasp_time_s"] = t_grasp
    rate = trace.control_rate_hz
    # contact[k] is the world at (k + 1)·ts, as every trace sample.
    press_end = min(max(round(t_grasp * rate) - 1, 0), len(trace.contact) - 1)
    result = wiping_success(trace.contact, rate, press_end)
    out["contact_kept"] = result.success
    out["first_loss_time_s"] = result.first_loss_time_s
    window = trace.time_s >= t_grasp + config.wipe_settle_s
    y = trace.hand_position_m[window, WIPING_AXIS]
    eraser_y = trace.handle_top_m[window, WIPING_AXIS]
    if len(y) > 2 * TRACE_RATE_HZ:
        frequency = wiping_frequency(y, TRACE_RATE_HZ)
        amplitude = stroke_amplitude(eraser_y, TRACE_RATE_HZ)
        if math.isfinite(frequency):
            out["achieved_frequency_hz"] = frequency
        if math.isfinite(amplitude):
            out["stroke_amplitude_m"] = amplitude
        out["wiped"] = bool(
            math.isfinite(frequency)
            and math.isfinite(amplitude)
            and amplitude >= config.min_stroke_m
        )
    return out


def trial_rig_config(spec: TrialSpec, config: TrialConfig) -> RigConfig:
    """The follower-only world of one trial, with its seeded variation."""
    rng = np.random.default_rng(spec.seed)
    start = np.asarray(START_POSE_RAD) + rng.normal(0.0, config.start_pose_std_rad, N_CONTROLLED)
    start[-1] = START_POSE_RAD[-1]
    eraser = np.asarray(ERASER_XY_M) + rng.uniform(-1, 1, 2) * config.eraser_xy_scatter_m
    height = spec.height_m + rng.uniform(-1, 1) * config.board_height_jitter_m
    base = config.rig
    scene: SceneConfig = replace(
        base.sim.scene,
        include_leader=False,
        board_height_m=float(height),
        eraser_start_xy_m=(float(eraser[0]), float(eraser[1])),
    )
    sim = replace(
        base.sim,
        scene=scene,
        initial_angles_rad=tuple(float(v) for v in start),
        seed=int(rng.integers(2**31)),
    )
    return replace(base, sim=sim)


def run_trial(
    spec: TrialSpec, leader: LeaderSource, config: TrialConfig | None = None
) -> tuple[TrialResult, TrialTrace]:
    """Runs one autonomous trial with ``leader`` as the follower's reference."""
    config = config or TrialConfig()
    rig = Rig(trial_rig_config(spec, config))
    sim, gt = rig.sim, rig.sim.ground_truth
    controller = rig.follower_controller()
    loop = AutonomousLoop(sim, controller, leader)
    n = round(config.duration_s / sim.control_period_s)
    every = round(1.0 / (TRACE_RATE_HZ * sim.control_period_s))
    contact = np.zeros(n, dtype=bool)
    m = n // every
    hand = np.zeros((m, 3))
    handle = np.zeros((m, 3))
    gripper = np.full(m, np.inf)
    gripper_index = N_CONTROLLED - 1

    def record(k: int, state: JointState, command: JointState) -> None:
        # Called after the step: everything recorded here is the world at (k + 1)·ts.
        contact[k] = gt.eraser_board_contact()
        if k % every == 0 and k // every < m:
            hand[k // every] = gt.tool_position(sim.follower)
            handle[k // every] = gt.eraser_handle_top()
            gripper[k // every] = gt.joint_angles(sim.follower)[gripper_index]

    stats: LoopStats = loop.run(n, on_step=record)
    times = (np.arange(m) * every + 1) * sim.control_period_s
    steps = np.asarray(getattr(leader, "model_step_control_steps", []), dtype=float)
    trace = TrialTrace(
        time_s=times,
        hand_position_m=hand,
        handle_top_m=handle,
        gripper_rad=gripper,
        contact=contact,
        control_rate_hz=1.0 / sim.control_period_s,
        model_step_times_s=steps * sim.control_period_s,
    )
    measured = measure(trace, config)
    success = bool(
        stats.failure is None
        and measured["grasped"]
        and measured["contact_kept"]
        and measured["wiped"]
    )
    result = TrialResult(
        method=spec.method,
        height_cm=round(spec.height_m * 100, 6),
        f_label=spec.f_label_hz,
        trial=spec.trial,
        seed=spec.seed,
        success=success,
        achieved_frequency_hz=measured["achieved_frequency_hz"],
        contact_kept=bool(measured["contact_kept"]),
        grasped=bool(measured["grasped"]),
        wiped=bool(measured["wiped"]),
        grasp_time_s=measured["grasp_time_s"],
        first_loss_time_s=measured["first_loss_time_s"],
        stroke_amplitude_m=measured["stroke_amplitude_m"],
        model_steps=len(steps),
        failure=stats.failure,
        real_time_factor=round(stats.real_time_factor, 2),
        runtime=_json_safe(getattr(leader, "diagnostics", lambda: None)()),
    )
    return result, trace


def _json_safe(value: object) -> object:
    """NaN and inf become None, so that results.json stays valid JSON."""
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
