"""Joint control maths, checked on an ideal rigid joint integrated exactly (no simulator)."""

import math

import numpy as np
import pytest

from vfil.control.bilateral import BilateralController, FollowerController
from vfil.control.joint import JointController, JointGains, JointState

T = 0.002
N = 3


def gains(**overrides) -> JointGains:
    base = dict(
        nominal_inertia=(0.05, 0.1, 0.01),
        kp=(400.0,) * N,
        kd=(40.0,) * N,
        kf=(1.0,) * N,
        dob_cutoff_rad_s=(40.0,) * N,
        rfob_cutoff_rad_s=(40.0,) * N,
        velocity_cutoff_rad_s=(60.0,) * N,
        torque_limit_nm=(3.0, 8.0, 3.0),
        viscous_friction=(0.0,) * N,
        coulomb_friction_nm=(0.0,) * N,
    )
    base.update(overrides)
    return JointGains(**base)


def no_gravity(theta: np.ndarray) -> np.ndarray:
    return np.zeros_like(theta)


class IdealJoint:
    """J·θ̈ = τ_motor + τ_ext − gravity(θ), integrated with a fine semi-implicit Euler step."""

    def __init__(self, inertia, gravity=no_gravity, substeps=20):
        self.J = np.asarray(inertia, dtype=float)
        self.gravity = gravity
        self.theta = np.zeros_like(self.J)
        self.omega = np.zeros_like(self.J)
        self.substeps = substeps

    def advance(self, tau_motor, tau_ext):
        h = T / self.substeps
        for _ in range(self.substeps):
            acc = (tau_motor + tau_ext - self.gravity(self.theta)) / self.J
            self.omega = self.omega + h * acc
            self.theta = self.theta + h * self.omega


def test_pseudo_derivative_of_a_ramp_converges_to_its_slope():
    ctrl = JointController(gains(), T, no_gravity)
    slope = np.array([0.3, -1.2, 2.0])
    for k in range(1000):
        ctrl.observe(slope * k * T)
    np.testing.assert_allclose(ctrl.omega[0], slope, rtol=1e-9)


def test_dob_estimates_a_constant_disturbance_and_position_holds():
    g = gains()
    ctrl = JointController(g, T, no_gravity)
    plant = IdealJoint(g.nominal_inertia)
    disturbance = np.array([0.4, -1.0, 0.2])  # external torque on the joint, N·m
    for _ in range(1500):
        ctrl.observe(plant.theta)
        tau = ctrl.command(ctrl.position_control(np.zeros((1, N))))[0]
        plant.advance(tau, disturbance)
    np.testing.assert_allclose(ctrl.tau_dis[0], -disturbance, atol=1e-4)
    np.testing.assert_allclose(plant.theta, 0.0, atol=1e-4)


def test_rfob_removes_modelled_gravity_and_friction():
    mass_arm = np.array([0.0, 1.5, 0.3])  # N·m of gravity at sin θ = 1

    def gravity(theta):
        return mass_arm * np.sin(theta)

    g = gains(viscous_friction=(0.05, 0.05, 0.05))
    ctrl = JointController(g, T, gravity)
    plant = IdealJoint(g.nominal_inertia, gravity=lambda th: gravity(th))
    external = np.array([0.25, -0.5, 0.1])
    target = np.array([0.2, 0.6, -0.4])
    for _ in range(1500):
        ctrl.observe(plant.theta)
        tau = ctrl.command(ctrl.position_control(target[None]))[0]
        plant.advance(tau, external - 0.05 * plant.omega)
    np.testing.assert_allclose(ctrl.tau_res[0], -external, atol=2e-3)
    assert abs(ctrl.tau_dis[0, 1] - (gravity(plant.theta)[1] - external[1])) < 2e-3


def test_command_saturates_at_the_torque_limit():
    g = gains()
    ctrl = JointController(g, T, no_gravity)
    ctrl.observe(np.zeros(N))
    tau = ctrl.command(np.full((1, N), 1e6))
    np.testing.assert_allclose(tau[0], g.torque_limit_nm)
    np.testing.assert_allclose(ctrl.tau_ref[0], g.torque_limit_nm)  # the DOB sees the clip


def test_four_channel_law_splits_into_position_and_force_modes():
    g = gains()
    bil = BilateralController(g, T, no_gravity)
    bil.reset(np.zeros(N), np.zeros(N))
    j = bil.joints
    j.theta[:] = [[0.1, 0.2, 0.3], [0.0, 0.25, 0.1]]
    j.omega[:] = [[0.0, 1.0, 0.0], [0.5, 0.0, 0.0]]
    j.tau_res[:] = [[0.2, -0.1, 0.0], [0.1, 0.3, -0.2]]
    other = JointState(j.theta[::-1].copy(), j.omega[::-1].copy(), j.tau_res[::-1].copy())
    acc = j.four_channel(other)
    J = np.asarray(g.nominal_inertia)
    common = acc[0] + acc[1]
    np.testing.assert_allclose(common, -np.asarray(g.kf) / J * j.tau_res.sum(axis=0))
    diff = acc[1] - acc[0]
    expected = np.asarray(g.kp) * (j.theta[0] - j.theta[1]) + np.asarray(g.kd) * (
        j.omega[0] - j.omega[1]
    )
    np.testing.assert_allclose(diff, expected)


def test_follower_refuses_non_finite_leader_state():
    ctrl = FollowerController(gains(), T, no_gravity)
    ctrl.reset(np.zeros(N))
    ctrl.observe(np.zeros(N))
    bad = JointState(np.array([0.0, math.nan, 0.0]), np.zeros(N), np.zeros(N))
    with pytest.raises(ValueError, match="leader state 'theta' is not finite"):
        ctrl.command(bad)


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("kp", (1.0, -1.0, 1.0), "JointGains.kp"),
        ("nominal_inertia", (0.1, 0.0, 0.1), "JointGains.nominal_inertia"),
        ("dob_cutoff_rad_s", (40.0, 40.0), "expected 3 values"),
        ("kd", (1.0, math.inf, 1.0), "JointGains.kd"),
    ],
)
def test_gains_refuse_bad_values(field, value, message):
    with pytest.raises(ValueError, match=message):
        gains(**{field: value})
