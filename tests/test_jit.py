"""The compiled 500 Hz path (vfil.jit, control/robot kernels, the supervisor's envelope) gives
bit-identical results to the NumPy path it replaces: whole runs, and each kernel on inputs with
NaN, ±inf, saturation, holds and quantization."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from test_rig_fast_path import drive
from vfil import jit
from vfil.control.joint import JointController, JointState
from vfil.rig import Rig
from vfil.robot.crane_x7 import ArmParameters
from vfil.robot.dynamics import GravityModel
from vfil.robot.interface import UnsafeCommandError
from vfil.robot.sim import BilateralSim
from vfil.supervisor import Supervisor, SupervisorStop
from vfil.teleop.scripted import demo_rig_config

pytestmark = pytest.mark.skipif(not jit.AVAILABLE, reason="numba is not importable")


@pytest.fixture
def paths(monkeypatch):
    """Runs a function under the NumPy path and under the compiled path; returns both results."""

    def both(run):
        monkeypatch.setattr(jit, "ENABLED", False)
        slow = run()
        monkeypatch.setattr(jit, "ENABLED", True)
        fast = run()
        return slow, fast

    return both


def test_numba_is_installed_and_the_compiled_path_is_the_default():
    assert jit.AVAILABLE and jit.ENABLED  # VFIL_NO_JIT unset: the speed users get


def test_a_teleoperated_run_is_bit_identical_on_both_paths(paths):
    config = demo_rig_config(seed=4)
    steps = round(4.0 / config.sim.control_period_s)
    slow, fast = paths(lambda: drive(Rig(config), steps))
    assert slow.tobytes() == fast.tobytes()  # also the signs of zeros
    assert np.ptp(fast[:, 0]) > 0.1


def test_the_controller_kernels_match_numpy_on_hostile_inputs(paths):
    rng = np.random.default_rng(0)
    arm = ArmParameters()
    gains = Rig().control.gains(arm)
    gravity = GravityModel(arm, rows=2)
    angles = rng.normal(0.0, 0.3, (40, 2, 7))
    angles[10, 1, 3] = 0.4 + 1e-300  # tiny differences, huge velocities next
    angles[11] *= 50.0
    references = rng.normal(0.0, 50.0, (40, 3, 2, 7))  # saturates the torque
    references[20, 0, 0, 2] = np.nan
    references[30, 2, 1, 5] = np.inf

    def run():
        ctrl = JointController(gains, 0.002, gravity, rows=2)
        rows = []
        for k in range(40):
            ctrl.observe(angles[k])
            written = ctrl.track_into(*references[k])
            parts = (ctrl.theta, ctrl.omega, ctrl.tau_res, ctrl.tau_dis, ctrl.tau_ref)
            rows.append((written, ctrl.acceleration_ref.tobytes(), *(p.tobytes() for p in parts)))
        return rows

    slow, fast = paths(run)
    assert slow == fast
    assert [r[0] for r in fast].count(False) == 2  # the NaN and the inf reference


def test_the_supervisor_envelope_matches_numpy_with_nan_and_breaches(paths):
    rng = np.random.default_rng(1)
    mid = ArmParameters().joint_ranges_rad.mean(axis=1)
    follower = JointState(mid + rng.normal(0, 0.05, 7), rng.normal(0, 0.5, 7), np.zeros(7))
    commands = [
        JointState(follower.theta + rng.normal(0, 0.01, 7), rng.normal(0, 0.3, 7), np.zeros(7))
        for _ in range(6)
    ]
    commands[2].theta[4] = np.nan
    commands[3].omega[1] = 40.0  # too fast
    commands[4].tau[6] = -np.inf

    def run():
        supervisor = Supervisor()
        supervisor.start(follower)
        out = []
        for k, command in enumerate(commands):
            try:
                verdict = "passed" if supervisor.check(k, follower, command) is command else "held"
            except SupervisorStop as e:
                verdict = str(e)
            out.append((verdict, supervisor._deviation.tobytes()))
        return out, dict(supervisor.report.counts)

    slow, fast = paths(run)
    assert slow == fast
    verdicts = [v for v, _ in fast[0]]
    assert verdicts[:2] == ["passed", "passed"] and verdicts[-1] == "passed"
    assert "held" in verdicts and any("non-finite" in v for v in verdicts)


@pytest.mark.parametrize("quantize", [True, False])
def test_the_simulator_kernels_match_numpy_with_holds_noise_and_refusals(paths, quantize):
    config = demo_rig_config(seed=6).sim
    if not quantize:
        config = replace(config, sensors=replace(config.sensors, torque_lsb_nm=(0.0,) * 7))
    commands = np.random.default_rng(2).normal(0.0, 3.0, (30, 2, 7))  # some past the limits
    commands[12, 1, 2] = np.nan
    commands[20, 0] = 1e308  # finite, but their sum overflows: refused by the NumPy check

    def run():
        sim = BilateralSim(config)
        rows = []
        for k in range(30):
            try:
                sim.command_all(commands[k])
            except UnsafeCommandError as e:  # the follower now holds
                rows.append(str(e))
            sim.step()
            rows.append(sim.applied_torque_nm.tobytes() + sim.encoder_angles_rad.tobytes())
        return rows

    slow, fast = paths(run)
    assert slow == fast
    refusals = [r for r in fast if isinstance(r, str)]
    assert any("non-finite" in r for r in refusals) and any("overflows" in r for r in refusals)


def test_a_diverging_world_stops_on_both_paths(paths):
    def run():
        sim = BilateralSim(demo_rig_config(seed=0).sim)
        sim.data.qvel[:] = 1e300
        with pytest.raises(FloatingPointError, match="simulation diverged") as info:
            for _ in range(5):
                sim.step()
        return str(info.value)

    slow, fast = paths(run)
    assert slow == fast
