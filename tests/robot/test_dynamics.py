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
