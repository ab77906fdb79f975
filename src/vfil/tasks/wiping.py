"""The wiping task as one object: where things stand, what is recorded, and what counts.

In the spirit of dm_control's ``Task``, :class:`WipingTask` gathers what the paper's task is, so
that collection (teleoperation), evaluation (autonomous trials) and the reports use one
definition:

- the scene: a horizontal whiteboard at a height, a felt eraser with a handle on it (the
  geometry is :class:`vfil.robot.scene.SceneConfig`; the task places it);
- the start: the follower's (and leader's) start pose :data:`START_POSE_RAD` and the eraser's
  nominal place :data:`ERASER_XY_M`, each scattered by a seeded :class:`Placement`
  (:meth:`WipingTask.arrange`);
- the trace an autonomous trial records (:class:`TrialTrace`, written by
  :class:`TraceRecorder` from the simulator's ground truth);
- the success criterion (:meth:`WipingTask.measure`): grasp the eraser, keep it on the board
  (:class:`~vfil.tasks.measures.ContactCriterion`), wipe for long enough, on tempo or not;
- the frequency measure: the hand's motion along :data:`WIPING_AXIS`
  (:func:`~vfil.tasks.measures.wiping_frequency`), for trials and for demonstrations
  (:meth:`WipingTask.episode_frequency`), and the wiping loop of a demonstration that playback
  repeats (:meth:`WipingTask.wiping_loop_s`).

Success of an autonomous trial. The paper: a trial fails if the eraser loses contact with the
board at any time after the pressing phase. An autonomous run has no phase labels, so the
pressing phase is taken to end at the grasp: the first moment the follower's gripper is closed
(angle below ``grasp_angle_rad``) with its palm on the handle: over the handle's top face (within
``grasp_margin_m`` of its edges, anywhere along its length) and within ``grasp_distance_m`` of it
in height. Contact is judged by :class:`~vfil.tasks.measures.ContactCriterion` (force or lift
over a visible window, not a single simulator contact gap). A run also fails when it grasps too
late to wipe for ``required_wipe_s`` (a failure of its own kind, not a loss of contact), or never
wipes (the *eraser* carried back and forth, at least two strokes of ``min_stroke_m``). Beyond the
paper, a success is *on tempo* when its achieved frequency is within ``tempo_tolerance`` of the
label. Every trial that is not an on-tempo success carries one reason (:data:`FAILURE_REASONS`).
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from vfil.atomic import write_bytes_atomically
from vfil.data import Episode
from vfil.rig import RigConfig
from vfil.robot.crane_x7 import N_CONTROLLED
from vfil.robot.dynamics import Kinematics
from vfil.robot.sim import BilateralSim
from vfil.tasks.measures import (
    ContactCriterion,
    ContactResult,
    contact_kept,
    stroke_amplitude,
    wiping_frequency,
)

__all__ = [
    "BOARD_HEIGHT_RANGE_M",
    "ERASER_XY_M",
    "FAILURE_REASONS",
    "READABLE_TRACE_FORMATS",
    "REPLAY_RATE_HZ",
    "START_POSE_RAD",
    "TRACE_FORMAT",
    "TRACE_RATE_HZ",
    "WIPING_AXIS",
    "Arrangement",
    "Placement",
    "TraceRecorder",
    "TrialTrace",
    "WipingTask",
    "follower_hand_positions",
]

#: Start pose: hand pointing down, palm 27 cm above the floor, 25 cm in front (rad).
START_POSE_RAD: tuple[float, ...] = (0.0, -0.0104, -1.7048, 0.0, -1.4263, 0.0, 0.3)
#: Nominal eraser position on the board (m).
ERASER_XY_M: tuple[float, float] = (0.28, 0.0)
#: Board heights the scene, the start pose and the operator's press were built for (m); the
#: paper's are 0.10 and 0.15.
BOARD_HEIGHT_RANGE_M: tuple[float, float] = (0.05, 0.20)
#: The hand wipes along the world y axis.
WIPING_AXIS = 1
#: Rate of the trace's pose channels (Hz); contact channels are kept at the control rate.
TRACE_RATE_HZ = 100.0
REPLAY_RATE_HZ = 50.0
"""Rate (Hz) of the trace's full MuJoCo state (qpos), for replay: 36 states a stroke cycle at
1.4 Hz; a video at 25 frames per second takes every other one."""
TRACE_FORMAT = 5
"""Version of the trace file layout (2: normal force, felt gap, tilt and the label added;
3: the palm in the handle's frame, for the grasp test; 4: the world's qpos at REPLAY_RATE_HZ
and its MJCF, for replay — or, written by a branch that landed beside it, the safety
supervisor's events instead; 5: both). Formats 3 and 4 still load: what a file lacks (replay
states, supervisor events) loads as none."""
READABLE_TRACE_FORMATS = (3, 4, 5)
FAILURE_REASONS: tuple[str, ...] = (
    "model fault",
    "supervisor stop",
    "never grasped",
    "grasped too late",
    "lost contact",
    "did not wipe",
    "off tempo",
)
"""Why a trial is not an on-tempo success, in order of precedence (the first that applies).
"model fault": the model failed (non-finite output, an exception); "supervisor stop": the
safety supervisor stopped the run (:mod:`vfil.supervisor`). All but "off tempo" fail the
paper's criterion too; "off tempo" is a paper success whose achieved frequency is off the label
by more than the tolerance."""


@dataclass(frozen=True)
class Placement:
    """Seeded scatter of one scene: start pose (rad), eraser place (m) and yaw (rad), board height
    (m). ``None`` draws nothing (so the stream of draws, and every later draw, stays as it was)."""

    start_pose_std_rad: float
    eraser_xy_scatter_m: float
    eraser_yaw_scatter_rad: float | None = None
    board_height_jitter_m: float | None = None

    def __post_init__(self) -> None:
        for name in (
            "start_pose_std_rad",
            "eraser_xy_scatter_m",
            "eraser_yaw_scatter_rad",
            "board_height_jitter_m",
        ):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value >= 0):
                raise ValueError(f"Placement.{name}={value!r}: must be finite and >= 0")

    def still(self) -> Placement:
        """The same draws with every scatter zero: the nominal scene, the same seed stream."""
        zero = {
            name: (None if getattr(self, name) is None else 0.0)
            for name in ("eraser_yaw_scatter_rad", "board_height_jitter_m")
        }
        return replace(self, start_pose_std_rad=0.0, eraser_xy_scatter_m=0.0, **zero)


#: The scatter between teleoperated demonstrations.
DEMONSTRATION_PLACEMENT = Placement(0.02, 0.005, eraser_yaw_scatter_rad=0.03)
#: The scatter between autonomous trials.
TRIAL_PLACEMENT = Placement(0.01, 0.002, board_height_jitter_m=0.002)


@dataclass(frozen=True)
class Arrangement:
    """A scene as arranged for one episode: the rig to build and where the eraser was put (m)."""

    rig: RigConfig
    eraser_xy_m: tuple[float, float]


def follower_hand_positions(theta_rad: np.ndarray) -> np.ndarray:
    """Hand (palm centre) positions (m), (n, 3), of the CRANE-X7 at joint angles (rad),
    (n, 7), by forward kinematics in the arm's base frame."""
    kinematics = Kinematics()
    out = np.empty((len(theta_rad), 3))
    for k, theta in enumerate(theta_rad):
        out[k] = kinematics.tool_pose(theta)[0]
    return out


@dataclass(frozen=True)
class WipingTask:
    """The wiping task: start, eraser place, what is recorded and the success criterion."""

    start_pose_rad: tuple[float, ...] = START_POSE_RAD
    eraser_xy_m: tuple[float, float] = ERASER_XY_M
    wiping_axis: int = WIPING_AXIS
    grasp_angle_rad: float = 0.15
    grasp_distance_m: float = 0.012
    grasp_margin_m: float = 0.005
    wipe_settle_s: float = 1.0
    min_stroke_m: float = 0.01
    contact: ContactCriterion = field(default_factory=ContactCriterion)
    min_wipe_s: float = 10.0
    min_wipe_cycles: float = 2.0
    tempo_tolerance: float = 0.10

    def __post_init__(self) -> None:
        for name in ("min_wipe_s", "min_wipe_cycles", "tempo_tolerance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"WipingTask.{name}={value!r}: must be finite and >= 0")
        if len(self.start_pose_rad) != N_CONTROLLED:
            raise ValueError(f"WipingTask.start_pose_rad: expected {N_CONTROLLED} angles (rad)")

    # ------------------------------------------------------------------------- the scene

    def arrange(
        self,
        rig: RigConfig,
        board_height_m: float,
        placement: Placement,
        rng: np.random.Generator,
        include_leader: bool | None = None,
    ) -> Arrangement:
        """The rig of one episode: start pose, eraser place and yaw, board height and the
        simulator's seed, drawn from ``rng`` in that order (start, eraser, yaw, height, seed)."""
        start = np.asarray(self.start_pose_rad) + rng.normal(
            0.0, placement.start_pose_std_rad, N_CONTROLLED
        )
        start[-1] = self.start_pose_rad[-1]
        eraser = (
            np.asarray(self.eraser_xy_m) + rng.uniform(-1, 1, 2) * placement.eraser_xy_scatter_m
        )
        eraser_xy = (float(eraser[0]), float(eraser[1]))
        scene_changes: dict[str, Any] = {"eraser_start_xy_m": eraser_xy}
        if placement.eraser_yaw_scatter_rad is not None:
            scene_changes["eraser_yaw_rad"] = float(
                rng.uniform(-1, 1) * placement.eraser_yaw_scatter_rad
            )
        height = board_height_m
        if placement.board_height_jitter_m is not None:
            height = board_height_m + rng.uniform(-1, 1) * placement.board_height_jitter_m
        scene_changes["board_height_m"] = float(height)
        if include_leader is not None:
            scene_changes["include_leader"] = include_leader
        scene = replace(rig.sim.scene, **scene_changes)
        sim = replace(
            rig.sim,
            scene=scene,
            initial_angles_rad=tuple(float(v) for v in start),
            seed=int(rng.integers(2**31)),
        )
        return Arrangement(replace(rig, sim=sim), eraser_xy)

    # ------------------------------------------------------------------------- the verdict

    def required_wipe_s(self, f_label_hz: float) -> float:
        """Wiping time (s) a trial needs after its grasp: ``min_wipe_s``, and at least
        ``min_wipe_cycles`` periods of the commanded frequency (which rules at slow labels)."""
        return max(self.min_wipe_s, self.min_wipe_cycles / f_label_hz)

    def criterion_settings(self) -> dict[str, float]:
        """The numbers that decide a verdict, for results and reports."""
        return {
            "contact_min_normal_force_n": self.contact.min_normal_force_n,
            "contact_max_lift_m": self.contact.max_lift_m,
            "contact_window_s": self.contact.window_s,
            "min_wipe_s": self.min_wipe_s,
            "min_wipe_cycles": self.min_wipe_cycles,
            "tempo_tolerance": self.tempo_tolerance,
            "grasp_angle_rad": self.grasp_angle_rad,
            "grasp_distance_m": self.grasp_distance_m,
            "grasp_margin_m": self.grasp_margin_m,
            "min_stroke_m": self.min_stroke_m,
        }

    def measure(self, trace: TrialTrace) -> dict[str, object]:
        """Success, on-tempo success, the reason and the achieved frequency, recomputed from a
        trace (the tables and figures come from here)."""
        palm = trace.palm_on_handle_m
        half_x, half_y = trace.handle_half_size_m
        on_handle = (
            (np.abs(palm[:, 0]) <= half_x + self.grasp_margin_m)
            & (np.abs(palm[:, 1]) <= half_y + self.grasp_margin_m)
            & (np.abs(palm[:, 2]) < self.grasp_distance_m)
        )
        grasped_at = np.flatnonzero((trace.gripper_rad < self.grasp_angle_rad) & on_handle)
        out: dict[str, object] = {
            "grasped": bool(len(grasped_at)),
            "grasp_time_s": None,
            "wipe_time_s": None,
            "contact_kept": False,
            "first_loss_time_s": None,
            "longest_off_s": None,
            "wiped": False,
            "achieved_frequency_hz": None,
            "stroke_amplitude_m": None,
            "success": False,
            "on_tempo": False,
            "reason": "never grasped",
        }
        if not len(grasped_at):
            return out
        t_grasp = float(trace.time_s[grasped_at[0]])
        out["grasp_time_s"] = t_grasp
        wipe_time = trace.duration_s - t_grasp
        out["wipe_time_s"] = round(wipe_time, 6)
        rate = trace.control_rate_hz
        # Sample k of the 500 Hz channels is the world at (k + 1)·ts, as every trace sample.
        press_end = min(max(round(t_grasp * rate) - 1, 0), len(trace.contact) - 1)
        off = self.contact.off_board(trace.normal_force_n, trace.felt_gap_m)
        contact = contact_kept(off, rate, press_end, self.contact.window_s)
        out["contact_kept"] = contact.kept
        out["first_loss_time_s"] = (
            None if contact.first_loss_time_s is None else contact.first_loss_time_s + 1.0 / rate
        )
        out["longest_off_s"] = contact.longest_off_s
        window = trace.time_s >= t_grasp + self.wipe_settle_s
        y = trace.hand_position_m[window, self.wiping_axis]
        eraser_y = trace.handle_top_m[window, self.wiping_axis]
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
                and amplitude >= self.min_stroke_m
            )
        if wipe_time + 1e-9 < self.required_wipe_s(trace.f_label_hz):
            out["reason"] = "grasped too late"
        elif not contact.kept:
            out["reason"] = "lost contact"
        elif not out["wiped"]:
            out["reason"] = "did not wipe"
        else:
            out["success"] = True
            achieved = float(out["achieved_frequency_hz"])  # type: ignore[arg-type]
            error = abs(achieved / trace.f_label_hz - 1.0)
            out["on_tempo"] = error <= self.tempo_tolerance + 1e-12
            out["reason"] = None if out["on_tempo"] else "off tempo"
        return out

    # ------------------------------------------------------------------------- demonstrations

    def press_end_index(self, episode: Episode) -> int:
        """First sample after the pressing phase (where the success criterion starts to apply)."""
        phases = episode.meta.phases
        if "press" not in phases:
            raise ValueError("episode has no 'press' phase: the success criterion needs its end")
        return min(phases["press"][1], episode.n_samples - 1)

    def episode_contact(self, episode: Episode) -> ContactResult | None:
        """The contact criterion from the end of the press on: force and felt gap where the
        episode recorded them, else (an older recording) the contact flag over the same window;
        None for an episode recorded on real arms (no ground truth: the experimenter judges)."""
        criterion = self.contact
        gt = episode.ground_truth
        if gt is None:
            return None
        if gt.eraser_normal_force is not None and gt.felt_gap is not None:
            off = criterion.off_board(gt.eraser_normal_force, gt.felt_gap)
        else:
            off = ~gt.contact
        return contact_kept(
            off, episode.sample_rate_hz, self.press_end_index(episode), criterion.window_s
        )

    def episode_frequency(self, episode: Episode) -> float:
        """Achieved wiping frequency (Hz) from the follower hand's motion in the wiping phase."""
        if "wipe" not in episode.meta.phases:
            return math.nan
        phase = episode.phase("wipe")
        hand = self.episode_hand_position(episode, phase)[:, self.wiping_axis]
        return wiping_frequency(hand, episode.sample_rate_hz)

    def episode_hand_position(self, episode: Episode, rows: slice = slice(None)) -> np.ndarray:
        """The follower hand's (palm centre's) position (m), (n, 3), over ``rows``: the
        simulator's ground truth where the episode has it, else the forward kinematics of the
        follower's encoder angles in its base frame (the simulated follower's base is the world
        origin, so both agree there to the encoder's resolution)."""
        if episode.ground_truth is not None:
            return episode.ground_truth.hand_position[rows]
        return follower_hand_positions(episode.follower_theta[rows])

    def wiping_loop_s(self, episode: Episode) -> tuple[float, float]:
        """The stretch of a demonstration's wiping phase that playback repeats (recording s):
        from the second upward stroke of the leader's j1 to the last, a whole number of strokes."""
        if "wipe" not in episode.meta.phases:
            raise ValueError("the demonstration has no wipe phase to play back")
        wipe = episode.phase("wipe")
        j1 = episode.leader_theta[wipe, 0]
        centred = j1 - j1.mean()
        ups = np.flatnonzero((centred[:-1] < 0) & (centred[1:] >= 0)) + wipe.start
        if len(ups) < 3:
            raise ValueError("the demonstration has too few strokes to loop")
        rate = episode.sample_rate_hz
        return ups[1] / rate, ups[-1] / rate

    # ------------------------------------------------------------------------- trials

    def recorder(self, sim: BilateralSim, n_steps: int) -> TraceRecorder:
        """A recorder of the trace of an ``n_steps``-period autonomous trial on ``sim``."""
        return TraceRecorder(sim, n_steps)


@dataclass
class TrialTrace:
    """The compact trace of a trial: enough to recompute success and frequency."""

    time_s: np.ndarray  # (m,) at TRACE_RATE_HZ
    hand_position_m: np.ndarray  # (m, 3)
    handle_top_m: np.ndarray  # (m, 3) centre of the eraser handle's top face
    gripper_rad: np.ndarray  # (m,)
    contact: np.ndarray  # (n,) bool at the control rate: MuJoCo found an eraser–board contact
    control_rate_hz: float
    model_step_times_s: np.ndarray
    normal_force_n: np.ndarray  # (n,) eraser–board normal force at the control rate (N)
    felt_gap_m: np.ndarray  # (n,) the felt's lowest corner above the board at the control rate (m)
    tilt_rad: np.ndarray  # (m,) the eraser's tilt from vertical at TRACE_RATE_HZ (rad)
    palm_on_handle_m: np.ndarray  # (m, 3) the palm from the handle's top centre, eraser frame (m)
    handle_half_size_m: tuple[float, float]  # half the handle's top face, across and along (m)
    f_label_hz: float
    duration_s: float
    qpos: np.ndarray | None = None  # (r, nq) float32 MuJoCo qpos at replay_rate_hz (format 4)
    replay_rate_hz: float | None = None  # Hz; qpos row i is the world at (i·every + 1)·ts
    mjcf: str | None = None  # the trial world's MJCF, to rebuild the model for replay
    supervisor_events: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.int64))
    """(first control step, periods, kind index into ``vfil.supervisor.INTERVENTIONS``) per
    run of one kind of supervisor intervention (none in a format-3 or replay format-4 file)."""

    def save(self, path: Path) -> Path:
        """Writes the trace as a .npz of plain arrays (no pickle), atomically."""
        buffer = io.BytesIO()
        np.savez_compressed(
            buffer,
            time_s=self.time_s,
            hand_position_m=self.hand_position_m,
            handle_top_m=self.handle_top_m,
            gripper_rad=self.gripper_rad,
            contact_packed=np.packbits(self.contact),
            n_contact=np.array(len(self.contact)),
            control_rate_hz=np.array(self.control_rate_hz),
            model_step_times_s=self.model_step_times_s,
            normal_force_n=self.normal_force_n.astype(np.float32),
            felt_gap_m=self.felt_gap_m.astype(np.float32),
            tilt_rad=self.tilt_rad.astype(np.float32),
            palm_on_handle_m=self.palm_on_handle_m,
            handle_half_size_m=np.asarray(self.handle_half_size_m),
            f_label_hz=np.array(self.f_label_hz),
            duration_s=np.array(self.duration_s),
            supervisor_events=np.asarray(self.supervisor_events, np.int64).reshape(-1, 3),
            trace_format=np.array(TRACE_FORMAT),
            **self._replay_arrays(),
        )
        return write_bytes_atomically(path, buffer.getvalue())

    def _replay_arrays(self) -> dict[str, np.ndarray]:
        if self.qpos is None or self.mjcf is None or self.replay_rate_hz is None:
            return {}
        return {
            "qpos": np.asarray(self.qpos, dtype=np.float32),
            "replay_rate_hz": np.array(self.replay_rate_hz),
            "mjcf": np.frombuffer(self.mjcf.encode("utf-8"), dtype=np.uint8),
        }

    @classmethod
    def load(cls, path: Path) -> TrialTrace:
        """Reads a trace written by :meth:`save` (refusing pickled objects)."""
        with np.load(path, allow_pickle=False) as z:
            version = int(z["trace_format"]) if "trace_format" in z.files else 1
            if version not in READABLE_TRACE_FORMATS:
                raise ValueError(
                    f"{path}: trace format {version}, this vfil reads formats "
                    f"{', '.join(map(str, READABLE_TRACE_FORMATS))}; "
                    "re-run the evaluation that wrote it"
                )
            replay = "qpos" in z.files and "mjcf" in z.files
            events = (
                z["supervisor_events"].astype(np.int64).reshape(-1, 3)
                if "supervisor_events" in z.files
                else np.zeros((0, 3), np.int64)
            )
            n = int(z["n_contact"])
            return cls(
                time_s=z["time_s"],
                hand_position_m=z["hand_position_m"],
                handle_top_m=z["handle_top_m"],
                gripper_rad=z["gripper_rad"],
                contact=np.unpackbits(z["contact_packed"])[:n].astype(bool),
                control_rate_hz=float(z["control_rate_hz"]),
                model_step_times_s=z["model_step_times_s"],
                normal_force_n=z["normal_force_n"].astype(np.float64),
                felt_gap_m=z["felt_gap_m"].astype(np.float64),
                tilt_rad=z["tilt_rad"].astype(np.float64),
                palm_on_handle_m=z["palm_on_handle_m"],
                handle_half_size_m=tuple(float(v) for v in z["handle_half_size_m"]),
                f_label_hz=float(z["f_label_hz"]),
                duration_s=float(z["duration_s"]),
                qpos=z["qpos"] if replay else None,
                replay_rate_hz=float(z["replay_rate_hz"]) if replay else None,
                mjcf=z["mjcf"].tobytes().decode("utf-8") if replay else None,
                supervisor_events=events,
            )


class TraceRecorder:
    """Records a :class:`TrialTrace` from the simulator's ground truth, one call per period.

    Called after each control step ``k`` (a loop's ``on_step`` hook): everything recorded is the
    world at (k + 1)·ts. Contact channels at the control rate, poses at :data:`TRACE_RATE_HZ`.
    """

    def __init__(self, sim: BilateralSim, n_steps: int) -> None:
        self._sim = sim
        self._gt = sim.ground_truth
        self._period = sim.control_period_s
        self.n_steps = n = n_steps
        self._every = round(1.0 / (TRACE_RATE_HZ * self._period))
        self.contact = np.zeros(n, dtype=bool)
        self.force = np.zeros(n)
        self.gap = np.full(n, np.inf)
        self._m = m = n // self._every
        self.hand = np.zeros((m, 3))
        self.handle = np.zeros((m, 3))
        self.gripper = np.full(m, np.inf)
        self.tilt = np.zeros(m)
        self.palm = np.full((m, 3), np.inf)
        self._every_replay = round(1.0 / (REPLAY_RATE_HZ * self._period))
        self.qpos = np.zeros((n // self._every_replay, sim.model.nq), dtype=np.float32)

    def __call__(self, k: int, state: object = None, command: object = None) -> None:
        """Records the world after control step ``k``."""
        gt, follower, every = self._gt, self._sim.follower, self._every
        self.contact[k] = gt.eraser_board_contact()
        self.force[k] = gt.eraser_board_force()
        self.gap[k] = gt.eraser_felt_gap()
        if k % every == 0 and k // every < self._m:
            i = k // every
            self.hand[i] = gt.tool_position(follower)
            self.handle[i] = gt.eraser_handle_top()
            self.gripper[i] = gt.joint_angles(follower)[N_CONTROLLED - 1]
            self.tilt[i] = gt.eraser_tilt_rad()
            self.palm[i] = gt.palm_on_handle(follower)
        if k % self._every_replay == 0 and k // self._every_replay < len(self.qpos):
            self.qpos[k // self._every_replay] = self._sim.data.qpos

    def trace(
        self,
        model_step_control_steps: np.ndarray,
        f_label_hz: float,
        duration_s: float,
        steps_run: int | None = None,
        supervisor_events: list[tuple[int, int, int]] | np.ndarray | None = None,
    ) -> TrialTrace:
        """The recorded trace, with the control steps at which the model stepped;
        ``supervisor_events`` as :attr:`TrialTrace.supervisor_events` (none by default). A run
        that stopped early (a supervisor stop, a model fault) gives the trace of the
        ``steps_run`` periods that ran (all by default), its duration theirs: the rest was never
        recorded."""
        steps_run = self.n_steps if steps_run is None else steps_run
        period = self._period
        scene = self._sim.config.scene
        n, m = self.n_steps, self._m
        if steps_run < n:  # the samples recorded: control steps < steps_run
            n, m = steps_run, min(m, -(-steps_run // self._every))
            duration_s = min(duration_s, steps_run * period)
        return TrialTrace(
            time_s=(np.arange(m) * self._every + 1) * period,
            hand_position_m=self.hand[:m],
            handle_top_m=self.handle[:m],
            gripper_rad=self.gripper[:m],
            contact=self.contact[:n],
            control_rate_hz=1.0 / period,
            model_step_times_s=np.asarray(model_step_control_steps, dtype=float) * period,
            normal_force_n=self.force[:n],
            felt_gap_m=self.gap[:n],
            tilt_rad=self.tilt[:m],
            palm_on_handle_m=self.palm[:m],
            handle_half_size_m=(
                scene.eraser_handle_size_m[0] / 2,
                scene.eraser_handle_size_m[1] / 2,
            ),
            f_label_hz=f_label_hz,
            duration_s=duration_s,
            qpos=self.qpos[: -(-steps_run // self._every_replay)],  # the rows that were run
            replay_rate_hz=1.0 / (self._every_replay * period),
            mjcf=self._sim.mjcf,
            supervisor_events=np.asarray(
                [] if supervisor_events is None else supervisor_events, np.int64
            ).reshape(-1, 3),
        )
