"""The arm model: kinematics and inertia against the public CRANE-X7 numbers."""

import mujoco
import numpy as np
import pytest

from vfil.robot.crane_x7 import (
    CONTROLLED_JOINTS,
    HOME_AXIS_HEIGHTS_M,
    LINKS,
    ArmParameters,
)
from vfil.robot.scene import armature_for, link_inertia_at_zero_pose, single_arm_mjcf


@pytest.fixture(scope="module")
def arm_at_zero():
    params = ArmParameters()
    model = mujoco.MjModel.from_xml_string(single_arm_mjcf(params, armature_for(params)))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


@pytest.mark.parametrize("joint", ["j1", "j2", "j3", "j4", "j5", "j6", "j7"])
def test_joint_axis_heights_match_reference_home_heights(arm_at_zero, joint):
    model, data = arm_at_zero
    anchor = data.xanchor[model.joint(joint).id]
    assert anchor[2] == pytest.approx(HOME_AXIS_HEIGHTS_M[joint], abs=1e-3)
    assert np.hypot(anchor[0], anchor[1]) < 1e-9


def test_finger_axis_height_matches_reference(arm_at_zero):
    model, data = arm_at_zero
    for finger in ("gripper", "finger_b"):
        assert data.xanchor[model.joint(finger).id][2] == pytest.approx(
            HOME_AXIS_HEIGHTS_M["fingers"], abs=1e-3
        )


def test_moving_mass_matches_description(arm_at_zero):
    model, _ = arm_at_zero
    moving = sum(link.mass_kg for link in LINKS)
    assert moving == pytest.approx(1.430, abs=0.002)
    assert model.body_subtreemass[model.body("shoulder").id] == pytest.approx(moving, rel=1e-6)


def test_armature_brings_zero_pose_inertia_to_nominal():
    params = ArmParameters()
    links = link_inertia_at_zero_pose(params)
    total = links + armature_for(params)
    nominal = np.asarray(params.nominal_inertia)
    # Where the links alone already exceed J_n (j2 at the zero pose), the floor applies.
    reachable = links < nominal - np.asarray(params.min_armature)
    assert reachable.sum() >= 5
    np.testing.assert_allclose(total[reachable], nominal[reachable], rtol=1e-9)
    assert (total >= nominal - 1e-12).all()


def test_servo_limits_xm540_on_joint2_only():
    limits = ArmParameters().torque_limits_nm
    assert limits[CONTROLLED_JOINTS.index("j2")] == pytest.approx(0.8 * 10.6)
    others = np.delete(limits, CONTROLLED_JOINTS.index("j2"))
    np.testing.assert_allclose(others, 0.8 * 4.1)


def test_parameter_table_validation():
    with pytest.raises(ValueError, match="nominal_inertia"):
        ArmParameters(nominal_inertia=(0.1,) * 6)
    with pytest.raises(ValueError, match="viscous_friction"):
        ArmParameters(viscous_friction=(0.1, 0.1, 0.1, 0.1, 0.1, 0.1, float("nan")))
