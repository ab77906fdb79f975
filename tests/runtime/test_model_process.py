"""The model in its own process: the same outputs as inline, its errors reported, no orphans."""

import os
import signal
import time

import numpy as np
import pytest
import torch

from vfil.eval.trial import TrialConfig, TrialSpec, trial_rig_config
from vfil.model import F2FL, ChannelScaler, ModelConfig, StepPolicy
from vfil.rig import Rig
from vfil.runtime.leaders import ModelLeader
from vfil.runtime.loop import AutonomousLoop
from vfil.runtime.model_process import ModelProcess, ModelProcessError
from vfil.supervisor import Supervisor, SupervisorConfig

from .test_loop import FailsAt

CONFIG = trial_rig_config(TrialSpec("vfil", 0.10, 0.6, 0, 7), TrialConfig())


def smoke_policy(seed: int = 0) -> StepPolicy:
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    scaler = ChannelScaler.fit(rng.normal(size=(200, 22)), rng.normal(size=(200, 42)))
    return StepPolicy(F2FL(ModelConfig.preset("smoke")), scaler)


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return os.waitpid(pid, os.WNOHANG)[0] == 0


def test_steps_in_the_child_equal_inline_steps_bit_for_bit_across_a_reset():
    inline = smoke_policy()
    rng = np.random.default_rng(3)
    xs = rng.normal(size=(12, 22))
    with ModelProcess(smoke_policy()) as process:
        got = [process.step(x) for x in xs[:6]]
        process.reset()
        got += [process.submit(x).result() for x in xs[6:]]
    want = [inline.step(x, prepare_next=True) for x in xs[:6]]
    inline.reset()
    want += [inline.step(x, prepare_next=True) for x in xs[6:]]
    assert np.array_equal(np.array(got), np.array(want))


def test_a_refused_input_comes_back_as_the_policys_own_error_and_the_child_stays_up():
    with ModelProcess(smoke_policy()) as process:
        bad = np.zeros(22)
        bad[4] = np.nan
        with pytest.raises(ValueError, match=r"non-finite input at channels \[4\]"):
            process.step(bad)
        assert process.step(np.zeros(22)).shape == (42,)
        with pytest.raises(ValueError, match="shape"):
            process.submit(np.zeros(21))


def test_a_dead_child_is_reported_not_waited_on_forever():
    process = ModelProcess(smoke_policy())
    process.step(np.zeros(22))
    os.kill(process.pid, signal.SIGKILL)
    os.waitpid(process.pid, 0)
    with pytest.raises(ModelProcessError, match="exited"):
        process.step(np.zeros(22))
    process.close()


def test_close_reaps_the_child_and_refuses_further_steps():
    process = ModelProcess(smoke_policy())
    pid = process.pid
    pending = process.submit(np.zeros(22))
    process.close()  # with a step in flight
    assert not alive(pid)
    with pytest.raises(ModelProcessError, match="closed"):
        process.submit(np.zeros(22))
    assert pending is not None


def trace(leader: ModelLeader, n: int) -> tuple[np.ndarray, str | None]:
    rig = Rig(CONFIG)
    rows: list[np.ndarray] = []

    def record(k, state, command) -> None:
        rows.append(np.concatenate([rig.sim.data.qpos, command.theta, command.omega]))

    loop = AutonomousLoop(
        rig.sim, rig.follower_controller(), leader, Supervisor(SupervisorConfig.preset("off"))
    )
    stats = loop.run(n, on_step=record)
    return np.array(rows), stats.failure


@pytest.mark.parametrize("interpolation", ["ramp", "predictive", "hold"])
def test_a_trial_with_the_model_in_its_process_equals_the_inline_trial(interpolation):
    inline, failure = trace(
        ModelLeader(smoke_policy(), "vfil", 1.4, interpolation=interpolation), 900
    )
    leader = ModelLeader(
        smoke_policy(), "vfil", 1.4, interpolation=interpolation, model_process=True
    )
    apart, failure_apart = trace(leader, 900)
    assert failure is None and failure_apart is None
    assert np.array_equal(inline, apart)
    assert leader._process is None  # closed with the loop


def test_a_model_failing_in_its_process_stops_the_trial_as_inline():
    inline, failure = trace(ModelLeader(FailsAt(5), "vfil", 0.6), 600)
    apart, failure_apart = trace(ModelLeader(FailsAt(5), "vfil", 0.6, model_process=True), 600)
    assert failure is not None and failure == failure_apart
    assert np.array_equal(inline, apart)


def test_threaded_and_process_together_are_refused():
    with pytest.raises(ValueError, match="choose one"):
        ModelLeader(smoke_policy(), "vfil", 0.6, threaded=True, model_process=True)


def gone(pid: int) -> bool:
    """The process no longer runs (it exited; a zombie nobody reaped counts as gone)."""
    try:
        with open(f"/proc/{pid}/status") as status:
            return any(line.split()[1] in ("Z", "X") for line in status if line.startswith("State"))
    except FileNotFoundError:
        return True


def test_a_child_whose_parent_dies_exits_by_itself():
    read, write = os.pipe()
    parent = os.fork()
    if parent == 0:  # a parent that dies without closing its model process
        process = ModelProcess(smoke_policy())
        os.write(write, str(process.pid).encode())
        os._exit(0)
    os.close(write)
    child = int(os.read(read, 32))
    os.close(read)
    os.waitpid(parent, 0)
    deadline = time.monotonic() + 5.0
    while not gone(child) and time.monotonic() < deadline:
        time.sleep(0.02)
    assert gone(child)


def test_a_bad_spin_time_is_refused():
    with pytest.raises(ValueError, match="spin_s"):
        ModelProcess(smoke_policy(), spin_s=float("nan"))
