"""Sources of the follower's "leader" state in autonomous operation: a learned model, or playback.

The follower's 4-channel controller is the same code as in teleoperation; only where its leader
state comes from changes. :class:`ModelLeader` is Algorithm 2's time-wise denormalization: the
model steps on the scheduler's clock, gets the follower's response with ω × f0/f and the label
f, and its predicted leader state is the command at the *next* model step with ω × f/f0;
between model steps the command is held there (the paper's ``hold``), ramped to it (``ramp``,
the default) or ramped along its extrapolation (``predictive``), with a lead
(:mod:`vfil.runtime.interpolation`). It also scores the model's own
prediction of the follower (outputs 0–20) against the follower measured at the next model step.
:class:`PlaybackLeader` replays a recorded leader trajectory with its time axis scaled by f/f0 —
what a lab would try first for variable speed.
"""

from __future__ import annotations

import math
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from vfil.channels import (
    ARM_BLOCK,
    INPUT_FOLLOWER,
    INPUT_LABEL,
    INPUT_SIZE,
    LEADER_OMEGA,
    LEADER_TAU,
    LEADER_THETA,
    N_JOINTS,
    OMEGA,
    OUTPUT_FOLLOWER,
    OUTPUT_SIZE,
    TAU,
    THETA,
)
from vfil.control.joint import JointState
from vfil.runtime.interpolation import (
    DEFAULT_INTERPOLATION,
    DEFAULT_VELOCITY_REFERENCE,
    INTERPOLATIONS,
    VELOCITY_REFERENCES,
)
from vfil.runtime.kernels import offset_guard, offset_guard_release
from vfil.runtime.model_process import ModelProcess, ModelProcessError
from vfil.runtime.scheduler import ModelStepScheduler
from vfil.runtime.tempo import (
    DEFAULT_TEMPO_HYSTERESIS_RAD,
    DEFAULT_TEMPO_JOINT,
    DEFAULT_TEMPO_LIMIT,
    TempoServo,
)
from vfil.timebase import (
    BASE_FREQUENCY_HZ,
    CONTROL_PERIOD_S,
    MODEL_RATE_HZ,
    Method,
    check_method,
    model_period_s,
)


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


LEAD_LIMIT_S = 0.1
"""Bound of an adapted lead (s), either way: a safety rail, never reached by the measured lags."""
MOVING_OMEGA_SQ = 1e-2
"""Σω² (rad²/s²) below which the follower counts as still and its lag is not estimated."""


def follower_lag_s(theta_error: np.ndarray, omega: np.ndarray) -> float | None:
    """How far (s) the follower trails a prediction of it along its velocity: the δ that best
    explains θ_measured − θ_predicted ≈ −δ·ω in least squares over the joints (rad, rad/s);
    positive when it is behind, None while it is still. A static offset, such as a press
    against the board, averages out as ω changes sign over the strokes."""
    weight = float(np.dot(omega, omega))
    if not weight >= MOVING_OMEGA_SQ:  # also refuses NaN
        return None
    return -float(np.dot(theta_error, omega)) / weight


def _hold(follower: JointState) -> JointState:
    """Hold the present angles, at rest, with no force: the command before the model's first."""
    theta = np.array(follower.theta, dtype=float).reshape(-1)
    return JointState(theta, np.zeros_like(theta), np.zeros_like(theta))


@dataclass
class ModelLeader:
    """Algorithm 2 with a learned F2FL model as the leader (VFIL or CFIL timing)."""

    policy: Policy
    method: Method
    f_label_hz: float
    base_frequency_hz: float = BASE_FREQUENCY_HZ
    model_rate_hz: float = MODEL_RATE_HZ
    control_period_s: float = CONTROL_PERIOD_S
    threaded: bool = False
    interpolation: str = DEFAULT_INTERPOLATION
    lead_s: float = 0.0
    velocity_reference: str = DEFAULT_VELOCITY_REFERENCE
    wait_for_model: bool = True
    """``ramp`` on a model thread: True waits for output j at control step k_j + 1 (the same
    commands whatever the timing); False holds P_{j-1} for as many control steps as the model
    is late and joins the ramp where it then is (no overrun short of a whole model period,
    for real-time use)."""
    average_observations: bool = False
    """Feed the model the follower's ω and τ averaged over the control steps since its last
    step (one model period), as the training data were (``NormalizationConfig``)."""
    label_range_hz: tuple[float, float] | None = None
    """(lowest, highest) label the model's label input is clipped to (Hz); None feeds the
    commanded f. The clock, the velocity scaling and the lead use f either way."""
    model_process: bool = False
    """Step the model in its own forked process (:mod:`vfil.runtime.model_process`), on another
    core and outside the interpreter lock: the same outputs as inline, off the loop's path
    where the interpolation leaves it a model period (``hold``, ``predictive``)."""
    adapt_lead: float = 0.0
    """0: the lead stays ``lead_s``. P > 0: starting from ``lead_s``, adjust it each model step
    by how far the follower trails the model's own prediction of it along its velocity
    (:func:`follower_lag_s`), integrating the difference over about P motion periods of
    normalized time."""
    tempo_gain: float = 0.0
    """0: the clock runs at f (the paper). 0 < gain <= 1 (VFIL only): the tempo servo
    (:mod:`vfil.runtime.tempo`) scales the rate of normalized time by each stroke period the
    follower achieves on joint ``tempo_joint``."""
    tempo_joint: int = DEFAULT_TEMPO_JOINT
    tempo_hysteresis_rad: float = DEFAULT_TEMPO_HYSTERESIS_RAD
    tempo_limit: float = DEFAULT_TEMPO_LIMIT
    """The tempo servo's clock gain stays within [1/limit, limit]."""
    tempo_first_gain: float | None = None
    """The tempo servo's gain on its first accepted period (None: ``tempo_gain``)."""
    offset_limit_rad: np.ndarray | None = None
    """None: the command is the model's. A (7,) bound (rad): the commanded θ is kept within it
    of the follower's measured θ, joint by joint (the leader–follower offsets the
    demonstrations had, scaled; :func:`vfil.eval.protocol.demonstrated_offset_rad`)."""
    guard_release_s: float = 0.0
    """0: the bound holds. T >= one control period (s): a joint whose command was beyond its
    full bound for more than half of about the last T seconds gets a narrower bound, down to
    10 % when always (:func:`vfil.runtime.kernels.offset_guard_release`): a stall, the command
    pushing on against a follower that has turned, gives way. Needs ``offset_limit_rad``."""
    release_until_stroke: bool = False
    """With ``guard_release_s``: False releases throughout the trial; True only until the tempo
    servo's first turning point (the approach and the grasp), then the bound holds. Needs the
    tempo servo."""
    model_step_control_steps: list[int] = field(default_factory=list, init=False)
    late_model_steps: int = field(default=0, init=False)
    deferred_model_steps: int = field(default=0, init=False)

    def __post_init__(self) -> None:
        check_method(self.method)
        if self.threaded and self.model_process:
            raise ValueError("threaded and model_process: choose one place for the model to run")
        if self.interpolation not in INTERPOLATIONS:
            raise ValueError(
                f"interpolation={self.interpolation!r}: expected one of {', '.join(INTERPOLATIONS)}"
            )
        if self.velocity_reference not in VELOCITY_REFERENCES:
            raise ValueError(
                f"velocity_reference={self.velocity_reference!r}: expected one of "
                f"{', '.join(VELOCITY_REFERENCES)}"
            )
        if not math.isfinite(self.lead_s):
            raise ValueError(f"lead_s={self.lead_s!r}: the lead must be a finite time (s)")
        if not (self.adapt_lead >= 0 and math.isfinite(self.adapt_lead)):
            raise ValueError(f"adapt_lead={self.adapt_lead!r}: expected 0 (off) or periods > 0")
        if not (self.f_label_hz > 0 and math.isfinite(self.f_label_hz)):
            raise ValueError(f"f_label_hz={self.f_label_hz!r}: the commanded frequency must be > 0")
        self.label_input_hz = self.f_label_hz
        if self.label_range_hz is not None:
            low, high = (float(v) for v in self.label_range_hz)
            if not (0 < low <= high and math.isfinite(high)):
                raise ValueError(
                    f"label_range_hz={self.label_range_hz!r}: expected (low, high) with "
                    "0 < low <= high (Hz)"
                )
            self.label_input_hz = min(max(self.f_label_hz, low), high)
        if self.method == "vfil":
            self.scheduler = ModelStepScheduler.vfil(
                self.f_label_hz,
                base_frequency_hz=self.base_frequency_hz,
                model_rate_hz=self.model_rate_hz,
                control_period_s=self.control_period_s,
            )
            # Denormalization: the model lives in time where the motion runs at f0.
            self.velocity_to_model = self.base_frequency_hz / self.f_label_hz
        else:
            self.scheduler = ModelStepScheduler.cfil(
                model_rate_hz=self.model_rate_hz, control_period_s=self.control_period_s
            )
            self.velocity_to_model = 1.0
        self.velocity_from_model = 1.0 / self.velocity_to_model
        # what a trial starts from; the tempo servo moves the scaling with its clock
        self._label_scaling = (self.velocity_to_model, self.velocity_from_model)
        self._tempo: TempoServo | None = None
        self._clock_gain = 1.0
        if self.tempo_gain:
            if self.method != "vfil":
                raise ValueError(
                    "tempo_gain: the tempo servo scales VFIL's normalized time; CFIL's model "
                    "rate is constant by definition"
                )
            if not 0 <= self.tempo_joint < N_JOINTS:
                raise ValueError(f"tempo_joint={self.tempo_joint!r}: expected 0..{N_JOINTS - 1}")
            self._tempo = TempoServo(
                self.f_label_hz,
                self.tempo_gain,
                self.control_period_s,
                hysteresis_rad=self.tempo_hysteresis_rad,
                limit=self.tempo_limit,
                first_gain=self.tempo_first_gain,
            )
        self._offset_limit: np.ndarray | None = None
        if self.offset_limit_rad is not None:
            limit = np.array(self.offset_limit_rad, dtype=float)
            if limit.shape != (N_JOINTS,) or not (np.isfinite(limit).all() and (limit > 0).all()):
                raise ValueError(
                    f"offset_limit_rad={self.offset_limit_rad!r}: expected {N_JOINTS} finite "
                    "bounds > 0 (rad)"
                )
            self._offset_limit = limit
        release = self.guard_release_s
        if isinstance(release, bool) or not (
            release == 0 or (release >= self.control_period_s and math.isfinite(release))
        ):
            raise ValueError(
                f"guard_release_s={release!r}: expected 0 (off) or a time constant of at least "
                f"one control period ({self.control_period_s:g} s)"
            )
        if self.guard_release_s and self._offset_limit is None:
            raise ValueError("guard_release_s: the release acts on the offset guard's bound")
        if self.release_until_stroke and (not self.guard_release_s or self._tempo is None):
            raise ValueError(
                "release_until_stroke: needs guard_release_s and the tempo servo, whose first "
                "turning point ends the release"
            )
        self._release_rate = (
            self.control_period_s / self.guard_release_s if self.guard_release_s else 0.0
        )
        self._held = np.zeros(N_JOINTS)  # each joint's leaky average of "held at the bound"
        self.guarded_steps = 0
        self._input = np.empty(INPUT_SIZE)
        self._executor: ThreadPoolExecutor | None = None
        self._process: ModelProcess | None = None
        self._pending: np.ndarray | Future | None = None
        self._current: JointState | None = None
        self._last_output: np.ndarray | None = None
        # Interpolated command: out = start + delta * (k - begin) / steps over one segment, with
        # out = [θ | ω | τ] (21,); the returned JointState views it (valid until the next call).
        n = ARM_BLOCK
        self._start = np.zeros(n)
        self._delta = np.zeros(n)
        self._increment = np.zeros(n)  # delta / steps: added once per control step
        self._out = np.zeros(n)
        self._hold_mode = self.interpolation == "hold"
        self._ramp_mode = self.interpolation == "ramp"
        self._slope = self.velocity_reference == "slope"
        self._command = JointState(self._out[THETA], self._out[OMEGA], self._out[TAU])
        self._guarded_theta = np.zeros(N_JOINTS)
        self._guarded = JointState(self._guarded_theta, self._out[OMEGA], self._out[TAU])
        self._target = np.zeros(n)  # the segment's end: P (ramp) or E (predictive)
        self._prediction = np.zeros(n)  # P_{j-1} (predictive)
        self._begin = 0
        self._inv_steps = 1.0
        self._segment_steps = 1
        self._collect_at = -1
        self._predictions = 0
        self._error_sq = np.zeros(3)
        self._errors = 0
        self._observed = np.zeros(2 * N_JOINTS)  # Σ follower [ω | τ] since the last model step
        self._observed_count = 0
        self._initial_lead_s = self.lead_s
        # One motion period of normalized time is model_rate / f0 model steps (42 for the
        # paper's 25 Hz and 0.6 Hz): the lead's integrator closes over adapt_lead of them.
        self._lead_gain = (
            self.base_frequency_hz / (self.model_rate_hz * self.adapt_lead)
            if self.adapt_lead
            else 0.0
        )
        self._lead_sum = 0.0
        self._lead_updates = 0

    @property
    def model_period_s(self) -> float:
        """Mean period between model steps (s)."""
        return self.scheduler.model_period_s

    def start(self, follower: JointState) -> None:
        """Resets the model and the clock; the follower holds still until the first output."""
        if self.model_process:
            if self._process is None:
                self._process = ModelProcess(self.policy)
            self._process.reset()
        else:
            self.policy.reset()
        self.scheduler.reset()  # back to T_m at f
        if self._tempo is not None:
            self._tempo.reset()
            self._clock_gain = 1.0
            self.velocity_to_model, self.velocity_from_model = self._label_scaling
        self.model_step_control_steps = []
        self.late_model_steps = 0
        self.deferred_model_steps = 0
        self.guarded_steps = 0
        self._held[:] = 0.0
        self._pending = None
        self._current = _hold(follower)
        self._last_output = None
        start = np.concatenate([self._current.theta, self._current.omega, self._current.tau])
        self._start[:] = start
        self._delta[:] = 0.0
        self._increment[:] = 0.0
        self._out[:] = start
        self._target[:] = start
        self._prediction[:] = start
        self._begin = 0
        self._inv_steps = 1.0
        self._segment_steps = 1
        self._collect_at = -1
        self._predictions = 0
        self._error_sq[:] = 0.0
        self._errors = 0
        self._observed[:] = 0.0
        self._observed_count = 0
        self.lead_s = self._initial_lead_s
        self._lead_sum = 0.0
        self._lead_updates = 0
        if self.threaded and self._executor is None:
            self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="vfil-model")

    def encode(self, follower: JointState) -> np.ndarray:
        """Model input: follower θ, ω × f0/f, τ and the label f (22,)."""
        x = self._input
        x[THETA] = follower.theta
        if self.average_observations and self._observed_count:
            # The period's mean (this step included): the decimation the training data had.
            scale = 1.0 / self._observed_count
            np.multiply(self._observed[:N_JOINTS], scale * self.velocity_to_model, out=x[OMEGA])
            np.multiply(self._observed[N_JOINTS:], scale, out=x[TAU])
            self._observed[:] = 0.0
            self._observed_count = 0
        else:
            np.multiply(follower.omega, self.velocity_to_model, out=x[OMEGA])
            x[TAU] = follower.tau
        x[INPUT_LABEL] = self.label_input_hz
        return x.copy()

    def decode_checked(self, y: np.ndarray) -> np.ndarray:
        """The model output as a float (42,) array, refused if misshapen or not finite."""
        y = np.asarray(y, dtype=float)
        if y.shape != (OUTPUT_SIZE,):
            raise PolicyError(f"model output has shape {y.shape}, expected ({OUTPUT_SIZE},)")
        if not np.isfinite(y).all():
            raise PolicyError(f"model output is not finite: {y.tolist()}")
        return y

    def decode(self, y: np.ndarray) -> JointState:
        """Command from the model output: the predicted leader θ, ω × f/f0, τ."""
        y = self.decode_checked(y)
        return JointState(
            y[LEADER_THETA].copy(), y[LEADER_OMEGA] * self.velocity_from_model, y[LEADER_TAU].copy()
        )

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
                self.late_model_steps += 1  # the model overran its budget: wait for it
            try:
                pending = pending.result()
            except (ValueError, ModelProcessError) as exc:  # from the model's own process
                self._pending = None
                raise PolicyError(str(exc)) from exc
        self._pending = None
        if pending is not None:
            self._last_output = pending
        return pending

    def _send(self, control_step: int, follower: JointState) -> None:
        x = self.encode(follower)
        self._score_follower_prediction(x)
        self.model_step_control_steps.append(control_step)
        if self._process is not None:
            self._pending = self._process.submit(x)
        elif self._executor is not None:
            self._pending = self._executor.submit(self._step_policy, x)
        else:
            self._pending = self._step_policy(x)

    def _score_follower_prediction(self, x: np.ndarray) -> None:
        """Adds the last output's predicted follower state (0–20) against this input's (21)."""
        y = self._last_output
        if y is None:
            return
        d = x[INPUT_FOLLOWER] - y[OUTPUT_FOLLOWER]
        self._error_sq += np.square(d).reshape(3, N_JOINTS).sum(axis=1)
        self._errors += 1
        if self.adapt_lead:
            lag = follower_lag_s(d[THETA], x[OMEGA] * self.velocity_from_model)
            if lag is not None:
                # Integral action, each estimate bounded by one model period: the lead grows
                # while the follower trails the prediction and stops where it keeps up.
                period = self.model_period_s
                step = self._lead_gain * min(max(lag, -period), period)
                self.lead_s = min(max(self.lead_s + step, -LEAD_LIMIT_S), LEAD_LIMIT_S)
                self._lead_sum += self.lead_s
                self._lead_updates += 1

    def follower_prediction_rms(self) -> dict[str, float | int]:
        """RMS error of the model's follower prediction at the next model step, per group.

        θ in rad, ω in rad/s of real time (the model's normalized ω × f/f0), τ in N·m, over
        every joint and every model step that had a prediction (``n``).
        """
        n = self._errors * N_JOINTS
        if n == 0:
            return {"theta_rad": math.nan, "omega_rad_s": math.nan, "tau_nm": math.nan, "n": 0}
        rms = np.sqrt(self._error_sq / n)
        return {
            "theta_rad": float(rms[0]),
            "omega_rad_s": float(rms[1] * self.velocity_from_model),
            "tau_nm": float(rms[2]),
            "n": self._errors,
        }

    def _set_clock_gain(self, g: float) -> None:
        """Normalized time runs g times as fast: T_m = f0/(f g F), ω scaled by f g / f0."""
        self._clock_gain = g
        f = self.f_label_hz * g
        self.scheduler.retime(model_period_s(f, self.base_frequency_hz, self.model_rate_hz))
        self.velocity_to_model = self.base_frequency_hz / f
        self.velocity_from_model = f / self.base_frequency_hz

    def diagnostics(self) -> dict[str, object]:
        """What the runtime did in this trial: delivery settings and the model's follower error
        (with ``adapt_lead``, the lead it started from, ended at and averaged over the trial;
        with the tempo servo, its clock gain)."""
        adapted: dict[str, object] = {}
        if self._tempo is not None:
            adapted["tempo"] = self._tempo.diagnostics()
        if self._offset_limit is not None:
            adapted["guarded_steps"] = self.guarded_steps
        if self.adapt_lead:
            n = self._lead_updates
            adapted.update(
                lead_final_s=self.lead_s,
                lead_mean_s=self._lead_sum / n if n else math.nan,
                lead_updates=n,
            )
        return {
            "interpolation": self.interpolation,
            "lead_s": self._initial_lead_s,
            **adapted,
            "model_period_s": self.model_period_s,
            "late_model_steps": self.late_model_steps,
            "label_input_hz": self.label_input_hz,
            "follower_prediction_rms": self.follower_prediction_rms(),
        }

    def _predicted(self, y: np.ndarray, out: np.ndarray) -> np.ndarray:
        """The predicted leader θ, ω × f/f0, τ of output ``y`` into ``out`` (21,)."""
        y = self.decode_checked(y)
        out[THETA] = y[LEADER_THETA]
        np.multiply(y[LEADER_OMEGA], self.velocity_from_model, out=out[OMEGA])
        out[TAU] = y[LEADER_TAU]
        return out

    def _begin_segment(self, control_step: int, steps: int, end: np.ndarray) -> None:
        """Ramp from the present target to ``end`` over ``steps`` control steps from now."""
        start, delta = self._start, self._delta
        start[:] = self._target
        np.subtract(end, start, out=delta)
        if self._slope:  # ω = Δθ / segment (rad/s), constant over it
            delta[OMEGA] = 0.0
            start[OMEGA] = delta[THETA]
            start[OMEGA] *= 1.0 / (steps * self.control_period_s)
        if self.lead_s:  # θ + lead·ω, ω linear over the segment
            start[THETA] += self.lead_s * start[OMEGA]
            delta[THETA] += self.lead_s * delta[OMEGA]
        self._target[:] = end
        self._begin = control_step
        self._segment_steps = steps
        self._inv_steps = 1.0 / steps
        np.multiply(delta, self._inv_steps, out=self._increment)

    def command(self, control_step: int, follower: JointState) -> JointState:
        """The follower's reference at this control step (see :mod:`vfil.runtime.interpolation`).

        ``hold`` returns a state that stays valid; ``ramp`` and ``predictive`` return views of
        one buffer, valid until the next call (copy what you keep). With ``offset_limit_rad``
        θ is kept within the bound of the follower's θ, in a buffer of its own that is valid
        until the next call in every mode.
        """
        command = self._deliver(control_step, follower)
        limit = self._offset_limit
        if limit is None:
            return command
        theta = self._guarded_theta
        if self._release_rate and (not self.release_until_stroke or not self._tempo.turns):
            held = offset_guard_release(
                command.theta, follower.theta, limit, self._held, self._release_rate, theta
            )
        else:
            held = offset_guard(command.theta, follower.theta, limit, theta)
        if held:
            self.guarded_steps += 1
        if command is self._command:  # ramp, predictive: ω and τ are views of the buffer
            return self._guarded
        return JointState(theta, command.omega, command.tau)  # hold: the held state's own

    def _deliver(self, control_step: int, follower: JointState) -> JointState:
        """The model's command at this control step, before the offset guard."""
        if self.average_observations:
            observed = self._observed
            np.add(observed[:N_JOINTS], follower.omega, out=observed[:N_JOINTS])
            np.add(observed[N_JOINTS:], follower.tau, out=observed[N_JOINTS:])
            self._observed_count += 1
        tempo = self._tempo
        if tempo is not None:
            tempo.observe(control_step, float(follower.theta[self.tempo_joint]))
        event = self.scheduler.tick_event()
        if tempo is not None and event is not None and tempo.g != self._clock_gain:
            self._set_clock_gain(tempo.g)  # from this model step on, before it is scheduled
        if event is None and control_step != self._collect_at and not self._hold_mode:
            # Between model steps: one step further along the segment (exact at its ends,
            # where the slow path below sets the command from the segment's start).
            np.add(self._out, self._increment, out=self._out)
            return self._command
        if self._hold_mode:
            if event is not None:
                previous = self._collect()
                if previous is not None:
                    self._current = self.decode(previous)
                    if self.lead_s:
                        np.add(
                            self._current.theta,
                            self.lead_s * self._current.omega,
                            out=self._current.theta,
                        )
                self._send(control_step, follower)
            assert self._current is not None, "start() must be called before command()"
            return self._current
        if self._current is None:
            raise RuntimeError("start() must be called before command()")
        if self._ramp_mode:
            if control_step == self._collect_at:
                pending = self._pending
                if (
                    not self.wait_for_model
                    and event is None
                    and isinstance(pending, Future)
                    and not pending.done()
                ):
                    # Late on a real-time clock: hold P_{j-1} one more control step.
                    self._collect_at = control_step + 1
                    self.deferred_model_steps += 1
                else:
                    # Output j arrived: ramp from P_{j-1} (at k_j) to P_j, due at k_{j+1}.
                    self._collect_at = -1
                    y = self._collect()
                    if y is not None:
                        self._begin_segment(
                            self._begin,
                            self._segment_steps,
                            self._predicted(y, self._prediction),
                        )
            if event is not None:
                # Reach the last prediction exactly; its successor comes next control step.
                # Until then ω is the prediction's (or stays the previous segment's slope).
                self._start[THETA] = self._target[THETA]
                self._start[TAU] = self._target[TAU]
                if not self._slope:
                    self._start[OMEGA] = self._target[OMEGA]
                if self.lead_s:
                    self._start[THETA] += self.lead_s * self._start[OMEGA]
                self._delta[:] = 0.0
                self._increment[:] = 0.0
                self._begin = control_step
                self._segment_steps = self.scheduler.next_step_control_step - control_step
                self._send(control_step, follower)
                self._collect_at = control_step + 1
        elif event is not None:  # predictive
            y = self._collect()
            if y is not None:
                end = self._predicted(y, self._out).copy()
                if not self._slope:
                    # E_j = P_j + T_m·ω̂_j: θ along the predicted velocity; ω̂ and τ as predicted.
                    end[THETA] += self.model_period_s * end[OMEGA]
                elif self._predictions:
                    # E_j = P_j + (P_j - P_{j-1}); remember P_j for the next step.
                    np.subtract(end, self._prediction, out=self._delta)
                    self._prediction[:] = end
                    end += self._delta
                else:
                    self._prediction[:] = end
                self._predictions += 1
                self._begin_segment(
                    control_step, self.scheduler.next_step_control_step - control_step, end
                )
            self._send(control_step, follower)
        out = self._out
        np.multiply(self._delta, (control_step - self._begin) * self._inv_steps, out=out)
        out += self._start
        return self._command

    def close(self) -> None:
        """Stops the model thread, if any, without waiting on a model step still running.

        A model that overran its deadline (the reason the supervisor may have stopped the run)
        must not keep the arm's loop from returning: its result is abandoned.
        """
        if self._executor is not None:
            pending = self._pending
            busy = isinstance(pending, Future) and not pending.done()
            self._executor.shutdown(wait=not busy, cancel_futures=True)
            self._executor = None
        if self._process is not None:
            self._process.close()
            self._process = None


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
    f_label_hz: float
    base_frequency_hz: float = BASE_FREQUENCY_HZ
    control_period_s: float = CONTROL_PERIOD_S
    loop_s: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        for name in ("theta", "omega", "tau"):
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.ndim != 2 or arr.shape[1] != N_JOINTS or not np.isfinite(arr).all():
                raise ValueError(f"playback {name}: expected finite (n, {N_JOINTS}) array")
            setattr(self, name, arr)
        if not (self.f_label_hz > 0 and math.isfinite(self.f_label_hz)):
            raise ValueError(f"f_label_hz={self.f_label_hz!r}: must be > 0")
        if not (self.sample_rate_hz > 0 and math.isfinite(self.sample_rate_hz)):
            raise ValueError(f"sample_rate_hz={self.sample_rate_hz!r}: must be > 0")
        if len(self.theta) < 2 or not (len(self.theta) == len(self.omega) == len(self.tau)):
            raise ValueError("playback needs at least 2 samples, the same number per channel")
        self.speed = self.f_label_hz / self.base_frequency_hz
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


@dataclass
class PoseLeader:
    """Brings the follower from where it stands to ``pose_rad`` (rad, (7,)) in ``duration_s``
    along a minimum-jerk path (no force), then holds it there: how a trial on real arms starts
    from the trials' start pose, which a simulated trial is simply placed in."""

    pose_rad: np.ndarray
    duration_s: float = 3.0
    control_period_s: float = CONTROL_PERIOD_S

    def __post_init__(self) -> None:
        pose = np.asarray(self.pose_rad, dtype=float).reshape(-1)
        if pose.shape != (N_JOINTS,) or not np.isfinite(pose).all():
            raise ValueError(f"pose_rad: expected {N_JOINTS} finite angles (rad)")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f"duration_s={self.duration_s!r}: must be > 0 s")
        self.pose_rad = pose
        self._from = pose.copy()

    def start(self, follower: JointState) -> None:
        """The path starts at the follower's present angles."""
        self._from = np.array(follower.theta, dtype=float).reshape(-1)

    def command(self, control_step: int, follower: JointState) -> JointState:
        """θ(s) = θ0 + (θ1 − θ0)(10s³ − 15s⁴ + 6s⁵), s = t / duration, ω its derivative."""
        s = min(control_step * self.control_period_s / self.duration_s, 1.0)
        shape = s**3 * (10 - 15 * s + 6 * s * s)
        rate = 30 * s * s * (1 - s) ** 2 / self.duration_s  # d shape / dt, 1/s
        span = self.pose_rad - self._from
        return JointState(self._from + shape * span, rate * span, np.zeros(N_JOINTS))

    def close(self) -> None:
        """Nothing to release."""
