"""The Gymnasium environment: check_env, rgb_array, dt, and a vfil policy giving the trials of
``vfil evaluate`` on the same seeds."""

from __future__ import annotations

import sys
from dataclasses import asdict, replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

sys.path.insert(0, str(Path(__file__).parents[1] / "train"))  # the training tests' helpers
from train_testing import SMALL_GRID, smoke_config, write_dataset

from vfil.eval.gym_env import ENV_ID, PolicyAgent, WipingEnv
from vfil.eval.protocol import EvaluationPlan, Sources, evaluate
from vfil.eval.trial import TrialConfig
from vfil.runtime.interpolation import RuntimeConfig
from vfil.supervisor import SupervisorConfig
from vfil.tasks.wiping import TrialTrace
from vfil.train import train

SHORT = TrialConfig(duration_s=3.0)


def test_check_env_passes_and_renders_rgb_array():
    env = WipingEnv(f_label_hz=1.0, duration_s=1.0, render_mode="rgb_array")
    try:
        check_env(env, skip_render_check=False)
        env.reset(seed=3)
        frame = env.render()
        assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
        assert frame.std() > 10  # a picture, not a blank buffer
        env.step(env.action_space.sample())
        assert not np.array_equal(env.render(), np.zeros_like(frame))
    finally:
        env.close()


def test_the_action_space_is_the_supervisors_command_envelope():
    """The bounds are what the supervisor lets through: joint ranges (with the gripper's
    squeeze allowance), the servos' no-load speeds, their torque limits."""
    env = WipingEnv(f_label_hz=1.0, duration_s=1.0)
    try:
        limits = SupervisorConfig()
        speed = np.asarray(limits.command_velocity_limit_rad_s)
        torque = np.asarray(limits.command_torque_limit_nm)
        np.testing.assert_array_equal(env.action_space.high[7:14], speed)
        np.testing.assert_array_equal(env.action_space.high[14:], torque)
        assert (speed < 6.0).all()  # the servos' no-load speeds, not the old ±10 rad/s
        allowance = np.asarray(limits.command_range_allowance_rad)
        np.testing.assert_array_equal(
            env.action_space.low[:7], np.asarray(limits.joint_lower_rad) - allowance
        )
        np.testing.assert_array_equal(
            env.action_space.high[:7], np.asarray(limits.joint_upper_rad) + allowance
        )
    finally:
        env.close()


def test_registered_and_dt_follows_the_commanded_frequency():
    for f, steps_per_s in ((0.2, 0.2 * 25 / 0.6), (1.4, 1.4 * 25 / 0.6)):
        env = gym.make(ENV_ID, f_label_hz=f, duration_s=2.0)
        assert env.unwrapped.dt == pytest.approx(0.6 / (f * 25))
        obs, info = env.reset(seed=1)
        assert obs.shape == (22,) and obs[21] == f
        hold = np.concatenate([obs[:7], np.zeros(14)])
        steps, done = 0, False
        while not done:
            obs, reward, done, _truncated, info = env.step(hold)
            steps += 1
        # One step per model step: the trial's 2 s hold f·F/f0 model steps a second.
        assert steps == env.unwrapped.result.model_steps
        assert steps == pytest.approx(2.0 * steps_per_s, abs=1)
        assert reward in (0.0, 1.0) and "result" in info
        env.close()
    cfil = WipingEnv(f_label_hz=1.4, method="cfil")
    assert cfil.dt == pytest.approx(0.04)


@pytest.fixture(scope="module")
def vfil_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("gym")
    data = write_dataset(root / "data", SMALL_GRID, duration_s=1.0)
    torch.set_num_threads(1)
    train(data, root / "run", "vfil", smoke_config(max_epochs=2, val_demos=2), progress=False)
    return root / "run" / "best"


def _through_env(checkpoint: Path, spec, runtime: RuntimeConfig, latency: str = "runtime"):
    env = WipingEnv(
        f_label_hz=spec.f_label_hz,
        height_m=spec.height_m,
        method=spec.method,
        latency=latency,
        interpolation=runtime.interpolation,
        lead_s=float(runtime.lead),
        velocity_reference=runtime.velocity_reference,
        trial_config=SHORT,
    )
    agent = PolicyAgent.from_checkpoint(checkpoint, spec.f_label_hz)
    agent.reset()
    obs, _ = env.reset(seed=spec.seed)
    done = False
    while not done:
        obs, reward, done, _, _info = env.step(agent.act(obs))
    env.close()
    return env.result, env.trace, reward


def test_a_vfil_policy_through_the_env_gives_the_evaluation_trial_for_trial(vfil_run):
    runtime = RuntimeConfig(lead=0.004, offset_guard=0.0)  # the env passes the agent on as it is
    plan = EvaluationPlan(methods=("vfil",), heights_m=(0.10,), labels_hz=(0.4, 1.4), trials=2)
    sources = Sources(vfil_checkpoint=vfil_run, runtime=runtime)
    traces = vfil_run.parent / "traces"
    evaluated = evaluate(plan, sources, SHORT, traces=traces, workers=1)
    assert len(evaluated) == 4
    for spec, expected in zip(plan.specs(), evaluated, strict=True):
        result, trace, reward = _through_env(vfil_run, spec, runtime)
        got, want = asdict(result), asdict(expected)
        # Not compared: wall-clock speed, the model's own follower score (the agent returns only
        # the leader half of the output) and the trial's index in the plan (the env has none).
        for d in (got, want):
            for key in ("real_time_factor", "runtime", "trial"):
                d.pop(key)
        assert got == want
        assert reward == (1.0 if expected.success else 0.0)
        # The very same motion, not only the same verdict.
        assert result.model_steps == expected.model_steps > 0
        saved = TrialTrace.load(traces / f"{spec.name}.npz")
        assert np.array_equal(trace.hand_position_m, saved.hand_position_m)
        assert np.array_equal(trace.normal_force_n.astype(np.float32), saved.normal_force_n)
        assert np.array_equal(trace.qpos, saved.qpos)
    # The comparison is sensitive: without the runtime's one-period delivery the motion differs.
    spec = plan.specs()[0]
    _immediate, trace_now, _ = _through_env(vfil_run, spec, runtime, latency="none")
    _delivered, trace_rt, _ = _through_env(vfil_run, spec, runtime)
    assert not np.array_equal(trace_now.hand_position_m, trace_rt.hand_position_m)


def test_reset_mid_trial_starts_a_fresh_identical_trial():
    env = WipingEnv(f_label_hz=0.6, duration_s=1.0)
    first, _ = env.reset(seed=5)
    for _ in range(3):
        env.step(np.concatenate([first[:7], np.zeros(14)]))
    again, _ = env.reset(seed=5)
    assert np.array_equal(first, again)
    with pytest.raises(ValueError, match=r"expected \(21,\)"):
        env.step(np.zeros(7))
    env.close()
    with pytest.raises(ValueError, match="latency"):
        WipingEnv(latency="later")
    assert replace(SHORT).duration_s == 3.0


def test_an_evaluation_with_the_model_in_its_own_process_records_the_same_trials(vfil_run):
    runtime = RuntimeConfig(lead=0.004, offset_guard=0.0)  # the env passes the agent on as it is
    plan = EvaluationPlan(methods=("vfil",), heights_m=(0.10,), labels_hz=(1.4,), trials=2)
    inline = evaluate(plan, Sources(vfil_checkpoint=vfil_run, runtime=runtime), SHORT, workers=1)
    apart = evaluate(
        plan,
        Sources(vfil_checkpoint=vfil_run, runtime=runtime, model_process=True),
        SHORT,
        workers=1,
    )
    assert len(inline) == len(apart) == 2
    for a, b in zip(inline, apart, strict=True):
        got, want = asdict(b), asdict(a)
        for d in (got, want):  # the wall clock's: speed, and results the loop waited for
            d.pop("real_time_factor")
            d["runtime"].pop("late_model_steps")
        assert got == want
        assert a.model_steps > 0
