"""The one atomic file writer: every layer's files go through here (it imports nothing of ours).

A file is written to a temporary name beside its destination (``.<name>.tmp-<8 hex>``, see
:func:`is_temporary`), flushed and fsynced, then renamed over the destination with
``os.replace`` and the directory fsynced: a reader sees the old file or the whole new one,
never a part. The temporary file is created with mode 0o666 through ``os.open``, so the kernel
applies the user's umask, as for any file the user creates (the usual 0o644, or 0o664 in a
group-shared directory) — not the 0o600 of ``tempfile.mkstemp``. On any error the temporary file
is removed and the destination is untouched.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import shutil
from collections.abc import Callable, Iterator
from pathlib import Path

__all__ = [
    "TEMP_MARK",
    "fsync_directory",
    "is_temporary",
    "remove_temporaries",
    "replace_directory",
    "write_atomically",
    "write_bytes_atomically",
    "write_json_atomically",
    "write_text_atomically",
]

TEMP_MARK = ".tmp-"
"""What a temporary file's name carries between the destination's name and its random tail."""
_MODE = 0o666  # before the umask, as open() and every ordinary tool creates files


def is_temporary(name: str) -> bool:
    """Whether a file name is one of this module's temporary files (a crashed writer's leftover)."""
    return name.startswith(".") and TEMP_MARK in name


def remove_temporaries(root: Path) -> list[Path]:
    """Removes the temporary files and directories a killed writer left anywhere under ``root``
    (names :func:`is_temporary` knows) and returns them; for a writer that holds ``root``
    alone (under its output lock) before it starts."""
    root = Path(root)
    if not root.is_dir():
        return []
    found = sorted(p for p in root.rglob(f".*{TEMP_MARK}*") if is_temporary(p.name))
    removed = []
    for path in found:
        if not path.exists():  # inside a temporary directory removed before it
            continue
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            with contextlib.suppress(FileNotFoundError):
                path.unlink()
        removed.append(path)
    return removed


def fsync_directory(directory: Path) -> None:
    """Best-effort fsync of a directory so a rename in it is durable (ignored where unsupported)."""
    with contextlib.suppress(OSError, AttributeError):
        fd = os.open(directory, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def _temporary(path: Path, suffix: str = "") -> Iterator[tuple[Path, int]]:
    """A new, empty temporary file beside ``path`` (mode 0o666 less the umask) and its open fd;
    renamed over ``path`` if the block ends normally, removed if it raises."""
    path.parent.mkdir(parents=True, exist_ok=True)
    while True:
        tmp = path.with_name(f".{path.name}{TEMP_MARK}{secrets.token_hex(4)}{suffix}")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, _MODE)
            break
        except FileExistsError:  # pragma: no cover - 2^-32 per try
            continue
    try:
        yield tmp, fd
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        raise
    fsync_directory(path.parent)


def write_atomically(path: Path, write: Callable[[Path], None], suffix: str = "") -> Path:
    """Writes ``path`` atomically through ``write(tmp)``, which fills the (existing, empty)
    temporary file by its path — for writers that open files themselves (HDF5, figures, an
    encoder that picks the container by the name's ``suffix``, such as ".mp4")."""
    path = Path(path)
    with _temporary(path, suffix) as (tmp, fd):
        os.close(fd)
        write(tmp)
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    return path


def write_bytes_atomically(path: Path, data: bytes) -> Path:
    """Writes ``data`` to ``path`` so that readers see the old file or the whole new one."""
    path = Path(path)
    with _temporary(path) as (_, fd), os.fdopen(fd, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    return path


def write_text_atomically(path: Path, text: str) -> Path:
    """Writes UTF-8 text atomically."""
    return write_bytes_atomically(path, text.encode("utf-8"))


def write_json_atomically(path: Path, payload: object) -> Path:
    """Writes JSON (no NaN allowed) atomically."""
    return write_text_atomically(path, json.dumps(payload, indent=2, allow_nan=False) + "\n")


def replace_directory(path: Path, build: Callable[[Path], None]) -> Path:
    """Builds a directory with ``build(tmp)`` in a temporary directory beside ``path`` (mode
    0o777 less the umask), then swaps it in: the old one renamed aside, the new one renamed into
    place, the old one removed. A reader sees the old directory or the whole new one, and a kill
    between the two renames leaves no ``path`` but both halves under temporary names (swept by
    :func:`remove_temporaries`). On any error before the swap ``path`` is untouched."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    token = secrets.token_hex(4)
    tmp = path.with_name(f".{path.name}{TEMP_MARK}{token}")
    old = path.with_name(f".{path.name}{TEMP_MARK}{token}-old")
    tmp.mkdir()
    try:
        build(tmp)
        if path.exists():
            os.replace(path, old)
        os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    fsync_directory(path.parent)
    shutil.rmtree(old, ignore_errors=True)
    return path
