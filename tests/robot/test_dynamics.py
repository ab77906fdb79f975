"""The nominal gravity model: one copy per arm, each copy independent of the others."""

import numpy as np
import pytest

from vfil.rig import Rig, RigConfig
from vfil.robot.crane_x7 import ArmParameters
from vfil.robot.dynamics import GravityModel
from vfil.robot.scene import SceneConfig
from vfil.robot.sim import SimConfig


def test_one_copy_gives_the_first_of_two_copies_bit_for_bit():
    rng = np.random.default_rng(0)
    one, two = GravityModel(ArmParameters(), rows=1), GravityModel(ArmParameters(), rows=2)
    for _ in range(50):
        theta = rng.uniform(-1.5, 1.5, size=(2, 7))
        both = two.into(theta, np.empty((2, 7)))
        assert np.array_equal(one.into(theta[:1], np.empty((1, 7))), both[:1])
        assert np.array_equal(two.into(theta[:1], np.empty((1, 7))), both[:1])
    assert np.abs(both).max() > 0.5  # a real load, not zeros


def test_more_rows_than_copies_are_refused():
    with pytest.raises(ValueError, match="built for 1 arm"):
        GravityModel(ArmParameters(), rows=1).into(np.zeros((2, 7)), np.empty((2, 7)))


def test_the_rig_builds_one_copy_per_arm():
    follower_only = SimConfig(scene=SceneConfig(include_leader=False))
    assert Rig(RigConfig(sim=follower_only)).gravity.rows == 1
    assert Rig(RigConfig()).gravity.rows == 2


def test_the_one_call_kernel_matches_the_bindings_bit_for_bit(monkeypatch):
    """The gravity pass that calls MuJoCo from a kernel (vfil.robot.mujoco_c) against the
    same model calling MuJoCo through its Python bindings, on angles past every joint range."""
    from vfil import jit
    from vfil.robot import mujoco_c

    if not jit.ENABLED or mujoco_c.ADDRESSES is None:
        pytest.skip("numba or MuJoCo's shared library is not available")
    rng = np.random.default_rng(3)
    fused, bindings = GravityModel(rows=2), GravityModel(rows=2)
    bindings._handles = None  # the bindings' path, as where the library cannot be found
    largest = 0.0
    for k in (1, 2, 2, 1):
        for _ in range(25):
            theta = rng.uniform(-3.5, 3.5, size=(k, 7))
            a, b = fused.into(theta, np.empty((k, 7))), bindings.into(theta, np.empty((k, 7)))
            assert a.tobytes() == b.tobytes()
            largest = max(largest, float(np.abs(a).max()))
    assert largest > 0.5  # real loads, not zeros
    theta[0, 2] = np.nan  # NaN propagates as through the bindings, raising nothing
    assert np.isnan(fused.into(theta, np.empty((k, 7)))).any()


def test_a_copied_model_uses_its_own_buffers():
    """Addresses belong to one object in one process: a pickled copy binds its own."""
    import pickle

    original = GravityModel(rows=2)
    copy = pickle.loads(pickle.dumps(original))
    if original._handles is not None:
        assert not np.array_equal(copy._handles[3:], original._handles[3:])
    theta = np.random.default_rng(4).uniform(-1.0, 1.0, size=(2, 7))
    expected = original.into(theta, np.empty((2, 7)))
    del original  # its MjData freed: the copy must not write into it
    assert copy.into(theta, np.empty((2, 7))).tobytes() == expected.tobytes()
