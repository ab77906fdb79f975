"""The wiping task as a Gymnasium environment: one step is one model step of the runtime.

``gymnasium.make("vfil/Wiping-v0", f_label_hz=1.0, height_m=0.10)`` (after ``import
vfil.eval.gym_env``, or ``gymnasium.make("vfil.eval.gym_env:vfil/Wiping-v0", …)``) gives an
environment whose episode is one evaluation trial of ``vfil evaluate`` (:func:`vfil.eval.trial.
run_trial`): the same follower-only world with the same seeded variation, the same 500 Hz
control loop (:class:`~vfil.runtime.loop.AutonomousLoop`) owning the clock, the same
4-channel follower law, the same model-step scheduler and command delivery
(:class:`~vfil.runtime.leaders.ModelLeader`), the same trace and the same verdict
(:func:`~vfil.eval.trial.measure`). The agent takes the model's place:

observation
    ``Box(22,)`` float64: the follower's θ (7, rad), ω (7, rad/s, real time) and τ (7, N·m,
    reaction-force observer) at the model step, then the commanded frequency f (Hz) — the
    F2FL input in real-time units (a VFIL policy multiplies ω by f0/f itself). With
    ``average_observations`` ω and τ are their means over the model period, as the runtime
    gives them to such a model.
action
    ``Box(21,)`` float64: the leader state the follower's 4-channel law tracks — θ (rad),
    ω (rad/s, real time), τ (N·m). The bounds are the safety supervisor's command envelope
    (:class:`~vfil.supervisor.SupervisorConfig`: the joint ranges with the gripper's squeeze
    allowance, the servos' no-load speeds and torque limits), so that an action inside the
    space is never held for its range, speed or torque; actions are not clipped (a command the
    supervisor refuses is held, and one it stops on ends the trial as a fault, as at run time).
step
    One model step: the loop runs from this model step to the next, ``T_m = f0/(f·F)`` s under
    VFIL timing (``method="vfil"``) or ``1/F`` under CFIL, on the drift-free scheduler — so
    ``dt`` follows the commanded frequency: 66.7 ms at 0.2 Hz … 17.1 ms at 1.4 Hz (VFIL),
    40 ms (CFIL). A step is a whole number of 2 ms control periods; their mean is exactly
    ``dt``.
latency
    ``"runtime"`` (default): the action answers the observation of model step j and is
    delivered as the runtime delivers a model output — reached at model step j + 1, ramped
    (``interpolation="ramp"``), held (``"hold"``) or extrapolated (``"predictive"``) in
    between, with the runtime's optional lead — so a vfil policy run through the environment
    gives the trial ``vfil evaluate`` gives. ``"none"``: the action is the command from the
    observation's control step on, held until the next model step.
episode
    Ends (``terminated``) when the trial's duration (40 s) is over or the loop stopped on a
    fault; reward 1.0 on that last step if the trial succeeded by the paper's criterion, else
    0.0; ``info["result"]`` is the trial's record (results.json's), ``env.unwrapped.trace``
    its trace. ``reset(seed=s)`` runs the scene of trial seed ``s`` (the ``seed`` field of
    results.json); without a seed one is drawn from the environment's generator.
render
    ``render_mode="rgb_array"``: an (H, W, 3) uint8 frame of the present world from the
    scene's ``overview`` camera (MuJoCo's offscreen renderer).

The trial runs on a worker thread that hands each model step's observation to :meth:`step`
and waits for the action, so the code that runs is :func:`run_trial` itself, not a copy.
"""

from __future__ import annotations

import math
import os
import queue
import threading
from dataclasses import replace
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from vfil.channels import (
    ARM_BLOCK,
    INPUT_LABEL,
    INPUT_SIZE,
    LEADER_OMEGA,
    LEADER_TAU,
    LEADER_THETA,
    OMEGA,
    TAU,
    THETA,
)
from vfil.control.joint import JointState
from vfil.eval.trial import TrialConfig, TrialResult, TrialSpec, run_trial
from vfil.rig import Rig
from vfil.runtime.interpolation import DEFAULT_INTERPOLATION, DEFAULT_VELOCITY_REFERENCE
from vfil.runtime.leaders import ModelLeader, PolicyError
from vfil.runtime.scheduler import ModelStepScheduler
from vfil.supervisor import SupervisorConfig
from vfil.tasks.wiping import TrialTrace
from vfil.timebase import BASE_FREQUENCY_HZ, CONTROL_PERIOD_S, MODEL_RATE_HZ

__all__ = ["ENV_ID", "PolicyAgent", "WipingEnv"]

ENV_ID = "vfil/Wiping-v0"
"""The registered id."""
LATENCIES: tuple[str, ...] = ("runtime", "none")

_ABORT = object()


class _Bridge:
    """The model's place in the runtime: hands each input to the agent, waits for the action."""

    def __init__(self) -> None:
        self.to_env: queue.Queue[tuple[str, Any]] = queue.Queue()
        self.to_sim: queue.Queue[Any] = queue.Queue()

    def reset(self) -> None:
        """The agent keeps its own state."""

    def ask(self, observation: np.ndarray) -> np.ndarray:
        """Worker thread: post the observation (22,), block until the action (21,) comes."""
        self.to_env.put(("obs", observation.copy()))
        action = self.to_sim.get()
        if action is _ABORT:
            raise PolicyError("the environment was reset or closed during the trial")
        return action

    def step(self, x: np.ndarray) -> np.ndarray:
        """Policy protocol of ModelLeader: the action as the leader half of a (42,) output."""
        y = np.zeros(42)
        y[21:42] = self.ask(x)
        return y


class _ImmediateLeader:
    """``latency="none"``: at each model step the action becomes the command at once, held."""

    def __init__(self, bridge: _Bridge, scheduler: ModelStepScheduler, frequency_hz: float) -> None:
        self.bridge = bridge
        self.scheduler = scheduler
        self.frequency_hz = frequency_hz
        self.model_step_control_steps: list[int] = []
        self._command: JointState | None = None

    def start(self, follower: JointState) -> None:
        self.scheduler.reset()
        self.model_step_control_steps = []
        theta = np.array(follower.theta, dtype=float)
        self._command = JointState(theta, np.zeros_like(theta), np.zeros_like(theta))

    def command(self, control_step: int, follower: JointState) -> JointState:
        if self.scheduler.tick_event() is not None:
            self.model_step_control_steps.append(control_step)
            x = np.concatenate([follower.theta, follower.omega, follower.tau, [self.frequency_hz]])
            a = np.asarray(self.bridge.ask(x), dtype=float)
            if a.shape != (21,) or not np.isfinite(a).all():
                raise PolicyError(f"action is not 21 finite numbers: {a.tolist()}")
            self._command = JointState(a[0:7].copy(), a[7:14].copy(), a[14:21].copy())
        assert self._command is not None, "start() must be called before command()"
        return self._command

    def close(self) -> None:
        """Nothing to release."""


class WipingEnv(gym.Env):
    """The wiping trial with the agent as the follower's leader (see the module docstring)."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(
        self,
        f_label_hz: float = 0.6,
        height_m: float = 0.10,
        method: str = "vfil",
        latency: str = "runtime",
        interpolation: str = DEFAULT_INTERPOLATION,
        lead_s: float = 0.0,
        velocity_reference: str = DEFAULT_VELOCITY_REFERENCE,
        average_observations: bool = False,
        base_frequency_hz: float = BASE_FREQUENCY_HZ,
        model_rate_hz: float = MODEL_RATE_HZ,
        duration_s: float | None = None,
        trial_config: TrialConfig | None = None,
        render_mode: str | None = None,
        width: int = 320,
        height: int = 240,
        camera: str = "overview",
    ) -> None:
        if method not in ("vfil", "cfil"):
            raise ValueError(f"method={method!r}: expected 'vfil' or 'cfil' (the model's timing)")
        if latency not in LATENCIES:
            raise ValueError(f"latency={latency!r}: expected one of {', '.join(LATENCIES)}")
        if not (f_label_hz > 0 and math.isfinite(f_label_hz)):
            raise ValueError(f"f_label_hz={f_label_hz!r}: must be a finite frequency > 0 Hz")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r}: expected None or 'rgb_array'")
        config = trial_config or TrialConfig()
        if duration_s is not None:
            config = replace(config, duration_s=float(duration_s))
        self.trial_config = config
        self.f_label_hz = float(f_label_hz)
        self.height_m = float(height_m)
        self.method = method
        self.latency = latency
        self.leader_options = {
            "interpolation": interpolation,
            "lead_s": lead_s,
            "velocity_reference": velocity_reference,
            "average_observations": average_observations,
            "base_frequency_hz": base_frequency_hz,
            "model_rate_hz": model_rate_hz,
        }
        self.control_period_s = config.rig.sim.control_period_s
        if abs(self.control_period_s - CONTROL_PERIOD_S) > 1e-12:
            raise ValueError(f"control period {self.control_period_s} s: the runtime runs 2 ms")
        TrialSpec(method, self.height_m, self.f_label_hz, 0, 0)  # validates height and label
        self.render_mode = render_mode
        self.width, self.height, self.camera = int(width), int(height), camera
        limits = SupervisorConfig()  # what run_trial's rig enforces on every command
        allowance = np.asarray(limits.command_range_allowance_rad, dtype=float)
        lower = np.asarray(limits.joint_lower_rad, dtype=float) - allowance
        upper = np.asarray(limits.joint_upper_rad, dtype=float) + allowance
        speed = np.asarray(limits.command_velocity_limit_rad_s, dtype=float)
        torque = np.asarray(limits.command_torque_limit_nm, dtype=float)
        self.action_space = spaces.Box(
            low=np.concatenate([lower, -speed, -torque]),
            high=np.concatenate([upper, speed, torque]),
            dtype=np.float64,
        )
        low = np.full(INPUT_SIZE, -np.inf)
        high = np.full(INPUT_SIZE, np.inf)
        low[INPUT_LABEL] = high[INPUT_LABEL] = self.f_label_hz
        self.observation_space = spaces.Box(low=low, high=high, dtype=np.float64)
        self.dt = (
            base_frequency_hz / (self.f_label_hz * model_rate_hz)
            if method == "vfil"
            else 1.0 / model_rate_hz
        )  # mean duration of one step (s): the model period T_m at the commanded frequency
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.dt}
        self.trace: TrialTrace | None = None
        self.result: TrialResult | None = None
        self._worker: threading.Thread | None = None
        self._bridge: _Bridge | None = None
        self._rig: Rig | None = None
        self._renderer: Any = None
        self._renderer_model: Any = None
        self._last_obs = np.zeros(22)
        self._done = True

    # ------------------------------------------------------------------------------ trial

    def _leader(self, bridge: _Bridge) -> Any:
        o = self.leader_options
        if self.latency == "none":
            if self.method == "vfil":
                scheduler = ModelStepScheduler.vfil(
                    self.f_label_hz,
                    base_frequency_hz=o["base_frequency_hz"],
                    model_rate_hz=o["model_rate_hz"],
                    control_period_s=self.control_period_s,
                )
            else:
                scheduler = ModelStepScheduler.cfil(
                    model_rate_hz=o["model_rate_hz"], control_period_s=self.control_period_s
                )
            return _ImmediateLeader(bridge, scheduler, self.f_label_hz)
        leader = ModelLeader(
            bridge,
            self.method,  # type: ignore[arg-type]
            self.f_label_hz,
            base_frequency_hz=o["base_frequency_hz"],
            model_rate_hz=o["model_rate_hz"],
            control_period_s=self.control_period_s,
            threaded=False,
            interpolation=o["interpolation"],
            lead_s=o["lead_s"],
            velocity_reference=o["velocity_reference"],
            average_observations=o["average_observations"],
        )
        # The agent works in real time: the time-wise (de)normalization of ω is its own.
        leader.velocity_to_model = 1.0
        leader.velocity_from_model = 1.0
        return leader

    def _run(self, spec: TrialSpec, bridge: _Bridge, leader: Any) -> None:
        try:
            result, trace = run_trial(spec, leader, self.trial_config, on_start=self._started)
            bridge.to_env.put(("done", (result, trace)))
        except BaseException as exc:  # pragma: no cover - surfaced in the main thread
            bridge.to_env.put(("error", exc))

    def _started(self, rig: Rig) -> None:
        self._rig = rig

    def _stop(self) -> None:
        """Ends a trial in progress (its worker gets a refusal and finishes)."""
        worker, bridge = self._worker, self._bridge
        if worker is None or bridge is None:
            return
        while worker.is_alive():
            bridge.to_sim.put(_ABORT)
            try:
                kind, _ = bridge.to_env.get(timeout=1.0)
            except queue.Empty:
                continue
            if kind != "obs":
                break
        worker.join()
        self._worker = None

    def _receive(self) -> tuple[str, Any]:
        assert self._bridge is not None
        kind, payload = self._bridge.to_env.get()
        if kind == "error":
            self._worker = None
            raise payload
        return kind, payload

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Starts a trial; ``seed`` is the trial seed (its scene), see the module docstring."""
        super().reset(seed=seed)
        self._stop()
        trial_seed = int(seed) if seed is not None else int(self.np_random.integers(2**32))
        spec = TrialSpec(self.method, self.height_m, self.f_label_hz, 0, trial_seed)
        self._bridge = _Bridge()
        leader = self._leader(self._bridge)
        self.trace = self.result = None
        self._done = False
        self._worker = threading.Thread(
            target=self._run, args=(spec, self._bridge, leader), name="vfil-trial", daemon=True
        )
        self._worker.start()
        kind, payload = self._receive()
        if kind != "obs":  # pragma: no cover - a trial shorter than one model step
            raise RuntimeError("the trial ended before its first model step")
        self._last_obs = payload
        return payload.copy(), {"trial_seed": trial_seed, "dt": self.dt}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Delivers the action and runs the loop to the next model step (or the trial's end)."""
        if self._done or self._bridge is None:
            raise RuntimeError("call reset() before step() (the trial is over)")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (21,):
            raise ValueError(f"action has shape {a.shape}, expected (21,): leader θ, ω, τ")
        self._bridge.to_sim.put(a.copy())
        kind, payload = self._receive()
        if kind == "obs":
            self._last_obs = payload
            return payload.copy(), 0.0, False, False, {}
        result, trace = payload
        self._worker.join()  # type: ignore[union-attr]
        self._worker = None
        self._done = True
        self.result, self.trace = result, trace
        reward = 1.0 if result.success else 0.0
        info = {"result": result.to_dict(), "success": result.success, "reason": result.reason}
        return self._last_obs.copy(), reward, True, False, info

    # ----------------------------------------------------------------------------- render

    def render(self) -> np.ndarray | None:
        """An RGB frame (H, W, 3) uint8 of the present world, or None without render_mode."""
        if self.render_mode is None:
            gym.logger.warn("render() without render_mode: pass render_mode='rgb_array'")
            return None
        if self._rig is None:
            return np.zeros((self.height, self.width, 3), dtype=np.uint8)
        import mujoco

        model = self._rig.sim.model
        if self._renderer is None or self._renderer_model is not model:
            if self._renderer is not None:
                self._renderer.close()
            self._renderer = mujoco.Renderer(model, self.height, self.width)
            self._renderer_model = model
        self._renderer.update_scene(self._rig.sim.data, camera=self.camera)
        return self._renderer.render().copy()

    def close(self) -> None:
        """Stops a trial in progress and frees the renderer."""
        self._stop()
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
            self._renderer_model = None
        super().close()


class PolicyAgent:
    """A trained vfil model (:class:`~vfil.model.StepPolicy`) acting in :class:`WipingEnv`.

    Does what :class:`~vfil.runtime.leaders.ModelLeader` does around the model, with the same
    floating-point operations: ω × f0/f into the model (VFIL), the predicted leader θ, ω × f/f0,
    τ out, and the recurrent half of the next step prepared after each step.
    """

    def __init__(
        self,
        policy: Any,
        method: str,
        f_label_hz: float,
        base_frequency_hz: float = BASE_FREQUENCY_HZ,
    ) -> None:
        self.policy = policy
        self.velocity_to_model = base_frequency_hz / f_label_hz if method == "vfil" else 1.0
        self.velocity_from_model = 1.0 / self.velocity_to_model

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike[str], f_label_hz: float) -> PolicyAgent:
        """The agent of a checkpoint directory (RUN/best, RUN/selected …) at one label; the
        method and f0 are the checkpoint's own."""
        from vfil.model import StepPolicy, load_checkpoint

        checkpoint = load_checkpoint(Path(path))
        return cls(
            StepPolicy(checkpoint.model, checkpoint.scaler),
            checkpoint.method,
            f_label_hz,
            base_frequency_hz=checkpoint.normalization.base_frequency_hz,
        )

    def reset(self) -> None:
        """Forgets the model's recurrent state (call at every env.reset)."""
        self.policy.reset()

    def act(self, observation: np.ndarray) -> np.ndarray:
        """The action (21,) for one observation (22,)."""
        x = np.array(observation, dtype=np.float64)
        np.multiply(x[OMEGA], self.velocity_to_model, out=x[OMEGA])
        try:
            y = np.asarray(self.policy.step(x), dtype=float)
        except ValueError as exc:
            raise PolicyError(str(exc)) from exc
        prepare = getattr(self.policy, "prepare", None)
        if prepare is not None:
            prepare()
        action = np.empty(ARM_BLOCK)
        action[THETA] = y[LEADER_THETA]
        np.multiply(y[LEADER_OMEGA], self.velocity_from_model, out=action[OMEGA])
        action[TAU] = y[LEADER_TAU]
        return action


gym.register(id=ENV_ID, entry_point="vfil.eval.gym_env:WipingEnv", disable_env_checker=False)
