"""The physics-alone rate of the very trajectory a loop runs, timed interleaved with the loop.

On a shared machine the cost of ``mj_step`` moves by ±30 % from one second to the next, and an
arm that moves and presses costs other physics than an arm at rest: a physics-alone figure timed
in its own block, seconds away, on another trajectory, is a poor denominator. :class:`Shadow`
replaces ``mujoco.mj_step`` while a loop runs: the loop's world steps as before, and after every
``block`` steps a copy of the world (the shadow, started from the same state) replays the
block's actuator torques and applied forces, timed. The shadow stays bit for bit on the loop's
trajectory (checked by :meth:`Shadow.finish`), so its time is exactly the loop's physics, alone,
measured a few milliseconds from the loop's own steps. The replays run inside the loop's wall
time: subtract :attr:`Shadow.seconds`. The recording costs the loop two small copies per step,
which this leaves in the loop's time (a pessimistic ratio). :attr:`Shadow.own_seconds` is the
time of the loop's own ``mj_step`` calls, timed around each.
"""

from __future__ import annotations

import time

import mujoco
import numpy as np


class Shadow:
    """Wraps ``mujoco.mj_step`` for one world (``model``, ``data``) while in a ``with`` block."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, block: int = 100) -> None:
        self.model, self.data, self.block = model, data, block
        self.shadow = mujoco.MjData(model)
        mujoco.mj_copyData(self.shadow, model, data)
        self._ctrl = np.zeros((block, model.nu))
        self._applied = np.zeros((block, model.nv))
        self._nstep = np.zeros(block, dtype=int)
        self._filled = 0
        self.seconds = 0.0
        """Time of the shadow's replays (s): the loop's physics, alone."""
        self.own_seconds = 0.0
        """Time of the loop's own ``mj_step`` calls (s), timed around each."""
        self.steps = 0
        self._step = mujoco.mj_step

    def __enter__(self) -> Shadow:
        mujoco.mj_step = self._call
        return self

    def __exit__(self, *exc: object) -> None:
        mujoco.mj_step = self._step

    def _call(self, model, data, nstep: int = 1) -> None:
        if data is not self.data:
            self._step(model, data, nstep=nstep)
            return
        i = self._filled
        self._ctrl[i] = data.ctrl
        self._applied[i] = data.qfrc_applied
        self._nstep[i] = nstep
        start = time.perf_counter()
        self._step(model, data, nstep=nstep)
        self.own_seconds += time.perf_counter() - start
        self._filled = i + 1
        if self._filled == self.block:
            self._replay()

    def _replay(self) -> None:
        shadow, model, step = self.shadow, self.model, self._step
        ctrl, applied, nstep = self._ctrl, self._applied, self._nstep
        n = self._filled
        start = time.perf_counter()
        for i in range(n):
            shadow.ctrl[:] = ctrl[i]
            shadow.qfrc_applied[:] = applied[i]
            step(model, shadow, nstep=int(nstep[i]))
        self.seconds += time.perf_counter() - start
        self.steps += n
        self._filled = 0

    def finish(self) -> float:
        """Replays what is left, checks the shadow is on the loop's state; its seconds."""
        if self._filled:
            self._replay()
        if not (
            np.array_equal(self.shadow.qpos, self.data.qpos)
            and np.array_equal(self.shadow.qvel, self.data.qvel)
        ):
            raise SystemExit("the shadow left the loop's trajectory: not the same physics")
        return self.seconds
