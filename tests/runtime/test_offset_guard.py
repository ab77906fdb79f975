"""The offset guard: the command's angles kept within a bound of the follower's, per joint."""

import numpy as np
import pytest

from vfil.control.joint import JointState
from vfil.data.dataset import load_dataset
from vfil.eval.protocol import demonstrated_offset_rad
from vfil.runtime.leaders import ModelLeader


class Pushing:
    """A model whose leader θ is always 0.2 rad beyond the follower it was given."""

    def reset(self) -> None:
        pass

    def step(self, x: np.ndarray) -> np.ndarray:
        y = np.zeros(42)
        y[21:28] = x[0:7] + 0.2
        y[28:35] = 0.1
        y[35:42] = 0.5
        return y


def still(k: int) -> JointState:
    """A follower at rest, its joints at different angles."""
    return JointState(np.linspace(-0.3, 0.3, 7), np.zeros(7), np.zeros(7))


@pytest.mark.parametrize("interpolation", ["hold", "ramp", "predictive"])
def test_the_command_stays_within_the_bound_of_the_follower(interpolation: str) -> None:
    limit = np.linspace(0.01, 0.07, 7)
    free = ModelLeader(Pushing(), "vfil", 0.6, interpolation=interpolation)
    guarded = ModelLeader(
        Pushing(), "vfil", 0.6, interpolation=interpolation, offset_limit_rad=limit
    )
    free.start(still(0))
    guarded.start(still(0))
    for k in range(400):
        a = free.command(k, still(k))
        theta, omega, tau = a.theta.copy(), a.omega.copy(), a.tau.copy()
        b = guarded.command(k, still(k))
        expected = still(k).theta + np.clip(theta - still(k).theta, -limit, limit)
        np.testing.assert_array_equal(b.theta, expected)
        np.testing.assert_array_equal(b.omega, omega)  # velocity and torque as the model's
        np.testing.assert_array_equal(b.tau, tau)
    # the model pushes 0.2 rad ahead from its first output on: guarded from then to the end
    first = free.model_step_control_steps[1]
    assert guarded.guarded_steps >= 400 - first - 20
    assert guarded.diagnostics()["guarded_steps"] == guarded.guarded_steps
    assert "guarded_steps" not in free.diagnostics()
    guarded.start(still(0))
    assert guarded.guarded_steps == 0


def test_a_bad_bound_is_refused() -> None:
    for bad in (np.zeros(7), np.full(6, 0.1), np.array([0.1] * 6 + [np.nan])):
        with pytest.raises(ValueError, match="offset_limit_rad"):
            ModelLeader(Pushing(), "vfil", 0.6, offset_limit_rad=bad)


def test_the_demonstrated_offset_is_the_largest_leader_follower_gap(one_demo_dataset) -> None:
    demos = one_demo_dataset(4.0, 11)
    (episode,) = load_dataset(demos)
    gap = np.abs(np.asarray(episode.leader_theta) - np.asarray(episode.follower_theta))
    offset = demonstrated_offset_rad(demos)
    np.testing.assert_array_equal(offset, gap.max(axis=0))
    assert (offset > 0).all() and (offset < 0.1).all()  # a leader a few mrad ahead, not more


def test_the_compiled_guard_gives_the_numpy_bits() -> None:
    from vfil.runtime.kernels import _offset_guard, offset_guard_numpy

    rng = np.random.default_rng(3)
    limit = rng.uniform(0.001, 0.02, 7)
    for scale in (0.001, 0.01, 0.1):
        command, follower = rng.normal(size=7), rng.normal(size=7)
        command = follower + rng.normal(scale=scale, size=7)
        a, b = np.empty(7), np.empty(7)
        clipped = offset_guard_numpy(command, follower, limit, a)
        assert _offset_guard(command, follower, limit, b) == clipped
        np.testing.assert_array_equal(a, b)
        assert clipped == bool((np.abs(command - follower) > limit).any())


class PushingSome(Pushing):
    """Joints 0-3 pushed 0.2 rad beyond the follower, joints 4-6 commanded where it is."""

    def step(self, x: np.ndarray) -> np.ndarray:
        y = super().step(x)
        y[25:28] = x[4:7]
        return y


def test_the_release_narrows_the_bound_of_a_joint_held_at_it_and_resets_each_trial() -> None:
    limit = np.linspace(0.01, 0.07, 7)
    leader = ModelLeader(
        PushingSome(),
        "vfil",
        0.6,
        interpolation="hold",
        offset_limit_rad=limit,
        guard_release_s=0.1,
    )
    leader.start(still(0))
    offsets = []
    for k in range(1000):  # 2 s: twenty time constants
        offsets.append(leader.command(k, still(k)).theta - still(k).theta)
    offsets = np.array(offsets)
    first = leader.model_step_control_steps[1]
    # Held from its first output on: the full bound until held for half the recent time...
    np.testing.assert_allclose(offsets[first + 1, :4], limit[:4], rtol=1e-12)
    # ... then narrower, down to 10 % of it (h -> 1), never below.
    np.testing.assert_allclose(offsets[-1, :4], 0.1 * limit[:4], rtol=1e-6)
    assert (offsets[first + 1 :, :4] >= 0.1 * limit[:4] - 1e-15).all()
    assert (np.diff(offsets[first + 1 :, :4], axis=0) <= 1e-15).all()  # it only narrows here
    np.testing.assert_array_equal(offsets[:, 4:], 0.0)  # where it is: never held, never moved
    np.testing.assert_array_equal(leader._held[4:], 0.0)
    leader.start(still(0))  # a new trial starts with the full bound again
    np.testing.assert_array_equal(leader._held, 0.0)


def test_a_bad_release_is_refused() -> None:
    for bad in (-0.1, float("nan"), float("inf"), 0.001, True):  # 0.001 s: under one period
        with pytest.raises(ValueError, match="guard_release_s"):
            ModelLeader(
                Pushing(), "vfil", 0.6, offset_limit_rad=np.full(7, 0.01), guard_release_s=bad
            )
    with pytest.raises(ValueError, match="guard_release_s"):
        ModelLeader(Pushing(), "vfil", 0.6, guard_release_s=1.0)  # no guard to release


def test_the_compiled_release_gives_the_numpy_bits() -> None:
    from vfil.runtime.kernels import _offset_guard_release, offset_guard_release_numpy

    rng = np.random.default_rng(4)
    limit = rng.uniform(0.001, 0.02, 7)
    held_a, held_b = np.zeros(7), np.zeros(7)
    for k in range(2000):
        follower = rng.normal(size=7)
        command = follower + rng.normal(scale=(0.001, 0.03)[k // 500 % 2], size=7)
        a, b = np.empty(7), np.empty(7)
        clipped = offset_guard_release_numpy(command, follower, limit, held_a, 0.01, a)
        assert _offset_guard_release(command, follower, limit, held_b, 0.01, b) == clipped
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(held_a, held_b)
    assert held_a.min() > 0 and held_a.max() < 1


def test_a_release_until_the_stroke_ends_at_the_tempo_servos_first_turning_point() -> None:
    limit = np.full(7, 0.01)
    leader = ModelLeader(
        Pushing(), "vfil", 0.6, interpolation="hold", offset_limit_rad=limit,
        guard_release_s=0.1, release_until_stroke=True, tempo_gain=0.5,
    )  # fmt: skip
    leader.start(still(0))
    for k in range(1000):  # the approach: no stroke yet, the release narrows every bound
        narrowed = leader.command(k, still(k)).theta - still(k).theta
    np.testing.assert_allclose(narrowed, 0.1 * limit, rtol=1e-6)
    k, yaw = 1000, 0.0
    for step in [0.001] * 200 + [-0.001] * 200:  # the base yaw out 0.2 rad and back: it turns
        yaw += step
        follower = still(k)
        follower.theta[0] = yaw
        offset = leader.command(k, follower).theta - follower.theta
        k += 1
    assert leader._tempo.turns >= 1
    np.testing.assert_allclose(offset[1:], limit[1:], rtol=1e-9)  # the full bound again
    with pytest.raises(ValueError, match="release_until_stroke"):
        ModelLeader(Pushing(), "vfil", 0.6, offset_limit_rad=limit, release_until_stroke=True)
    with pytest.raises(ValueError, match="release_until_stroke"):
        ModelLeader(
            Pushing(),
            "vfil",
            0.6,
            offset_limit_rad=limit,
            guard_release_s=1.0,
            release_until_stroke=True,
        )  # fmt: skip  (no tempo servo)
