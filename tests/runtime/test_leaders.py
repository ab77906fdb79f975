"""Algorithm 2 in the loop: when the model steps, what it is sent, when its output is applied."""

import numpy as np
import pytest
import torch

from vfil.control.joint import JointState
from vfil.model import F2FL, ChannelScaler, ModelConfig, StepPolicy
from vfil.runtime.leaders import ModelLeader, PlaybackLeader, PolicyError, PoseLeader


class Recording:
    """The real smoke-size model, remembering what it was given and what it answered."""

    def __init__(self, seed: int = 0) -> None:
        torch.manual_seed(seed)
        rng = np.random.default_rng(seed)
        scaler = ChannelScaler.fit(rng.normal(size=(200, 22)), rng.normal(size=(200, 42)))
        self.policy = StepPolicy(F2FL(ModelConfig.preset("smoke")), scaler)
        self.inputs: list[np.ndarray] = []
        self.outputs: list[np.ndarray] = []

    def reset(self) -> None:
        self.policy.reset()

    def step(self, x: np.ndarray) -> np.ndarray:
        y = self.policy.step(x)
        self.inputs.append(x.copy())
        self.outputs.append(y.copy())
        return y


def follower(k: int) -> JointState:
    t = 0.002 * k
    theta = np.sin(t + np.arange(7))
    return JointState(theta, np.cos(t + np.arange(7)), 0.1 * theta)


@pytest.mark.parametrize("f_hz", [0.2, 0.6, 1.4])
def test_output_of_step_k_is_applied_at_step_k_plus_1_and_held_between(f_hz):
    model = Recording()
    leader = ModelLeader(model, "vfil", f_hz, interpolation="hold")
    leader.start(follower(0))
    commands = [leader.command(k, follower(k)) for k in range(3000)]
    steps = leader.model_step_control_steps
    assert steps[0] == 0 and len(steps) == len(model.outputs)
    # Before the first output is due, the follower holds its start.
    for k in range(steps[1]):
        np.testing.assert_array_equal(commands[k].theta, follower(0).theta)
        np.testing.assert_array_equal(commands[k].omega, 0.0)
    for j in range(1, len(steps) - 1):
        expected = model.outputs[j - 1]
        for k in (steps[j], (steps[j] + steps[j + 1] - 1) // 2, steps[j + 1] - 1):
            np.testing.assert_allclose(commands[k].theta, expected[21:28])
            np.testing.assert_allclose(commands[k].tau, expected[35:42])
    # Never earlier: the control step before step j still carries output j − 2.
    j = 5
    np.testing.assert_allclose(commands[steps[j] - 1].theta, model.outputs[j - 2][21:28])


@pytest.mark.parametrize("f_hz", [0.2, 1.0, 1.4])
def test_velocity_scaling_both_ways(f_hz):
    model = Recording()
    leader = ModelLeader(model, "vfil", f_hz, interpolation="hold")
    leader.start(follower(0))
    commands = [leader.command(k, follower(k)) for k in range(2000)]
    steps = leader.model_step_control_steps
    f0 = 0.6
    for j, k in enumerate(steps[:10]):
        x = model.inputs[j]
        np.testing.assert_allclose(x[7:14], follower(k).omega * f0 / f_hz)  # into the model
        np.testing.assert_allclose(x[0:7], follower(k).theta)
        np.testing.assert_allclose(x[14:21], follower(k).tau)
        assert x[21] == f_hz  # the label
    y = model.outputs[3]
    np.testing.assert_allclose(commands[steps[4]].omega, y[28:35] * f_hz / f0)  # out of it


def test_cfil_steps_at_25_hz_without_velocity_scaling():
    model = Recording()
    leader = ModelLeader(model, "cfil", 1.4)
    leader.start(follower(0))
    for k in range(1000):
        leader.command(k, follower(k))
    np.testing.assert_array_equal(np.diff(leader.model_step_control_steps), 20)
    np.testing.assert_allclose(model.inputs[3][7:14], follower(60).omega)
    assert model.inputs[3][21] == 1.4


@pytest.mark.parametrize(("f_hz", "expected"), [(0.2, 333.3), (0.6, 1000), (1.4, 2333.3)])
def test_vfil_model_steps_in_40_s(f_hz, expected):
    leader = ModelLeader(Recording(), "vfil", f_hz)
    leader.start(follower(0))
    for k in range(20_000):
        leader.command(k, follower(k))
    assert abs(len(leader.model_step_control_steps) - expected) <= 1


def test_threaded_model_gives_the_same_commands():
    a, b = Recording(), Recording()
    sync = ModelLeader(a, "vfil", 1.0)
    threaded = ModelLeader(b, "vfil", 1.0, threaded=True)
    sync.start(follower(0))
    threaded.start(follower(0))
    try:
        for k in range(600):
            ca, cb = sync.command(k, follower(k)), threaded.command(k, follower(k))
            np.testing.assert_array_equal(ca.theta, cb.theta)
    finally:
        threaded.close()


def test_decode_refuses_non_finite_or_misshapen_outputs():
    leader = ModelLeader(Recording(), "vfil", 0.6)
    leader.start(follower(0))
    with pytest.raises(PolicyError, match="not finite"):
        leader.decode(np.full(42, np.nan))
    with pytest.raises(PolicyError, match="shape"):
        leader.decode(np.zeros(41))


@pytest.mark.parametrize(("method", "f_hz"), [("vfil", 0.0), ("vfil", -1.0), ("nope", 0.6)])
def test_model_leader_refuses_bad_settings(method, f_hz):
    with pytest.raises(ValueError):
        ModelLeader(Recording(), method, f_hz)


def test_playback_scales_time_and_velocity():
    n = 5000  # 10 s at 500 Hz
    t = np.arange(n) / 500.0
    theta = np.tile(np.sin(2 * np.pi * 0.6 * t)[:, None], (1, 7))
    omega = np.tile((2 * np.pi * 0.6 * np.cos(2 * np.pi * 0.6 * t))[:, None], (1, 7))
    tau = np.zeros((n, 7))
    pb = PlaybackLeader(theta, omega, tau, 500.0, f_label_hz=1.2, loop_s=(2.0, 2.0 + 4 / 0.6))
    k = 400  # 0.8 s of trial = 1.6 s of recording
    c = pb.command(k, follower(k))
    np.testing.assert_allclose(c.theta, np.sin(2 * np.pi * 0.6 * 1.6), atol=1e-4)
    np.testing.assert_allclose(
        c.omega, 2.0 * 2 * np.pi * 0.6 * np.cos(2 * np.pi * 0.6 * 1.6), rtol=1e-3
    )
    # Past the end it loops over whole periods of the wiping segment: same phase.
    late = pb.command(6000, follower(0))  # 12 s of trial = 24 s of recording
    np.testing.assert_allclose(late.theta, np.sin(2 * np.pi * 0.6 * 24.0), atol=2e-3)
    with pytest.raises(ValueError, match="loop_s"):
        PlaybackLeader(theta, omega, tau, 500.0, 1.0, loop_s=(5.0, 50.0))


@pytest.mark.parametrize(("method", "f_hz"), [("vfil", 0.2), ("vfil", 1.4), ("cfil", 0.6)])
def test_averaged_observations_are_the_means_since_the_last_model_step(method, f_hz):
    model = Recording()
    leader = ModelLeader(model, method, f_hz, interpolation="ramp", average_observations=True)
    leader.start(follower(0))
    for k in range(2000):
        leader.command(k, follower(k))
    steps = leader.model_step_control_steps
    scale = 0.6 / f_hz if method == "vfil" else 1.0
    for j in range(1, len(steps)):
        window = [follower(k) for k in range(steps[j - 1] + 1, steps[j] + 1)]
        x = model.inputs[j]
        np.testing.assert_allclose(x[0:7], follower(steps[j]).theta)  # θ is sampled
        np.testing.assert_allclose(x[7:14], scale * np.mean([s.omega for s in window], axis=0))
        np.testing.assert_allclose(x[14:21], np.mean([s.tau for s in window], axis=0))
    np.testing.assert_allclose(model.inputs[0][7:14], scale * follower(0).omega)


def test_without_averaging_the_model_sees_the_sampled_state():
    model = Recording()
    leader = ModelLeader(model, "vfil", 1.0, interpolation="ramp")
    leader.start(follower(0))
    for k in range(500):
        leader.command(k, follower(k))
    k = leader.model_step_control_steps[3]
    np.testing.assert_allclose(model.inputs[3][7:14], 0.6 * follower(k).omega)


class Gated:
    """A model whose step waits until the test opens its gate: a model that is late on cue."""

    def __init__(self) -> None:
        import threading

        self.inner = Recording()
        self.gate = threading.Event()

    def reset(self) -> None:
        self.inner.reset()

    def step(self, x: np.ndarray) -> np.ndarray:
        assert self.gate.wait(timeout=10)
        return self.inner.step(x)


def test_ramp_without_waiting_holds_while_the_model_is_late_then_joins_its_ramp():
    import time

    model = Gated()
    leader = ModelLeader(
        model, "vfil", 1.0, threaded=True, interpolation="ramp", wait_for_model=False
    )
    start = follower(0)
    leader.start(start)
    try:
        first = leader.command(0, start).theta.copy()  # model step 0: input sent
        held = leader.command(1, start).theta.copy()  # output 0 not there yet: hold
        assert leader.deferred_model_steps == 1 and leader.late_model_steps == 0
        np.testing.assert_array_equal(held, first)
        model.gate.set()
        deadline = time.monotonic() + 10
        while not leader._pending.done() and time.monotonic() < deadline:
            time.sleep(0.001)
        steps = leader.scheduler.next_step_control_step
        joined = leader.command(2, start).theta.copy()
        target = model.inner.outputs[0][21:28]
        np.testing.assert_allclose(joined, first + (target - first) * 2 / steps)
        for k in range(3, steps):
            leader.command(k, start)
        np.testing.assert_allclose(leader.command(steps, start).theta, target)  # on time
        assert leader.late_model_steps == 0
    finally:
        leader.close()


def test_pose_leader_reaches_the_pose_at_rest_along_minimum_jerk() -> None:
    """θ goes from the follower's angles to the pose in exactly ``duration_s``, ω is its
    derivative (zero at both ends), no force, and the pose is held after."""
    start = np.linspace(-0.5, 0.5, 7)
    pose = np.array([0.0, -0.0104, -1.7048, 0.0, -1.4263, 0.0, 0.3])
    leader = PoseLeader(pose, duration_s=1.0, control_period_s=0.002)
    leader.start(JointState(start, np.zeros(7), np.zeros(7)))
    states = [leader.command(k, None) for k in range(0, 601)]  # type: ignore[arg-type]
    theta = np.array([s.theta for s in states])
    omega = np.array([s.omega for s in states])
    np.testing.assert_array_equal(theta[0], start)
    np.testing.assert_allclose(theta[500], pose, atol=1e-15)
    np.testing.assert_array_equal(theta[600], theta[500])
    assert np.abs(omega[[0, 500, 600]]).max() == 0.0
    numeric = np.gradient(theta, 0.002, axis=0)[1:499]
    np.testing.assert_allclose(omega[1:499], numeric, atol=1e-4 * np.abs(pose - start).max())
    # the minimum-jerk peak speed: 1.875 × distance / duration, at half time
    np.testing.assert_allclose(omega[250], 1.875 * (pose - start), rtol=1e-12)
    assert all(not s.tau.any() for s in states)
    with pytest.raises(ValueError, match="7 finite angles"):
        PoseLeader(np.zeros(6))
    with pytest.raises(ValueError, match="duration_s=0"):
        PoseLeader(pose, duration_s=0)
