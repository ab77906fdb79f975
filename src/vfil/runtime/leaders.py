"""Sources of the follower's "leader" state in autonomous operation: a learned model, or playback.

The follower's 4-channel controller is the same code as in teleoperation; only where its leader
state comes from changes. :class:`ModelLeader` is Algorithm 2's time-wise denormalization: the
model steps on the scheduler's clock, gets the follower's response with ω × f0/f and the label
f, and its predicted leader state becomes the command at the *next* model step with ω × f/f0;
between model steps the command is held. :class:`PlaybackLeader` replays a recorded leader
trajectory with its time axis scaled by f/f0 — what a lab would try first for variable speed.
"""

from __future__ import annotations

import math
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np

from vfil.control.joint import JointState
from vfil.runtime.scheduler import (
    BASE_FREQUENCY_HZ,
    CONTROL_PERIOD_S,
    MODEL_RATE_HZ,
    ModelStepScheduler,
)

Method = Literal["vfil", "cfil"]
N_JOINTS = 7


class Policy(Protocol):
    """A model that maps the follower's state and the label (22,) to the next states (42,)."""

    def reset(self) -> None:
        """Forgets the recurrent state."""

    def step(self, x: np.ndarray) -> np.ndarray:
        """One model step: input (22,) in physical units, output (42,) in physical units."""


class PolicyError(RuntimeError):
    """The model refused its input or produced a non-finite output."""


class LeaderSource(Protocol):
    """What the runtime asks once per control step for the follower's reference state."""

    def start(self, follower: JointState) -> None:
        """Prepares for a trial that starts with the follower in ``follower``."""

    def command(self, control_step: int, follower: JointState) -> JointState:
        """The leader state the follower tracks during this control step."""

    def close(self) -> None:
        """Releases threads or other resources."""


def _hold(follower: JointState) -> JointState:
    """Hold the present angles, at rest, with no force: the command before the model's first."""
    theta = np.array(follower.theta, dtype=float).reshape(-1)
    return JointState(theta, np.zeros_like(theta), np.zeros_like(theta))


@dataclass
class ModelLeader:
    """Algorithm 2 with a learned F2FL model as the leader (VFIL or CFIL timing)."""

    policy: Policy
    method: Method
    frequency_hz: float
    base_frequency_hz: float = BASE_FREQUENCY_HZ
    model_rate_hz: float = MODEL_RATE_HZ
    control_period_s: float = CONTROL_PERIOD_S
    threaded: bool = False
    model_step_control_steps: list[int] = field(default_factory=list, init=False)
    late_model_steps: int = field(default=0, init=False)

    def __post_init__(self) -> None:
        if self.method not in ("vfil", "cfil"):
            raise ValueError(f"method={self.method!r}: expected 'vfil' or 'cfil'")
        if not (self.frequency_hz > 0 and math.isfinite(self.frequency_hz)):
            raise ValueError(
                f"frequency_hz={self.frequency_hz!r}: the commanded frequency must be > 0"
            )
        if self.method == "vfil":
            self.scheduler = ModelStepScheduler.vfil(
                self.frequency_hz,
                base_frequency_hz=self.base_frequency_hz,
                model_rate_hz=self.model_rate_hz,
                control_period_s=self.control_period_s,
            )
            # Denormalization: the model lives in time where the motion runs at f0.
            self.velocity_to_model = self.base_frequency_hz / self.frequency_hz
        else:
            self.scheduler = ModelStepScheduler.cfil(
                model_rate_hz=self.model_rate_hz, control_period_s=self.control_period_s
            )
            self.velocity_to_model = 1.0
        self.velocity_from_model = 1.0 / self.velocity_to_model
        self._input = np.empty(3 * N_JOINTS + 1)
        self._executor: ThreadPoolExecutor | None = None
        self._pending: np.ndarray | Future | None = None
        self._current: JointState | None = None

    @property
    def model_period_s(self) -> float:
        """Mean period between model steps (s)."""
        return self.scheduler.model_period_s

    def start(self, follower: JointState) -> None:
        """Resets the model and the clock; the follower holds still until the first output."""
        self.policy.reset()
        self.scheduler.reset()
        self.model_step_control_steps = []
        self.late_model_steps = 0
        self._pending = None
        self._current = _hold(follower)
        if self.threaded and self._executor is None:
            self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="vfil-model")

    def encode(self, follower: JointState) -> np.ndarray:
        """Model input: follower θ, ω × f0/f, τ and the label f (22,)."""
        x = self._input
        x[0:7] = follower.theta
        np.multiply(follower.omega, self.velocity_to_model, out=x[7:14])
        x[14:21] = follower.tau
        x[21] = self.frequency_hz
        return x.copy()

    def decode(self, y: np.ndarray) -> JointState:
        """Command from the model output: the predicted leader θ, ω × f/f0, τ."""
        y = np.asarray(y, dtype=float)
        if y.shape != (6 * N_JOINTS,):
            raise PolicyError(f"model output has shape {y.shape}, expected (42,)")
        if not np.isfinite(y).all():
            raise PolicyError(f"model output is not finite: {y.tolist()}")
        return JointState(y[21:28].copy(), y[28:35] * self.velocity_from_model, y[35:42].copy())

    def _step_policy(self, x: np.ndarray) -> np.ndarray:
        try:
            y = self.policy.step(x)
        except ValueError as exc:  # StepPolicy refuses non-finite inputs/outputs this way
            raise PolicyError(str(exc)) from exc
        prepare = getattr(self.policy, "prepare", None)
        if prepare is not None:
            # Precompute the recurrent half of the next step now, while the command is held, so
            # that the next step's latency is only the input half (see vfil.model.step).
            prepare()
        return y

    def _collect(self) -> np.ndarray | None:
        pending = self._pending
        if isinstance(pending, Future):
            if not pending.done():
                self.late_model_steps += 1  # the model overran its whole period: wait for it
            return pending.result()
        return pending

    def command(self, control_step: int, follower: JointState) -> JointState:
        """At a model step: apply the previous output, send the present response. Else hold."""
        event = self.scheduler.tick_event()
        if event is not None:
            previous = self._collect()
            if previous is not None:
                self._current = self.decode(previous)
            x = self.encode(follower)
            self.model_step_control_steps.append(control_step)
            if self._executor is not None:
                self._pending = self._executor.submit(self._step_policy, x)
            else:
                self._pending = self._step_policy(x)
        assert self._current is not None, "start() must be called before command()"
        return self._current

    def close(self) -> None:
        """Stops the model thread, if any."""
        if self._executor is not None:
            self._executor.shutdown(wait=True)
            self._executor = None


@dataclass
class PlaybackLeader:
    """Replays a recorded leader trajectory (500 Hz) with its time axis scaled by f/f0.

    Past the end of the recording the wiping segment ``loop_s`` (s of recording time, from one
    stroke to a later stroke at the same phase) repeats, so the motion goes on for the trial.
    """

    theta: np.ndarray
    omega: np.ndarray
    tau: np.ndarray
    sample_rate_hz: float
    frequency_hz: float
    base_frequency_hz: float = BASE_FREQUENCY_HZ
    control_period_s: float = CONTROL_PERIOD_S
    loop_s: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        for name in ("theta", "omega", "tau"):
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.ndim != 2 or arr.shape[1] != N_JOINTS or not np.isfinite(arr).all():
                raise ValueError(f"playback {name}: expected finite (n, {N_JOINTS}) array")
            setattr(self, name, arr)
        if not (self.frequency_hz > 0 and math.isfinite(self.frequency_hz)):
            raise ValueError(f"frequency_hz={self.frequency_hz!r}: must be > 0")
        if not (self.sample_rate_hz > 0 and math.isfinite(self.sample_rate_hz)):
            raise ValueError(f"sample_rate_hz={self.sample_rate_hz!r}: must be > 0")
        if len(self.theta) < 2 or not (len(self.theta) == len(self.omega) == len(self.tau)):
            raise ValueError("playback needs at least 2 samples, the same number per channel")
        self.speed = self.frequency_hz / self.base_frequency_hz
        n = len(self.theta)
        self._duration_s = (n - 1) / self.sample_rate_hz
        if self.loop_s is not None:
            start, stop = self.loop_s
            if not 0 <= start < stop <= self._duration_s:
                raise ValueError(f"loop_s={self.loop_s}: must lie inside the recording")

    def start(self, follower: JointState) -> None:
        """Nothing to prepare: playback is open loop."""

    def _recording_time(self, t_s: float) -> float:
        tau = t_s * self.speed
        if tau <= self._duration_s or self.loop_s is None:
            return min(tau, self._duration_s)
        start, stop = self.loop_s
        return start + (tau - stop) % (stop - start) if tau > stop else tau

    def command(self, control_step: int, follower: JointState) -> JointState:
        """The recorded leader state at recording time t·f/f0, ω scaled by f/f0."""
        u = self._recording_time(control_step * self.control_period_s) * self.sample_rate_hz
        i = min(int(u), len(self.theta) - 2)
        w = u - i

        def lerp(a: np.ndarray) -> np.ndarray:
            return (1 - w) * a[i] + w * a[i + 1]

        return JointState(lerp(self.theta), lerp(self.omega) * self.speed, lerp(self.tau))

    def close(self) -> None:
        """Nothing to release."""
