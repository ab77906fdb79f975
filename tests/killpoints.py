"""Kill -9 at every write point: a job in a forked child SIGKILLs itself at a chosen commit.

A *write point* is one ``os.replace`` — every file the project writes is committed by one
(``vfil.atomic``, the checkpoint and snapshot directory swaps, the dataset's generation swap).
Killing the child just *before* the k-th replace leaves the k-th file fully written under its
temporary name but not committed; just *after* it leaves the k-th commit done and nothing of
the next. Together the two kinds cover every on-disk state the job can be left in between
commits. The kill is a real ``SIGKILL`` of the child (no ``finally``, no ``atexit``), as
``kill -9`` from a shell; the parent checks that the child died of it.
"""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Callable
from typing import Literal

__all__ = ["Moment", "count_write_points", "run_killed_at"]

Moment = Literal["before", "after"]

_COMPLETED = 0  # the child ran the whole job without reaching its kill point
_FAILED = 3  # the job raised


def _in_child(job: Callable[[], None], on_replace: Callable[[], None] | None) -> None:
    """Runs ``job`` in this (forked) process with ``os.replace`` wrapped; never returns."""
    code = _FAILED
    try:
        if on_replace is not None:
            real = os.replace

            def replace(src: object, dst: object, **kwargs: object) -> None:
                on_replace.before()  # type: ignore[attr-defined]
                real(src, dst, **kwargs)  # type: ignore[arg-type]
                on_replace.after()  # type: ignore[attr-defined]

            os.replace = replace  # type: ignore[assignment]
        job()
        code = _COMPLETED
    except BaseException as e:
        print(f"killpoints child: {type(e).__name__}: {e}", file=sys.stderr)
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


class _Counter:
    """Counts replaces and writes the count to a pipe at each one (the child may die any time)."""

    def __init__(self, fd: int) -> None:
        self.n, self.fd = 0, fd

    def before(self) -> None:
        """Nothing happens before a replace when only counting."""

    def after(self) -> None:
        self.n += 1
        os.write(self.fd, b"+")


class _Killer:
    """SIGKILLs this process just before or just after the ``k``-th replace (1-based)."""

    def __init__(self, k: int, moment: Moment) -> None:
        self.n, self.k, self.moment = 0, k, moment

    def before(self) -> None:
        self.n += 1
        if self.n == self.k and self.moment == "before":
            os.kill(os.getpid(), signal.SIGKILL)

    def after(self) -> None:
        if self.n == self.k and self.moment == "after":
            os.kill(os.getpid(), signal.SIGKILL)


def _fork(job: Callable[[], None], hook: object) -> int:
    """Forks, runs the job in the child under ``hook``, and returns the child's wait status."""
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        _in_child(job, hook)  # type: ignore[arg-type]
    _, status = os.waitpid(pid, 0)
    return status


def count_write_points(job: Callable[[], None]) -> int:
    """Runs ``job`` once in a forked child and returns how many ``os.replace`` calls it made."""
    read_fd, write_fd = os.pipe()
    try:
        status = _fork(job, _Counter(write_fd))
        os.close(write_fd)
        write_fd = -1
        chunks = []
        while chunk := os.read(read_fd, 4096):
            chunks.append(chunk)
    finally:
        os.close(read_fd)
        if write_fd >= 0:
            os.close(write_fd)
    if not (os.WIFEXITED(status) and os.WEXITSTATUS(status) == _COMPLETED):
        raise AssertionError(f"the uninterrupted job did not complete (wait status {status})")
    return len(b"".join(chunks))


def run_killed_at(job: Callable[[], None], k: int, moment: Moment) -> None:
    """Runs ``job`` in a forked child killed by SIGKILL just ``moment`` its ``k``-th replace;
    fails if the child was not killed there (it completed or raised first)."""
    status = _fork(job, _Killer(k, moment))
    if not (os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGKILL):
        raise AssertionError(
            f"the job was not killed {moment} write point {k} (wait status {status}: "
            f"{'completed' if os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0 else 'raised'})"
        )
