"""The safety supervisor: the last check between any leader source and the follower's controller.

Every control period (500 Hz) the supervisor sees the follower's observed state and the
command its leader source (a model, a playback, a human leader) asks for, before the 4-channel
controller turns it into torque. It checks, per joint and vectorised over joints:

* the follower's own envelope: its angle within the joint range widened by
  ``follower_range_margin_rad``, its speed within ``follower_velocity_stop_rad_s`` — outside it
  something is already wrong, so the run **stops** (the servo's position hold);
* the command's envelope: θ inside the joint range (the gripper's may lie up to
  ``command_range_allowance_rad`` past its closing stop: a gripper closed on the handle is
  commanded past it, to squeeze), |ω| within the servo's no-load speed, |τ|
  within the servo's torque limit, and |θ_cmd − θ_follower| within ``max_relative_target_rad``
  (the command-jump limit, as LeRobot's ``max_relative_target``) — a command outside it is not
  passed on: the follower **holds the last safe command**'s position (its θ, at rest, with no
  force reference: ω = τ = 0) from this very period on — a force held in free space would
  drive the arm on;
* the model's deadline: a period whose model result came late (or a real-time period that
  overran) also holds the last safe command.

A hold that lasts ``max_hold_periods`` periods in a row, ``max_deadline_misses`` deadline
misses in a row, or a non-finite command stop the run (:class:`SupervisorStop`). Every period
of intervention is counted by kind and logged as run-length events (first control step,
periods, kind) for the trace. With every check passing the command goes through untouched (the
same object), so a run the supervisor never touches is bit-identical to one without it.

Limits come from the robot's public numbers (``shared/reference/crane_x7.md``): joint ranges
§2 (ROS 2 limits), no-load speeds §3 (46 rpm at 12 V for the XM430-W350, 30 rpm for the
XM540-W270 on j2), torque limits as the simulated servos' (80 % of stall at 12 V, §4.2), the
follower's speed stop from RT's bilateral code's safety stop (§4.2).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vfil import jit
from vfil.control.joint import JointState
from vfil.jit import njit
from vfil.robot.crane_x7 import CONTROLLED_JOINTS, ArmParameters

#: Kinds of intervention, in the order the slow path tests them (the first that applies names
#: a period). Their index is the code stored in traces.
INTERVENTIONS: tuple[str, ...] = (
    "non-finite command",
    "follower out of range",
    "follower too fast",
    "command out of range",
    "command jump",
    "command too fast",
    "command torque",
    "deadline",
    "exception",
    "interrupt",
)
#: Rows of the supervisor's checked block: which quantity each row holds.
_ROWS = ("follower θ", "follower ω", "command θ", "command ω", "command τ", "command − follower θ")
#: The check row behind each envelope intervention (index into INTERVENTIONS).
_ROW_KIND = (1, 2, 3, 5, 6, 4)
#: Kinds that stop the run at once.
_STOPPING = frozenset({0, 1, 2, 8, 9})

XM430_NO_LOAD_SPEED_RAD_S = 46.0 * 2.0 * np.pi / 60.0  # 46 rpm at 12 V (reference §3)
XM540_NO_LOAD_SPEED_RAD_S = 30.0 * 2.0 * np.pi / 60.0  # 30 rpm at 12 V (reference §3)
#: RT's bilateral code's safety stop |ω| (rad/s) for j1 j2 j4 j5 j6 j7 hand (reference §4.2).
SAFETY_STOP_SPEED_RAD_S: tuple[float, ...] = (6.0, 6.0, 6.0, 8.0, 8.0, 20.0, 20.0)
#: Command allowance past the range per joint (rad): the gripper's squeeze only.
GRIPPER_SQUEEZE_ALLOWANCE_RAD: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.2)


class SupervisorStop(RuntimeError):
    """The supervisor stopped the run; the follower is to take its servo's position hold."""

    def __init__(self, kind: str, control_step: int, detail: str) -> None:
        super().__init__(f"supervisor stop ({kind}) at control step {control_step}: {detail}")
        self.kind = kind
        self.control_step = control_step


def _tuple(values: np.ndarray) -> tuple[float, ...]:
    return tuple(float(v) for v in values)


def _no_load_speeds(arm: ArmParameters) -> tuple[float, ...]:
    return tuple(
        XM540_NO_LOAD_SPEED_RAD_S if s.name.startswith("XM540") else XM430_NO_LOAD_SPEED_RAD_S
        for s in arm.servos
    )


@dataclass(frozen=True)
class SupervisorConfig:
    """The supervisor's limits, one value per controlled joint (rad, rad/s, N·m, periods).

    The defaults are the simulated CRANE-X7's public numbers (see the module docstring).
    """

    joint_lower_rad: tuple[float, ...] = _tuple(ArmParameters().joint_ranges_rad[:, 0])
    joint_upper_rad: tuple[float, ...] = _tuple(ArmParameters().joint_ranges_rad[:, 1])
    command_velocity_limit_rad_s: tuple[float, ...] = _no_load_speeds(ArmParameters())
    command_torque_limit_nm: tuple[float, ...] = _tuple(ArmParameters().torque_limits_nm)
    follower_velocity_stop_rad_s: tuple[float, ...] = SAFETY_STOP_SPEED_RAD_S
    command_range_allowance_rad: tuple[float, ...] = GRIPPER_SQUEEZE_ALLOWANCE_RAD
    """How far past its range (both ends) a joint's *command* may lie (rad): 0 for the arm;
    for the gripper the squeeze of a grasp (trained models command it to −0.15 rad, 0.065 past
    the −0.087 stop, when closed on the handle)."""
    follower_range_margin_rad: float = 0.05
    """How far past its range the *observed* follower may be before the run stops (rad)."""
    max_relative_target_rad: float = 0.5
    """Largest |θ_cmd − θ_follower| passed on (rad): the command-jump limit."""
    max_hold_periods: int = 250
    """Control periods of holding in a row (0.5 s at 500 Hz) after which the run stops."""
    max_deadline_misses: int = 10
    """Deadline misses in a row (20 ms at 500 Hz) after which the run stops."""
    enabled: bool = True

    def __post_init__(self) -> None:
        n = len(CONTROLLED_JOINTS)
        for name in (
            "joint_lower_rad",
            "joint_upper_rad",
            "command_velocity_limit_rad_s",
            "command_torque_limit_nm",
            "follower_velocity_stop_rad_s",
            "command_range_allowance_rad",
        ):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != (n,) or not np.isfinite(value).all():
                raise ValueError(f"SupervisorConfig.{name}: expected {n} finite values")
        lower, upper = np.asarray(self.joint_lower_rad), np.asarray(self.joint_upper_rad)
        if not (lower < upper).all():
            raise ValueError("SupervisorConfig: every joint_lower_rad must be < joint_upper_rad")
        for name in (
            "command_velocity_limit_rad_s",
            "command_torque_limit_nm",
            "follower_velocity_stop_rad_s",
        ):
            if not (np.asarray(getattr(self, name)) > 0).all():
                raise ValueError(f"SupervisorConfig.{name}: every value must be > 0")
        if not (np.asarray(self.command_range_allowance_rad) >= 0).all():
            raise ValueError(
                "SupervisorConfig.command_range_allowance_rad: every value must be >= 0"
            )
        for name in ("follower_range_margin_rad", "max_relative_target_rad"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"SupervisorConfig.{name}={value!r}: must be finite and >= 0")
        for name in ("max_hold_periods", "max_deadline_misses"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"SupervisorConfig.{name}={value!r}: must be an integer >= 1")

    @classmethod
    def preset(cls, name: str) -> SupervisorConfig:
        """``paper`` / ``quick`` / ``smoke``: the same limits (safety does not scale with
        budget); ``off`` disables every check (for ablations and the comparison benchmark)."""
        if name in ("paper", "quick", "smoke"):
            return cls()
        if name == "off":
            return cls(enabled=False)
        raise ValueError(f"supervisor preset {name!r}: expected paper, quick, smoke or off")

    def to_dict(self) -> dict[str, object]:
        """JSON-able limits, for results."""
        return dict(self.__dict__)


@dataclass
class SupervisorReport:
    """What the supervisor did in one run: periods of intervention per kind, and why it stopped."""

    counts: dict[str, int] = field(default_factory=dict)
    events: list[tuple[int, int, int]] = field(default_factory=list)
    """(first control step, periods, kind index) per run of one kind of intervention."""
    stopped: str | None = None
    first_intervention_step: int | None = None

    @property
    def interventions(self) -> int:
        """Periods in which the supervisor replaced the command or stopped the run."""
        return sum(self.counts.values())

    def to_dict(self, control_period_s: float) -> dict[str, object]:
        """JSON-able summary (times in s)."""
        first = self.first_intervention_step
        return {
            "interventions": self.interventions,
            "counts": dict(self.counts),
            "stopped": self.stopped,
            "first_intervention_s": None if first is None else round(first * control_period_s, 6),
            "events": len(self.events),
        }


@njit(cache=True, nogil=True)
def _envelope(
    follower_theta: np.ndarray,
    follower_omega: np.ndarray,
    command_theta: np.ndarray,
    command_omega: np.ndarray,
    command_tau: np.ndarray,
    centre: np.ndarray,
    half_width: np.ndarray,
    block: np.ndarray,
    deviation: np.ndarray,
) -> float:
    """:meth:`Supervisor.check`'s NumPy block in one compiled pass (the same operations): fills
    the checked (6, n) block and its deviation |X − centre| − half_width, returns the largest
    deviation (NaN if any is NaN, as ``np.maximum.reduce``)."""
    n = block.shape[1]
    worst = -np.inf
    for j in range(n):
        block[0, j] = follower_theta[j]
        block[1, j] = follower_omega[j]
        block[2, j] = command_theta[j]
        block[3, j] = command_omega[j]
        block[4, j] = command_tau[j]
        block[5, j] = command_theta[j] - follower_theta[j]
    for r in range(6):
        for j in range(n):
            d = abs(block[r, j] - centre[r, j]) - half_width[r, j]
            deviation[r, j] = d
            if d != d or worst != worst:
                worst = np.nan
            elif d > worst:
                worst = d
    return worst


class Supervisor:
    """Checks every period's command against the limits of :class:`SupervisorConfig`."""

    def __init__(self, config: SupervisorConfig | None = None) -> None:
        self.config = config or SupervisorConfig()
        c = self.config
        n = len(CONTROLLED_JOINTS)
        lower, upper = np.asarray(c.joint_lower_rad), np.asarray(c.joint_upper_rad)
        mid, half = 0.5 * (lower + upper), 0.5 * (upper - lower)
        zero = np.zeros(n)
        # Row r of the checked block passes when |X[r] − centre[r]| <= half_width[r].
        self._centre = np.stack([mid, zero, mid, zero, zero, zero])
        self._half_width = np.stack(
            [
                half + c.follower_range_margin_rad,
                np.asarray(c.follower_velocity_stop_rad_s, dtype=float),
                half + np.asarray(c.command_range_allowance_rad, dtype=float),
                np.asarray(c.command_velocity_limit_rad_s, dtype=float),
                np.asarray(c.command_torque_limit_nm, dtype=float),
                np.full(n, c.max_relative_target_rad),
            ]
        )
        # Two blocks: the one that passed last holds the last safe command (rows 2–4).
        self._blocks = [np.zeros((6, n)), np.zeros((6, n))]
        self._next = 0
        self._safe = self._blocks[1]
        self._deviation = np.zeros((6, n))
        self._held = JointState(np.zeros(n), np.zeros(n), np.zeros(n))
        self._enabled = c.enabled
        self.report = SupervisorReport()
        self._hold_streak = 0
        self._miss_streak = 0
        self._last_kind = -1
        self._last_step = -2

    def start(self, follower: JointState) -> None:
        """A new run: the last safe command is to hold the follower where it is, at rest."""
        safe = self._safe
        safe[2] = follower.theta
        safe[3] = 0.0
        safe[4] = 0.0
        self.report = SupervisorReport()
        self._hold_streak = 0
        self._miss_streak = 0
        self._last_kind = -1
        self._last_step = -2

    @property
    def held_command(self) -> JointState:
        """The command the follower holds while the supervisor intervenes (θ, ω = τ = 0)."""
        return self._held

    def check(
        self, control_step: int, follower: JointState, command: JointState, missed: bool = False
    ) -> JointState:
        """``command`` itself when it is safe, else the held last safe command.

        ``missed``: this period's model result came late (a deadline miss). Raises
        :class:`SupervisorStop` when the run must stop.
        """
        if not self._enabled:
            return command
        block = self._blocks[self._next]
        if jit.ENABLED:
            worst = _envelope(
                follower.theta,
                follower.omega,
                command.theta,
                command.omega,
                command.tau,
                self._centre,
                self._half_width,
                block,
                self._deviation,
            )
        else:
            block[0] = follower.theta
            block[1] = follower.omega
            block[2] = command.theta
            block[3] = command.omega
            block[4] = command.tau
            np.subtract(block[2], block[0], out=block[5])
            d = self._deviation
            np.subtract(block, self._centre, out=d)
            np.abs(d, out=d)
            d -= self._half_width
            worst = np.maximum.reduce(d, axis=None)
        if worst <= 0.0 and not missed:  # NaN fails the comparison, as it must
            self._next ^= 1
            self._safe = block
            self._hold_streak = 0
            self._miss_streak = 0
            return command
        return self._intervene(control_step, block, missed, bool(worst <= 0.0))

    def _intervene(
        self, control_step: int, block: np.ndarray, missed: bool, in_envelope: bool
    ) -> JointState:
        c = self.config
        self._miss_streak = self._miss_streak + 1 if missed else 0
        if in_envelope:
            kind = 7
        else:
            if not np.isfinite(block[2:5]).all():
                kind = 0
            else:
                bad = (self._deviation > 0) | ~np.isfinite(self._deviation)
                row = int(np.flatnonzero(bad.any(axis=1))[0])
                kind = _ROW_KIND[row]
        self._hold_streak += 1
        self.record(control_step, kind)
        detail = self._detail(kind, block)
        if kind in _STOPPING:
            self._stop(kind, control_step, detail)
        if self._miss_streak >= c.max_deadline_misses:
            self._stop(kind, control_step, f"{self._miss_streak} deadline misses in a row")
        if self._hold_streak >= c.max_hold_periods:
            self._stop(kind, control_step, f"held {self._hold_streak} periods in a row: {detail}")
        safe = self._safe
        np.copyto(self._held.theta, safe[2])
        return self._held

    def _detail(self, kind: int, block: np.ndarray) -> str:
        """Which joints broke which limit, with the values (for the failure message)."""
        if kind in (0, 7):
            return INTERVENTIONS[kind]
        row = _ROW_KIND.index(kind)
        joints = np.flatnonzero(self._deviation[row] > 0)
        parts = [
            f"{CONTROLLED_JOINTS[j]} {block[row, j]:.4g} (allowed "
            f"{self._centre[row, j] - self._half_width[row, j]:.4g}.."
            f"{self._centre[row, j] + self._half_width[row, j]:.4g})"
            for j in joints
        ]
        return f"{_ROWS[row]}: " + ", ".join(parts)

    def _stop(self, kind: int, control_step: int, detail: str) -> None:
        self.report.stopped = INTERVENTIONS[kind]
        raise SupervisorStop(INTERVENTIONS[kind], control_step, detail)

    def record(self, control_step: int, kind: int) -> None:
        """Counts one period of intervention of ``kind`` (an index into INTERVENTIONS)."""
        report = self.report
        name = INTERVENTIONS[kind]
        report.counts[name] = report.counts.get(name, 0) + 1
        if report.first_intervention_step is None:
            report.first_intervention_step = control_step
        if kind == self._last_kind and control_step == self._last_step + 1 and report.events:
            first, periods, _ = report.events[-1]
            report.events[-1] = (first, periods + 1, kind)
        else:
            report.events.append((control_step, 1, kind))
        self._last_kind = kind
        self._last_step = control_step

    def fault(self, control_step: int, kind: str) -> None:
        """Records an exception or an interrupt that ended the run (the loop holds the arm)."""
        index = INTERVENTIONS.index(kind)
        self.record(control_step, index)
        if self.report.stopped is None:
            self.report.stopped = kind

    def event_arrays(self) -> dict[str, np.ndarray]:
        """The event log as plain arrays (for the trial trace)."""
        events = np.asarray(self.report.events, dtype=np.int64).reshape(-1, 3)
        return {
            "supervisor_event_step": events[:, 0],
            "supervisor_event_periods": events[:, 1],
            "supervisor_event_kind": events[:, 2],
        }
