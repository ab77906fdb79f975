"""The one atomic writer: whole files or none, created with the user's umask, no leftovers."""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import pytest

from vfil.atomic import (
    is_temporary,
    remove_temporaries,
    replace_directory,
    write_atomically,
    write_bytes_atomically,
    write_json_atomically,
)


@pytest.fixture
def umask():
    """Sets a umask for one test and restores the old one."""
    old = os.umask(0o022)

    def set_(mask: int) -> None:
        os.umask(mask)

    yield set_
    os.umask(old)


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


@pytest.mark.parametrize("mask", [0o022, 0o002, 0o077, 0o027])
def test_files_get_the_mode_the_umask_gives_any_new_file(tmp_path: Path, umask, mask: int) -> None:
    umask(mask)
    plain = tmp_path / "by_open.txt"
    plain.write_text("x")  # what an ordinary tool creates under this umask
    a = write_bytes_atomically(tmp_path / "a.bin", b"data")
    b = write_atomically(tmp_path / "b.bin", lambda tmp: tmp.write_bytes(b"data"))
    c = write_json_atomically(tmp_path / "sub" / "c.json", {"k": 1})
    assert _mode(plain) == 0o666 & ~mask
    for path in (a, b, c):
        assert _mode(path) == 0o666 & ~mask, (path.name, oct(_mode(path)))


def test_replacing_a_file_keeps_the_umask_mode_not_the_old_files(tmp_path: Path, umask) -> None:
    umask(0o022)
    path = write_bytes_atomically(tmp_path / "f", b"old")
    path.chmod(0o600)
    write_bytes_atomically(path, b"new")
    assert path.read_bytes() == b"new" and _mode(path) == 0o644


def test_a_failing_writer_leaves_the_old_file_and_no_temporary(tmp_path: Path) -> None:
    path = write_bytes_atomically(tmp_path / "f", b"old")

    def half_then_fail(tmp: Path) -> None:
        tmp.write_bytes(b"ne")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        write_atomically(path, half_then_fail)
    assert path.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["f"]


def test_the_temporary_name_is_recognisable(tmp_path: Path, monkeypatch) -> None:
    seen: list[str] = []
    write_atomically(
        tmp_path / "report.md", lambda tmp: seen.append(tmp.name) or tmp.write_text("")
    )
    (name,) = seen
    assert is_temporary(name) and name.startswith(".report.md.tmp-")
    assert not is_temporary("report.md") and not is_temporary(".hidden")


def test_json_refuses_nan(tmp_path: Path) -> None:
    with pytest.raises(ValueError):
        write_json_atomically(tmp_path / "x.json", {"v": float("nan")})
    assert not any(tmp_path.iterdir())


def test_a_reader_of_the_old_results_keeps_reading_them_whole(tmp_path):
    path = tmp_path / "results.json"
    write_json_atomically(path, [{"trial": 0, "success": True}])
    with path.open() as reader:
        write_json_atomically(path, [{"trial": 1, "success": False}] * 100)
        assert json.load(reader) == [{"trial": 0, "success": True}]  # the old file, intact
    assert json.loads(path.read_text()) == [{"trial": 1, "success": False}] * 100
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.json"]  # no temporaries


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "results.json"
    write_json_atomically(path, {"a": 1})
    with pytest.raises(ValueError):
        write_json_atomically(path, {"a": float("nan")})  # NaN is refused
    assert json.loads(path.read_text()) == {"a": 1}
    with pytest.raises(TypeError):
        write_bytes_atomically(path, "not bytes")  # type: ignore[arg-type]
    assert json.loads(path.read_text()) == {"a": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.json"]


def test_a_directory_is_replaced_whole_or_not_at_all(tmp_path: Path, umask) -> None:
    umask(0o027)
    target = tmp_path / "ckpt"

    def build(text: str):
        def write(d: Path) -> None:
            (d / "a.txt").write_text(text)
            (d / "b.txt").write_text(text)

        return write

    replace_directory(target, build("one"))
    assert stat.S_IMODE(target.stat().st_mode) == 0o750  # 0o777 less the umask
    replace_directory(target, build("two"))
    assert sorted(p.name for p in target.iterdir()) == ["a.txt", "b.txt"]
    assert (target / "a.txt").read_text() == "two"

    def failing(d: Path) -> None:
        (d / "a.txt").write_text("three")
        raise RuntimeError("disk gone")

    with pytest.raises(RuntimeError, match="disk gone"):
        replace_directory(target, failing)
    assert (target / "a.txt").read_text() == "two"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ckpt"]  # no temporary, no old copy


def test_remove_temporaries_removes_only_a_killed_writers_leftovers(tmp_path: Path) -> None:
    keep = [tmp_path / "run.json", tmp_path / ".vfil.lock", tmp_path / "best" / "checkpoint.json"]
    gone = [tmp_path / ".run.json.tmp-0a1b2c3d", tmp_path / "best" / ".w.safetensors.tmp-00ff00ff"]
    for path in keep + gone:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("x")
    half = tmp_path / "snapshots" / ".epoch_002.tmp-12345678"
    (half / "inner").mkdir(parents=True)
    (half / "inner" / ".x.tmp-87654321").write_text("x")
    removed = remove_temporaries(tmp_path)
    assert set(removed) == {*gone, half}
    assert all(p.exists() for p in keep) and not any(p.exists() for p in [*gone, half])
    assert remove_temporaries(tmp_path / "absent") == []
