"""The tempo servo: stroke periods from turning points, the clock gain, VFIL's retimed clock."""

import math

import numpy as np
import pytest
import torch

from vfil.control.joint import JointState
from vfil.model import F2FL, ChannelScaler, ModelConfig, StepPolicy
from vfil.runtime.interpolation import RuntimeConfig
from vfil.runtime.leaders import ModelLeader
from vfil.runtime.scheduler import ModelStepScheduler
from vfil.runtime.tempo import TempoServo
from vfil.timebase import model_period_s

TS = 0.002


def stroke(f_hz: float, n: int, amplitude: float = 0.15, phase: float = 0.3) -> np.ndarray:
    return amplitude * np.sin(2 * math.pi * f_hz * TS * np.arange(n) + phase)


def feed(servo: TempoServo, angles: np.ndarray) -> None:
    for k, a in enumerate(angles):
        servo.observe(k, float(a))


def test_each_period_moves_log_g_by_gain_times_its_log_error() -> None:
    # A stroke 5 % slow at 1.0 Hz: every period measured is 1/0.95 s (to one control period).
    servo = TempoServo(1.0, 0.5, TS)
    feed(servo, stroke(0.95, 2500))  # 4.75 cycles: max-max and min-min periods from the 2nd on
    assert servo.periods >= 5 and servo.ignored == 0
    per_period = 0.5 * math.log(1 / 0.95)
    assert math.log(servo.g) == pytest.approx(servo.periods * per_period, rel=0.01)
    fast = TempoServo(1.0, 0.5, TS)
    feed(fast, stroke(1.05, 2500))
    assert fast.g < 1 and math.log(fast.g) == pytest.approx(
        fast.periods * 0.5 * math.log(1 / 1.05), rel=0.01
    )


def test_a_first_gain_moves_the_first_period_alone() -> None:
    # 10 % slow at 0.5 Hz (an open-loop stroke: g does not act on it): the first accepted
    # period moves log g by first_gain × its log error, every later one by gain × its own.
    step = math.log(1 / 0.9)
    for n, periods in ((2000, 1), (3000, 3)):  # 1.8 and 2.7 cycles
        plain, quick = TempoServo(0.5, 0.5, TS), TempoServo(0.5, 0.5, TS, first_gain=1.0)
        feed(plain, stroke(0.45, n))
        feed(quick, stroke(0.45, n))
        assert plain.periods == quick.periods == periods
        assert math.log(plain.g) == pytest.approx(periods * 0.5 * step, rel=0.02)
        assert math.log(quick.g) == pytest.approx(step + (periods - 1) * 0.5 * step, rel=0.02)
    with pytest.raises(ValueError, match="first_gain"):
        TempoServo(0.5, 0.5, TS, first_gain=1.5)
    with pytest.raises(ValueError, match="tempo_first_gain"):
        RuntimeConfig(tempo_first_gain=-0.5)


def test_on_tempo_keeps_g_at_one_and_noise_inside_the_band_is_no_turning_point() -> None:
    rng = np.random.default_rng(0)
    servo = TempoServo(0.6, 0.5, TS)
    angles = stroke(0.6, 10_000) + rng.uniform(-0.012, 0.012, 10_000)  # band 0.1 rad
    feed(servo, angles)
    # 12 cycles: 23-24 turning points, 21-22 periods (the first of each kind starts none),
    # none spurious.
    assert 23 <= servo.turns <= 24 and servo.turns == servo.periods + 2
    assert 20 <= servo.periods <= 22
    assert servo.g == pytest.approx(1.0, abs=0.01)
    noisy = TempoServo(0.6, 0.5, TS, hysteresis_rad=0.002)  # a band inside the noise
    feed(noisy, angles)
    assert noisy.ignored > 10  # turning points on noise: implausibly short periods, ignored


def test_swings_smaller_than_the_band_never_move_the_clock() -> None:
    # The approach and grasp swing the base yaw by <= 0.07 rad peak to peak, at any rhythm.
    servo = TempoServo(1.0, 0.5, TS)
    feed(servo, stroke(1.3, 10_000, amplitude=0.035))
    assert servo.periods == servo.ignored == servo.turns == 0 and servo.g == 1.0


def test_implausible_periods_are_ignored_and_g_is_bounded() -> None:
    servo = TempoServo(1.4, 1.0, TS)
    feed(servo, stroke(0.5, 5000))  # 2 s periods against 0.714 s: beyond the factor 2
    assert servo.periods == 0 and servo.ignored > 0 and servo.g == 1.0
    bounded = TempoServo(1.0, 1.0, TS, limit=1.2)
    feed(bounded, stroke(0.7, 10_000))
    assert bounded.g == pytest.approx(1.2)
    default = TempoServo(1.0, 1.0, TS)  # a stroke 1.67 x too slow, whatever g: the bound, 2, holds
    feed(default, stroke(0.6, 10_000))
    assert default.limit == 2.0 and default.g == pytest.approx(2.0)
    with pytest.raises(ValueError):
        TempoServo(1.0, 0.0, TS)
    with pytest.raises(ValueError):
        TempoServo(1.0, 1.5, TS)
    with pytest.raises(ValueError):
        TempoServo(0.0, 0.5, TS)


@pytest.mark.parametrize("slowness", [0.9, 1.1])
def test_in_closed_loop_the_servo_brings_the_stroke_to_the_command(slowness: float) -> None:
    # A plant that strokes at slowness × (the clock's frequency f g): the servo settles at
    # g = 1/slowness and the stroke's period at 1/f.
    f = 1.4
    servo = TempoServo(f, 0.5, TS)
    phase, angles = 0.0, []
    for k in range(15_000):
        servo.observe(k, 0.15 * math.sin(phase))
        angles.append(phase)
        phase += 2 * math.pi * slowness * f * servo.g * TS
    assert servo.g == pytest.approx(1 / slowness, rel=0.01)
    last_cycles = (angles[-1] - angles[-2500]) / (2 * math.pi)
    assert last_cycles / (2499 * TS) == pytest.approx(f, rel=0.01)


def test_retime_moves_the_schedule_from_the_latest_step_on() -> None:
    s = ModelStepScheduler.vfil(1.0)  # T_m = 24 ms = 12 control steps
    fired = [k for k in range(100) if s.tick()]
    assert fired == list(range(0, 100, 12))
    s.retime(0.018)  # 9 control steps, from step 8 (control step 96) on
    assert s.next_step_control_step == 105
    more = [k for k in range(100, 200) if s.tick()]
    assert more == list(range(105, 200, 9))
    assert s.control_step_of(8) == 96
    with pytest.raises(ValueError, match="before the latest retime"):
        s.control_step_of(7)
    np.testing.assert_array_equal(s.schedule(200), [96, *more])
    assert s.fires_at(105) and not s.fires_at(104)
    s.reset()
    assert s.model_period_s == pytest.approx(0.024)
    assert [k for k in range(100) if s.tick()] == fired


def test_retime_keeps_the_mean_period_exact_without_drift() -> None:
    s = ModelStepScheduler.vfil(1.4)
    fired = [k for k in range(1000) if s.tick()]
    period = model_period_s(1.4 * 1.06)
    s.retime(period)
    start, events = fired[-1], []
    for _ in range(1000, 101_000):
        e = s.tick_event()
        if e is not None:
            events.append(e)
            assert -1e-9 <= e.time_s - e.ideal_time_s < TS + 1e-9  # never early, < ts late
    # n periods of T_m after the anchor, to well under a control period
    n = len(events)
    ideal_end = start * TS + n * period  # the anchor is within a control period of its step
    assert abs(events[-1].ideal_time_s - ideal_end) < TS
    assert (events[-1].ideal_time_s - events[0].ideal_time_s) / (n - 1) == pytest.approx(
        period, rel=1e-7
    )


def test_retime_before_the_first_step_replaces_the_period() -> None:
    s = ModelStepScheduler.vfil(0.6)
    s.retime(0.02)
    assert [k for k in range(50) if s.tick()] == list(range(0, 50, 10))


class Recording:
    def __init__(self) -> None:
        torch.manual_seed(0)
        rng = np.random.default_rng(0)
        scaler = ChannelScaler.fit(rng.normal(size=(200, 22)), rng.normal(size=(200, 42)))
        self.policy = StepPolicy(F2FL(ModelConfig.preset("smoke")), scaler)
        self.inputs: list[np.ndarray] = []

    def reset(self) -> None:
        self.policy.reset()

    def step(self, x: np.ndarray) -> np.ndarray:
        self.inputs.append(x.copy())
        return self.policy.step(x)


def slow_follower(k: int, f_hz: float) -> JointState:
    """The base yaw strokes at f_hz; the other joints still."""
    theta = np.zeros(7)
    omega = np.zeros(7)
    w = 2 * math.pi * f_hz
    theta[0] = 0.15 * math.sin(w * TS * k)
    omega[0] = 0.15 * w * math.cos(w * TS * k)
    return JointState(theta, omega, np.zeros(7))


@pytest.mark.parametrize("interpolation", ["hold", "ramp", "predictive"])
def test_model_leader_speeds_its_clock_when_the_stroke_runs_slow(interpolation: str) -> None:
    f, f0 = 1.0, 0.6
    model = Recording()
    leader = ModelLeader(model, "vfil", f, interpolation=interpolation, tempo_gain=0.5)
    leader.start(slow_follower(0, 0.9))
    for k in range(6000):  # 12 s: 10 periods of the slow stroke
        leader.command(k, slow_follower(k, 0.9))
    tempo = leader.diagnostics()["tempo"]
    assert tempo["periods"] >= 12
    g = tempo["g_final"]
    assert g > 1.1  # open loop (the follower does not answer): g integrates the 10 % error
    steps = np.diff(leader.model_step_control_steps[-20:])
    assert steps.mean() * TS == pytest.approx(model_period_s(f * g), rel=0.05)
    # the model sees ω in the retimed normalized time
    k_last = leader.model_step_control_steps[-1]
    np.testing.assert_allclose(
        model.inputs[-1][7], slow_follower(k_last, 0.9).omega[0] * f0 / (f * g), rtol=1e-9
    )
    assert model.inputs[-1][21] == f  # the label input stays the command
    leader.start(slow_follower(0, 0.9))  # a new trial starts from g = 1
    assert leader.model_period_s == pytest.approx(model_period_s(f))


def test_without_the_servo_nothing_changes_and_cfil_refuses_it() -> None:
    a, b = Recording(), Recording()
    plain = ModelLeader(a, "vfil", 1.4, interpolation="ramp")
    same = ModelLeader(b, "vfil", 1.4, interpolation="ramp", tempo_gain=0.0)
    for leader in (plain, same):
        leader.start(slow_follower(0, 1.2))
    for k in range(3000):
        x = plain.command(k, slow_follower(k, 1.2))
        y = same.command(k, slow_follower(k, 1.2))
        np.testing.assert_array_equal(x.theta, y.theta)
    assert "tempo" not in plain.diagnostics()
    with pytest.raises(ValueError, match="CFIL"):
        ModelLeader(Recording(), "cfil", 1.0, tempo_gain=0.5)
    with pytest.raises(ValueError):
        RuntimeConfig(tempo_gain=1.5)
    with pytest.raises(ValueError):
        RuntimeConfig(tempo_joint=7)
    assert RuntimeConfig(tempo_gain=0.5).to_dict()["tempo_gain"] == 0.5


def test_an_adapted_lead_keeps_the_servos_and_the_guards_diagnostics() -> None:
    leader = ModelLeader(
        Recording(), "vfil", 1.0, tempo_gain=0.5, adapt_lead=2.0, offset_limit_rad=np.full(7, 0.01)
    )
    leader.start(slow_follower(0, 0.9))
    for k in range(3000):
        leader.command(k, slow_follower(k, 0.9))
    diagnostics = leader.diagnostics()
    assert {"tempo", "guarded_steps", "lead_final_s", "lead_mean_s"} <= diagnostics.keys()
    assert diagnostics["tempo"]["periods"] > 0 and diagnostics["lead_updates"] > 0
