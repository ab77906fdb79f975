"""The preallocated 500 Hz bilateral path gives the old loop's numbers bit for bit."""

import hashlib

import mujoco
import numpy as np
import pytest

from loop_testing import ReferenceRig
from vfil.rig import Rig
from vfil.robot.crane_x7 import N_CONTROLLED
from vfil.robot.interface import UnsafeCommandError
from vfil.teleop.scripted import DemoScript, demo_rig_config


def drive(rig, steps: int) -> np.ndarray:
    """The scripted operator (bumps, then a press onto the board) through ``bilateral_step``.

    One row per period: qpos, qvel, both torques returned, the controller's θ, ω, τ̂_res,
    τ̂_dis and the servo torques; works on Rig and ReferenceRig alike.
    """
    script = DemoScript()
    sim, gt = rig.sim, rig.sim.ground_truth
    joints = rig.bilateral.joints if isinstance(rig, Rig) else rig.joints
    rows = []
    for k in range(steps):
        t = k * sim.control_period_s
        tau = script.joint_torques(t, gt.joint_angles(sim.leader), gt.joint_velocities(sim.leader))
        sim.apply_joint_torques(sim.leader, tau)
        sim.apply_tool_force(sim.leader, np.array([0.0, 0.0, -script.press_force(t)]))
        tau_l, tau_f = rig.bilateral_step()
        parts = (sim.data.qpos, sim.data.qvel, tau_l, tau_f, joints.theta, joints.omega)
        parts += (joints.tau_res, joints.tau_dis, sim.applied_torque_nm)
        rows.append(np.concatenate([np.ravel(p) for p in parts]))
    return np.array(rows)


def test_bilateral_fast_path_equals_the_old_loop_bit_for_bit():
    config = demo_rig_config(seed=5)
    steps = round(6.0 / config.sim.control_period_s)  # free-space bumps, then onto the board
    new = drive(Rig(config), steps)
    old = drive(ReferenceRig(config), steps)
    assert np.array_equal(new, old), np.abs(new - old).max()
    assert np.ptp(new[:, 0]) > 0.1  # the arms really moved


def test_bilateral_step_into_is_bilateral_step_without_copies():
    a, b = Rig(demo_rig_config(seed=1)), Rig(demo_rig_config(seed=1))
    for _ in range(200):
        tau_l, tau_f = a.bilateral_step()
        tau = b.bilateral_step_into()
        assert np.array_equal(tau[0], tau_l) and np.array_equal(tau[1], tau_f)
    assert b.bilateral_step_into() is tau  # one buffer, reused
    assert not np.shares_memory(*a.bilateral_step())  # the old entry point still copies


def test_command_all_refuses_like_the_per_arm_commands_and_holds_identically():
    fast, slow = Rig(demo_rig_config(seed=2)), Rig(demo_rig_config(seed=2))
    for rig in (fast, slow):
        for _ in range(50):
            rig.bilateral_step()
    tau = np.full((2, N_CONTROLLED), 0.1)
    tau[1, 3] = np.nan  # the follower's command is bad, the leader's fine
    with pytest.raises(UnsafeCommandError, match=r"follower.*j5"):
        fast.sim.command_all(tau)
    slow.sim.leader.command_joint_torques(tau[0])
    with pytest.raises(UnsafeCommandError, match=r"follower.*j5"):
        slow.sim.follower.command_joint_torques(tau[1])
    assert fast.sim.follower.holding and not fast.sim.leader.holding
    for _ in range(100):  # the servo's hold, then back to torque control
        fast.sim.step()
        slow.sim.step()
    fast.sim.follower.release_hold()
    slow.sim.follower.release_hold()
    for _ in range(50):
        fast.bilateral_step_into()
        slow.bilateral_step()
    assert not fast.sim.follower.holding
    assert np.array_equal(fast.sim.data.qpos, slow.sim.data.qpos)
    assert np.array_equal(fast.sim._command, slow.sim._command)
    with pytest.raises(ValueError, match="shape"):
        fast.sim.command_all(np.zeros(N_CONTROLLED))


#: sha256 of ``drive(Rig(demo_rig_config(seed=5)), 3000)`` computed with the code of main at
#: c4348d6 (the felt eraser), before the fast path, with these library versions (other builds
#: may round differently, so elsewhere only the side-by-side test above applies). At 3f8be73,
#: with the rigid-box eraser, it was 6b5fe6ce65734e87.
MAIN_DIGEST = {("4.0.1", "2.4.6"): "f29d8eb2d7332617"}


def test_bilateral_run_matches_the_digest_recorded_on_main():
    expected = MAIN_DIGEST.get((mujoco.__version__, np.__version__))
    if expected is None:
        pytest.skip(f"no digest recorded for mujoco {mujoco.__version__}, numpy {np.__version__}")
    trace = drive(Rig(demo_rig_config(seed=5)), 3000)
    assert hashlib.sha256(trace.tobytes()).hexdigest()[:16] == expected
