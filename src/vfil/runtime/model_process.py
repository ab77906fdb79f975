"""A model that steps in its own process, on another core, so the 500 Hz loop does not wait on it.

A thread cannot take the paper-size model off the loop's critical path: its step is ≈ 70 numpy
calls, each of which needs the interpreter lock the loop holds between ``mj_step`` calls
(measured in docs/performance.md §6). A forked child has its own interpreter. The loop writes
the model input (22 float64) into a shared page and posts a semaphore; the child steps its copy
of the policy, writes the output (42 float64) back, posts the answer and then calls
``prepare()`` while the loop goes on. The child runs the same code on the same weights with the
same BLAS, so the outputs are bit-identical to stepping the policy inline (tested).

Waking a process that sleeps costs the poster a system call and the sleeper a reschedule
(≈ 30 µs for a post and ≈ 20 µs for the answer on the 2-core VM, measured): each side
therefore waits spinning on the semaphore for up to ``spin_s`` (0.05 s: longer than a model
period at the labels a fast trial runs) before it blocks, so a post normally finds nobody to
wake. The child's core is busy while it spins: this is for a machine with a core to give the
model, one trial at a time. Blocked waits wake every 50 ms to check that the other side is
still there (a child whose parent died exits; a parent whose child died gets
:class:`ModelProcessError`).

:meth:`ModelProcess.submit` returns a :class:`concurrent.futures.Future` whose ``done()`` reads
a counter in the shared page and whose ``result()`` takes the answer; what the runtime does with
a model thread's futures it does with these. POSIX only (``os.fork``).
"""

from __future__ import annotations

import contextlib
import math
import mmap
import multiprocessing
import os
import signal
import time
from concurrent.futures import Future

import numpy as np

from vfil.channels import INPUT_SIZE, OUTPUT_SIZE

# The shared page: [seq_in | seq_out | status | message length | command | x (22) | y (42) |
# message]. The command and x are written before the request semaphore is posted, y and the
# status before the answer is: a semaphore post and the wait that takes it order the page.
_SEQ_IN, _SEQ_OUT, _STATUS, _MESSAGE_LEN, _COMMAND = 0, 1, 2, 3, 4
_X_OFFSET = 8 * 8
_Y_OFFSET = _X_OFFSET + INPUT_SIZE * 8
_MESSAGE_OFFSET = _Y_OFFSET + OUTPUT_SIZE * 8
_PAGE_BYTES = 4096
_MESSAGE_MAX = _PAGE_BYTES - _MESSAGE_OFFSET
_STEP, _RESET, _QUIT = 1, 2, 3
_OK, _REFUSED, _CRASHED = 0, 1, 2
_POLL_S = 0.05  # a blocked wait wakes this often to see whether the other side is still there


class ModelProcessError(RuntimeError):
    """The model's process is gone or broke its protocol: no output can come from it."""


class _PendingStep(Future):
    """The output of one submitted step: ``done()`` without a system call, ``result()`` waits."""

    def __init__(self, process: ModelProcess, sequence: int) -> None:
        super().__init__()
        self._process = process
        self._sequence = sequence

    def done(self) -> bool:
        return self._process._finished(self._sequence)

    def result(self, timeout: float | None = None) -> np.ndarray:
        return self._process._result(self._sequence)


class ModelProcess:
    """Steps ``policy`` (anything with ``reset()``, ``step(x)``, optionally ``prepare()``) in a
    forked child; one step in flight at a time, as the runtime submits them.

    The child holds a copy of the policy as it is at construction; :meth:`reset` resets that
    copy. ``step`` errors raised as ``ValueError`` in the child (a refused input, a non-finite
    output) are raised as ``ValueError`` with the same message by ``result()``; any other error,
    or the child's death, as :class:`ModelProcessError`.
    """

    def __init__(self, policy: object, spin_s: float = 0.05) -> None:
        if not hasattr(os, "fork"):  # pragma: no cover - POSIX only
            raise ModelProcessError("a model process needs os.fork (POSIX)")
        if not (spin_s >= 0 and math.isfinite(spin_s)):
            raise ValueError(f"spin_s={spin_s!r}: must be a finite time >= 0 (s)")
        self.spin_s = spin_s
        self._page = mmap.mmap(-1, _PAGE_BYTES)  # anonymous and shared across the fork
        self._header = np.frombuffer(self._page, dtype=np.int64, count=5)
        self._x = np.frombuffer(self._page, dtype=np.float64, count=INPUT_SIZE, offset=_X_OFFSET)
        self._y = np.frombuffer(self._page, dtype=np.float64, count=OUTPUT_SIZE, offset=_Y_OFFSET)
        context = multiprocessing.get_context("fork")
        self._request = context.Semaphore(0)
        self._answer = context.Semaphore(0)
        parent = os.getpid()
        pid = os.fork()
        if pid == 0:  # pragma: no cover - runs in the child (its exit code is checked by tests)
            code = 1
            try:
                signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the loop's to handle
                self._serve(policy, parent)
                code = 0
            finally:
                os._exit(code)
        self.pid = pid
        self._submitted = 0
        self._answered = 0
        self._closed = False

    # ----------------------------------------------------------------------------- the child
    def _serve(self, policy: object, parent: int) -> None:  # pragma: no cover - child side
        """The child's loop: wait for a request, do it, answer, until told to quit or orphaned.

        It waits spinning (no system call, so the parent's post wakes nobody) for up to
        ``spin_s`` after its last answer, then blocked, waking every 50 ms to see whether its
        parent is still there."""
        header, x, y = self._header, self._x, self._y
        take, answer = self._request.acquire, self._answer.release
        prepare = getattr(policy, "prepare", None)
        clock = time.perf_counter
        while True:
            deadline = clock() + self.spin_s
            while not take(False):
                if clock() > deadline:
                    while not take(True, _POLL_S):
                        if os.getppid() != parent:
                            return
                    break
            command = int(header[_COMMAND])
            if command == _QUIT:
                return
            if command == _RESET:
                policy.reset()  # type: ignore[attr-defined]
                answer()
                continue
            try:
                y[:] = policy.step(x.copy())  # type: ignore[attr-defined]
                header[_STATUS] = _OK
            except Exception as exc:  # the parent raises it; the child stays up
                self._write_message(f"{exc}")
                header[_STATUS] = _REFUSED if isinstance(exc, ValueError) else _CRASHED
                prepare_now = None
            else:
                prepare_now = prepare
            header[_SEQ_OUT] = header[_SEQ_IN]
            answer()
            if prepare_now is not None:
                prepare_now()  # the next step's recurrent half, while the loop goes on

    def _write_message(self, text: str) -> None:  # pragma: no cover - child side
        data = text.encode("utf-8", "replace")[:_MESSAGE_MAX]
        self._page[_MESSAGE_OFFSET : _MESSAGE_OFFSET + len(data)] = data
        self._header[_MESSAGE_LEN] = len(data)

    # ---------------------------------------------------------------------------- the parent
    def _check_open(self) -> None:
        if self._closed:
            raise ModelProcessError("the model process is closed")

    def _await_answer(self) -> None:
        """Takes the child's next answer: spinning for ``spin_s``, then blocked, checking every
        50 ms that the child is still there."""
        take = self._answer.acquire
        if not take(False):
            deadline = time.perf_counter() + self.spin_s
            while not take(False):
                if time.perf_counter() > deadline:
                    while not take(True, _POLL_S):
                        if self._reaped():
                            raise ModelProcessError(f"the model process (pid {self.pid}) exited")
                    break
        self._answered += 1

    def _drain(self) -> None:
        while self._answered < self._submitted:
            self._await_answer()

    def _send(self, command: int) -> None:
        # No liveness check here (a system call per step): a dead child is found by the wait.
        self._header[_COMMAND] = command
        self._request.release()

    def reset(self) -> None:
        """Forgets the child's recurrent state (after any step still in flight)."""
        self._check_open()
        self._drain()
        self._send(_RESET)
        self._submitted += 1
        self._await_answer()

    def submit(self, x: np.ndarray) -> Future:
        """Starts one step on raw input ``x`` (22,); the previous one is collected first."""
        self._check_open()
        self._drain()
        x = np.asarray(x, dtype=np.float64)
        if x.shape != self._x.shape:
            raise ValueError(f"model input has shape {x.shape}, expected {self._x.shape}")
        self._x[:] = x
        self._submitted += 1
        self._header[_SEQ_IN] = self._submitted
        self._send(_STEP)
        return _PendingStep(self, self._submitted)

    def step(self, x: np.ndarray) -> np.ndarray:
        """One step, waited for: the :class:`~vfil.runtime.leaders.Policy` protocol."""
        return self.submit(x).result()

    def _finished(self, sequence: int) -> bool:
        return self._answered >= sequence or int(self._header[_SEQ_OUT]) >= sequence

    def _result(self, sequence: int) -> np.ndarray:
        if sequence != self._submitted:
            raise ModelProcessError("only the latest submitted step can be collected")
        self._drain()
        status = int(self._header[_STATUS])
        if status != _OK:
            n = int(self._header[_MESSAGE_LEN])
            message = bytes(self._page[_MESSAGE_OFFSET : _MESSAGE_OFFSET + n]).decode("utf-8")
            if status == _REFUSED:
                raise ValueError(message)
            raise ModelProcessError(f"the model failed in its process: {message}")
        return self._y.copy()

    def close(self) -> None:
        """Tells the child to quit and reaps it (killing it if it does not go in 2 s)."""
        if self._closed:
            return
        self._closed = True
        self._header[_COMMAND] = _QUIT
        self._request.release()
        deadline = time.monotonic() + 2.0
        while not self._reaped():  # it quits after its step in flight
            if time.monotonic() > deadline:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(self.pid, signal.SIGKILL)
                with contextlib.suppress(ChildProcessError):
                    os.waitpid(self.pid, 0)
                break
            time.sleep(0.0002)
        del self._header, self._x, self._y
        # A caller still holding a view of the page leaves it to the garbage collector.
        with contextlib.suppress(BufferError):
            self._page.close()

    def _reaped(self) -> bool:
        """Whether the child has exited (and is reaped now, or was by someone else)."""
        try:
            return os.waitpid(self.pid, os.WNOHANG)[0] != 0
        except ChildProcessError:
            return True

    def __enter__(self) -> ModelProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # a forgotten process must not outlive its owner
        with contextlib.suppress(Exception):
            self.close()
