"""The autonomous control loop: it owns the clock and runs the follower against a leader source.

Every control period (ts = 2 ms): read the follower's encoders, update its observers, ask the
leader source for the reference (a model steps on the scheduler's clock inside it), compute the
same 4-channel torque as in teleoperation, command it, and advance the robot. Pacing is the
clock's (:mod:`vfil.robot.clock`): on a simulated robot a :class:`SimulatedClock` lets the loop run
as fast as it can; in real-time mode a :class:`WallClock` paces it to the wall clock and counts
overruns (the model then runs on another thread).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from vfil.control.bilateral import FollowerController
from vfil.control.joint import JointState
from vfil.robot.clock import Clock, SimulatedClock, WallClock
from vfil.robot.interface import ArmPair, UnsafeCommandError
from vfil.runtime.leaders import LeaderSource, PolicyError
from vfil.supervisor import Supervisor, SupervisorReport, SupervisorStop

StepHook = Callable[[int, JointState, JointState], None]


@dataclass
class LoopStats:
    """What a run of the loop did: steps, wall time, overruns, and why it stopped early."""

    control_steps: int
    wall_time_s: float
    simulated_time_s: float
    overruns: int
    worst_step_s: float
    failure: str | None = None
    supervisor: SupervisorReport | None = None
    """What the safety supervisor did (None when the loop ran without one)."""
    loop_overruns: int = 0
    """Periods the loop itself finished late in real-time mode (``overruns`` adds the model's
    late results)."""

    @property
    def stopped_by_supervisor(self) -> bool:
        """The supervisor (not the model or the simulator) ended the run."""
        report = self.supervisor
        return report is not None and report.stopped not in (None, "exception", "interrupt")

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall second."""
        return self.simulated_time_s / self.wall_time_s if self.wall_time_s > 0 else float("inf")


class AutonomousLoop:
    """Runs a follower under its 4-channel controller toward a leader source, for n periods."""

    def __init__(
        self,
        robot: ArmPair,
        controller: FollowerController,
        leader: LeaderSource,
        supervisor: Supervisor | None = None,
    ) -> None:
        self.robot = robot
        self.controller = controller
        self.leader = leader
        self.supervisor = supervisor if supervisor is not None else Supervisor()
        self.control_period_s = robot.control_period_s

    def run(
        self,
        n_steps: int,
        on_step: StepHook | None = None,
        realtime: bool = False,
        clock: Clock | None = None,
    ) -> LoopStats:
        """Runs ``n_steps`` control periods; ``on_step(k, follower_state, command)`` after each.

        ``clock`` paces the periods: by default a :class:`SimulatedClock`, or with ``realtime``
        a :class:`WallClock` at the robot's control period.

        ``follower_state`` is a view of the controller's buffers, valid during the call: copy
        what you keep; ``command`` is what the controller was given (after the supervisor). A
        model failure (non-finite output, refused input, any exception), a supervisor stop, a
        refused torque or a diverging simulation stops the loop, puts the follower in its safe
        hold and is reported in :attr:`LoopStats.failure`. Ctrl-C (and an exception raised by
        ``on_step``) holds the follower too, then propagates.
        """
        follower = self.robot.follower
        ctrl = self.controller
        leader = self.leader
        supervisor = self.supervisor
        check = supervisor.check
        ts = self.control_period_s
        if clock is None:
            clock = WallClock(ts) if realtime else SimulatedClock(ts)
        timer = time.perf_counter
        angles = follower.read_joint_angles()  # the buffer every period's reading goes into
        state = ctrl.observe(angles)
        leader.start(state)
        supervisor.start(state)
        # Deadline misses: a deferred model result always; a late one or an overrun period only
        # on the wall clock (a simulated clock waits for the model).
        has_deferred = hasattr(leader, "deferred_model_steps")
        has_late = realtime and hasattr(leader, "late_model_steps")
        deferred = getattr(leader, "deferred_model_steps", 0)
        late = getattr(leader, "late_model_steps", 0)
        overran = False
        worst = 0.0
        start = time.perf_counter()
        clock.start()
        failure = None
        steps_done = 0
        k = 0
        held = False
        try:
            for k in range(n_steps):
                tick = timer()
                if k:
                    state = ctrl.observe(follower.read_joint_angles_into(angles))
                try:
                    command = leader.command(k, state)
                    missed = overran
                    if has_deferred and leader.deferred_model_steps != deferred:  # type: ignore[attr-defined]
                        deferred = leader.deferred_model_steps  # type: ignore[attr-defined]
                        missed = True
                    if has_late and leader.late_model_steps != late:  # type: ignore[attr-defined]
                        late = leader.late_model_steps  # type: ignore[attr-defined]
                        missed = True
                    command = check(k, state, command, missed)
                    torque = ctrl.torque(command)
                    follower.command_joint_torques(torque)
                    self.robot.step()
                except (
                    PolicyError,
                    ValueError,
                    UnsafeCommandError,
                    FloatingPointError,
                    SupervisorStop,
                ) as exc:
                    failure = f"t={k * ts:.3f} s: {type(exc).__name__}: {exc}"
                    follower.hold()
                    held = True
                    break
                except Exception as exc:  # any other fault of the model or the robot: hold
                    follower.hold()
                    held = True
                    supervisor.fault(k, "exception")
                    failure = f"t={k * ts:.3f} s: {type(exc).__name__}: {exc}"
                    break
                steps_done += 1
                if on_step is not None:
                    on_step(k, state, command)
                took = timer() - tick
                if took > worst:
                    worst = took
                overran = not clock.wait()
        except KeyboardInterrupt:
            if not held:
                follower.hold()
                supervisor.fault(k, "interrupt")
            raise
        except BaseException:
            if not held:  # on_step failed: hold the arm, then let the error through
                follower.hold()
                supervisor.fault(k, "exception")
            raise
        finally:
            elapsed = time.perf_counter() - start  # the periods' time, not the leader's cleanup
            leader.close()
        late_model = getattr(leader, "late_model_steps", 0)
        return LoopStats(
            control_steps=steps_done,
            wall_time_s=elapsed,
            simulated_time_s=steps_done * ts,
            overruns=clock.overruns + late_model,
            worst_step_s=worst,
            failure=failure,
            supervisor=supervisor.report,
            loop_overruns=clock.overruns,
        )


def follower_state_vector(state: JointState) -> np.ndarray:
    """θ, ω, τ of one arm as one (21,) vector (rad, rad/s, N·m)."""
    return np.concatenate([state.theta, state.omega, state.tau])
