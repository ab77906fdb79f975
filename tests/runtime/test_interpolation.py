"""Command interpolation between model steps: hold as the paper, ramp on time, predictive ahead."""

from pathlib import Path

import numpy as np
import pytest

from vfil.control.joint import JointState
from vfil.runtime.interpolation import RuntimeConfig, parse_lead
from vfil.runtime.leaders import ModelLeader, follower_lag_s
from vfil.runtime.scheduler import ModelStepScheduler

from .test_leaders import Recording, follower


def run(leader: ModelLeader, n: int) -> list[JointState]:
    """Commands of ``n`` control steps, copied (ramp/predictive return views)."""
    leader.start(follower(0))
    out = []
    try:
        for k in range(n):
            c = leader.command(k, follower(k))
            out.append(JointState(c.theta.copy(), c.omega.copy(), c.tau.copy()))
    finally:
        leader.close()
    return out


def todays_hold(outputs_of, f_hz: float, n: int, f0: float = 0.6) -> list[JointState]:
    """Main's ModelLeader.command before interpolation existed, written out for comparison."""
    scheduler = ModelStepScheduler.vfil(f_hz)
    to_model = f0 / f_hz
    from_model = 1.0 / to_model
    current = JointState(follower(0).theta.copy(), np.zeros(7), np.zeros(7))
    pending = None
    commands = []
    for k in range(n):
        if scheduler.tick_event() is not None:
            if pending is not None:
                y = np.asarray(pending, dtype=float)
                current = JointState(y[21:28].copy(), y[28:35] * from_model, y[35:42].copy())
            s = follower(k)
            x = np.concatenate([s.theta, s.omega * to_model, s.tau, [f_hz]])
            pending = outputs_of(x)
        commands.append(current)
    return commands


@pytest.mark.parametrize("threaded", [False, True])
@pytest.mark.parametrize("f_hz", [0.2, 1.4])
def test_hold_is_bit_identical_to_todays_algorithm(f_hz, threaded):
    reference_model = Recording()
    reference_model.reset()
    expected = todays_hold(reference_model.policy.step, f_hz, 1500)
    got = run(ModelLeader(Recording(), "vfil", f_hz, interpolation="hold", threaded=threaded), 1500)
    for e, g in zip(expected, got, strict=True):
        for name in ("theta", "omega", "tau"):
            assert np.array_equal(getattr(e, name), getattr(g, name))


@pytest.mark.parametrize("velocity", ["model", "slope"])
@pytest.mark.parametrize("threaded", [False, True])
@pytest.mark.parametrize("f_hz", [0.2, 0.6, 1.4])
def test_ramp_reaches_each_prediction_exactly_at_the_next_model_step(f_hz, threaded, velocity):
    model = Recording()
    leader = ModelLeader(
        model, "vfil", f_hz, interpolation="ramp", threaded=threaded, velocity_reference=velocity
    )
    commands = run(leader, 2000)
    steps = leader.model_step_control_steps
    hold = run(ModelLeader(Recording(), "vfil", f_hz, interpolation="hold"), 2000)
    for j in range(1, len(steps) - 1):
        k = steps[j]  # model step j: output j − 1 is due now, exactly
        y = model.outputs[j - 1]
        assert np.array_equal(commands[k].theta, y[21:28])
        assert np.array_equal(commands[k].tau, y[35:42])
        assert np.array_equal(commands[k].theta, hold[k].theta)  # where hold applies it
        # In between: on the straight line from output j − 1 to output j.
        n = steps[j + 1] - k
        for i in range(1, n):
            s = i / n
            np.testing.assert_allclose(
                commands[k + i].theta,
                y[21:28] + s * (model.outputs[j][21:28] - y[21:28]),
                rtol=0,
                atol=1e-12,
            )
            if velocity == "slope":  # ω is the slope of the segment (rad/s)
                expected = (model.outputs[j][21:28] - y[21:28]) / (n * 0.002)
            else:  # the predicted ω × f/f0, on the same line in time as θ
                w0, w1 = y[28:35] * f_hz / 0.6, model.outputs[j][28:35] * f_hz / 0.6
                expected = w0 + s * (w1 - w0)
            np.testing.assert_allclose(commands[k + i].omega, expected, rtol=1e-9, atol=1e-9)
        assert np.allclose(commands[k].omega, hold[k].omega) == (velocity == "model")


def test_ramp_starts_from_the_start_pose():
    leader = ModelLeader(Recording(), "vfil", 0.6, interpolation="ramp")
    commands = run(leader, 30)
    assert np.array_equal(commands[0].theta, follower(0).theta)
    assert np.array_equal(commands[0].omega, np.zeros(7))


@pytest.mark.parametrize("velocity", ["model", "slope"])
@pytest.mark.parametrize("f_hz", [0.2, 1.0])
def test_predictive_ramps_to_the_prediction_extrapolated_one_period(f_hz, velocity):
    model = Recording()
    leader = ModelLeader(
        model, "vfil", f_hz, interpolation="predictive", velocity_reference=velocity
    )
    commands = run(leader, 2000)
    steps = leader.model_step_control_steps
    p = [y[21:28] for y in model.outputs]
    w = [y[28:35] * f_hz / 0.6 for y in model.outputs]  # predicted ω in real time (rad/s)

    def extrapolated(j: int) -> np.ndarray:
        if velocity == "slope":
            return 2 * p[j] - p[j - 1]
        return p[j] + leader.model_period_s * w[j]

    for j in range(2, len(steps) - 1):
        k = steps[j + 1]  # output j is applied here (the paper's timing) ...
        n = steps[j + 2] - k if j + 2 < len(steps) else None
        e_prev, e = extrapolated(j - 1), extrapolated(j)
        np.testing.assert_allclose(commands[k].theta, e_prev, atol=1e-12)  # continuous
        if n is not None:
            mid = k + n // 2
            s = (n // 2) / n
            np.testing.assert_allclose(commands[mid].theta, e_prev + s * (e - e_prev), atol=1e-12)
            if velocity == "slope":
                np.testing.assert_allclose(
                    commands[mid].omega, (e - e_prev) / (n * 0.002), atol=1e-9
                )
            else:
                np.testing.assert_allclose(
                    commands[mid].omega, w[j - 1] + s * (w[j] - w[j - 1]), atol=1e-9
                )
        if j > 8:
            break


def test_predictive_is_on_time_for_motion_at_constant_velocity():
    """A model whose predicted leader moves at constant velocity: the command follows it."""

    class Ramp:
        def reset(self) -> None:
            self.j = 0

        def step(self, x: np.ndarray) -> np.ndarray:
            self.j += 1
            y = np.zeros(42)
            y[21:28] = 0.1 * self.j  # predicts θ = 0.1 rad per model step at step j + 1
            y[28:35] = 0.1 / 0.04  # and its velocity, in normalized time (rad/s)
            return y

    f_hz = 0.6  # T_m = 40 ms = 20 control steps: output j (predicting step j + 1) = 0.1 (j + 1)
    cases = [("hold", "model", 19 / 40)]
    cases += [(m, v, 0.0) for m in ("ramp", "predictive") for v in ("model", "slope")]
    for mode, velocity, late in cases:
        leader = ModelLeader(Ramp(), "vfil", f_hz, interpolation=mode, velocity_reference=velocity)
        commands = run(leader, 400)
        k = np.arange(100, 400)
        ideal = 0.1 * k / 20  # the predicted trajectory at the control steps (rad)
        lag = (ideal - np.array([commands[i].theta[0] for i in k])) / 0.1  # in model periods
        assert abs(lag.mean() - late) < 0.03, (mode, lag.mean())


@pytest.mark.parametrize("velocity", ["model", "slope"])
@pytest.mark.parametrize("mode", ["hold", "ramp", "predictive"])
def test_lead_extrapolates_the_command_along_its_velocity(mode, velocity):
    lead = 0.007
    kw = {"interpolation": mode, "velocity_reference": velocity}
    base = run(ModelLeader(Recording(), "vfil", 1.0, **kw), 600)
    led = run(ModelLeader(Recording(), "vfil", 1.0, lead_s=lead, **kw), 600)
    for a, b in zip(base, led, strict=True):
        np.testing.assert_allclose(b.theta, a.theta + lead * a.omega, atol=1e-12)
        np.testing.assert_array_equal(b.omega, a.omega)
        np.testing.assert_array_equal(b.tau, a.tau)
    assert any(np.abs(b.theta - a.theta).max() > 1e-6 for a, b in zip(base, led, strict=True))


def test_follower_prediction_error_is_scored_against_the_next_input():
    model = Recording()
    leader = ModelLeader(model, "vfil", 1.0, interpolation="ramp")
    run(leader, 600)
    rms = leader.follower_prediction_rms()
    x = np.array(model.inputs[1:])
    y = np.array(model.outputs[:-1])
    d = x[:, :21] - y[:, :21]
    assert rms["n"] == len(d)
    np.testing.assert_allclose(rms["theta_rad"], np.sqrt(np.mean(d[:, 0:7] ** 2)))
    np.testing.assert_allclose(rms["omega_rad_s"], np.sqrt(np.mean(d[:, 7:14] ** 2)) * 1.0 / 0.6)
    np.testing.assert_allclose(rms["tau_nm"], np.sqrt(np.mean(d[:, 14:21] ** 2)))
    assert leader.diagnostics()["interpolation"] == "ramp"


def test_runtime_config_refuses_bad_values_by_name():
    with pytest.raises(ValueError, match="interpolation='linear'"):
        RuntimeConfig(interpolation="linear")
    with pytest.raises(ValueError, match="lead"):
        RuntimeConfig(lead=float("nan"))
    with pytest.raises(ValueError, match="lead"):
        RuntimeConfig(lead="auto")
    with pytest.raises(ValueError, match="interpolation"):
        ModelLeader(Recording(), "vfil", 0.6, interpolation="linear")
    with pytest.raises(ValueError, match="velocity_reference='fd'"):
        RuntimeConfig(velocity_reference="fd")
    assert parse_lead("measured") == "measured"
    assert parse_lead("none") == 0.0
    assert parse_lead("5ms") == pytest.approx(0.005)
    assert parse_lead("0.004") == pytest.approx(0.004)
    with pytest.raises(ValueError, match="--lead"):
        parse_lead("soon")


def test_sources_give_each_trial_its_lead():
    from vfil.eval.protocol import Sources
    from vfil.eval.trial import TrialConfig, TrialSpec

    fixed = Sources(runtime=RuntimeConfig(lead=0.004))
    assert fixed.lead_for(0.1, 1.4) == 0.004
    specs = [TrialSpec("vfil", 0.1, 1.4, 0, 1)]
    assert fixed.with_measured_leads(specs, TrialConfig()) is fixed  # nothing to measure
    measured = Sources(runtime=RuntimeConfig(lead="measured"), leads_s=((0.1, 1.4, 0.007),))
    assert measured.lead_for(0.1, 1.4) == 0.007
    assert measured.lead_for(0.15, 1.4) is None
    assert measured.with_measured_leads(specs, TrialConfig()) is measured  # already known
    with pytest.raises(ValueError, match="--data DIR"):
        Sources(vfil_checkpoint="x", runtime=RuntimeConfig(lead="measured")).check(("vfil",))
    # check() also opens each checkpoint (before any trial): a missing one is refused there.
    with pytest.raises(ValueError, match=r"checkpoint manifest x/checkpoint\.json does not exist"):
        Sources(vfil_checkpoint=Path("x"), runtime=RuntimeConfig(lead=0.0)).check(("vfil",))


@pytest.mark.parametrize(
    ("f_hz", "fed"), [(0.2, 0.4), (0.4, 0.4), (0.55, 0.55), (0.8, 0.8), (1.4, 0.8)]
)
def test_clamped_label_input_feeds_the_trained_range_and_keeps_the_clock(f_hz, fed):
    """The label input is f clipped to the training labels; the schedule and ω scaling stay f's."""
    clamped, plain = Recording(), Recording()
    a = ModelLeader(clamped, "vfil", f_hz, label_range_hz=(0.4, 0.8))
    b = ModelLeader(plain, "vfil", f_hz)
    run(a, 800)
    run(b, 800)
    assert a.model_step_control_steps == b.model_step_control_steps  # the clock runs at f
    xc, xp = np.array(clamped.inputs), np.array(plain.inputs)
    assert np.all(xc[:, 21] == fed) and np.all(xp[:, 21] == f_hz)
    np.testing.assert_array_equal(xc[:, :21], xp[:, :21])  # θ, ω × f0/f, τ untouched
    leader = ModelLeader(Recording(), "cfil", f_hz, label_range_hz=(0.4, 0.8))
    assert leader.diagnostics()["label_input_hz"] == fed


def test_label_input_settings_are_checked_and_recorded():
    with pytest.raises(ValueError, match="label_input='nearest'"):
        RuntimeConfig(label_input="nearest")
    with pytest.raises(ValueError, match="label_range_hz"):
        ModelLeader(Recording(), "vfil", 0.6, label_range_hz=(0.8, 0.4))
    with pytest.raises(ValueError, match="label_range_hz"):
        ModelLeader(Recording(), "vfil", 0.6, label_range_hz=(0.0, 0.4))
    assert RuntimeConfig().to_dict()["label_input"] == "commanded"
    assert RuntimeConfig(label_input="clamped").to_dict()["label_input"] == "clamped"


class Expecting:
    """A policy that expects the follower ``ahead_s`` further along its velocity at the next
    model step than it is now (θ + ahead·ω, ω in real time); the leader it predicts is still."""

    def __init__(self, ahead_s: float, f_hz: float, f0: float = 0.6) -> None:
        self.ahead_s, self.from_model = ahead_s, f_hz / f0

    def reset(self) -> None:
        pass

    def step(self, x: np.ndarray) -> np.ndarray:
        y = np.zeros(42)
        y[0:7] = x[0:7] + self.ahead_s * x[7:14] * self.from_model
        y[7:14], y[21:28] = x[7:14], x[0:7]
        return y


def test_follower_lag_is_the_least_squares_shift_along_the_velocity():
    rng = np.random.default_rng(3)
    omega = rng.normal(size=7)
    assert follower_lag_s(-0.012 * omega, omega) == pytest.approx(0.012)
    assert follower_lag_s(0.004 * omega, omega) == pytest.approx(-0.004)
    assert follower_lag_s(np.ones(7), np.full(7, 1e-3)) is None  # still: no estimate
    assert follower_lag_s(np.ones(7), np.full(7, np.nan)) is None


@pytest.mark.parametrize("periods", [1.0, 4.0])
@pytest.mark.parametrize("mode", ["hold", "ramp", "predictive"])
@pytest.mark.parametrize("trail_s", [0.005, -0.004])
def test_adapted_lead_integrates_how_far_the_follower_trails_the_prediction(mode, trail_s, periods):
    f_hz = 1.0
    period = 0.6 / (25.0 * f_hz)  # model period T_m (s)
    # The follower really moves T_m·ω per model step; the model expects T_m + trail_s.
    leader = ModelLeader(
        Expecting(period + trail_s, f_hz),
        "vfil",
        f_hz,
        interpolation=mode,
        lead_s=0.002,
        adapt_lead=periods,
    )
    run(leader, 600)
    d = leader.diagnostics()
    updates = d["lead_updates"]
    assert updates == len(leader.model_step_control_steps) - 1
    # Each update adds f0/(F·periods) of the trailing distance (to first order in T_m here).
    expected = 0.002 + updates * 0.6 / (25.0 * periods) * trail_s
    assert d["lead_s"] == 0.002
    assert d["lead_final_s"] == pytest.approx(expected, rel=0.05)
    assert leader.lead_s == d["lead_final_s"]
    leader.start(follower(0))  # a new trial starts from the configured lead again
    assert leader.lead_s == 0.002


def test_lead_is_left_alone_without_adapt_lead():
    leader = ModelLeader(Expecting(0.05, 1.0), "vfil", 1.0, lead_s=0.002)
    run(leader, 600)
    assert leader.lead_s == 0.002
    assert "lead_final_s" not in leader.diagnostics()
    assert RuntimeConfig().to_dict()["adapt_lead"] == 0.0
    assert RuntimeConfig(adapt_lead=2.0).to_dict()["adapt_lead"] == 2.0
    for bad in ("yes", True, -1.0, float("inf")):
        with pytest.raises(ValueError, match="adapt_lead"):
            RuntimeConfig(adapt_lead=bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="adapt_lead"):
        ModelLeader(Expecting(0.05, 1.0), "vfil", 1.0, adapt_lead=float("nan"))
