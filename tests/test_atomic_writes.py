"""Atomic outputs, in-process: several outputs land together or none does, a failure at any step
leaves no temporary file, a replaced output keeps its permission bits and a new one follows the
umask, stale temporary files (and only those) are removed, long names, ``check_replaceable``.
"""

from __future__ import annotations

import os
import stat
import time
from pathlib import Path

import pytest
from execmodel.formats import atomic
from execmodel.formats.atomic import (
    atomic_output,
    atomic_outputs,
    check_replaceable,
    remove_stale_temporaries,
    temporary_name_pattern,
)
from execmodel.formats.errors import InputError
from execmodel.formats.experiences import experiences_to_table, write_parquet
from execmodel.formats.files import check_output
from execmodel.formats.output_markers import output_kind
from fixtures import bad_inputs as B
from reliability_helpers import small_experiences

TOO_LONG_FOR_TEMPORARY = "g" * 245 + ".parquet"  # a legal name; its temporary name is longer


class _Boom(Exception):
    pass


def test_several_outputs_land_together(tmp_path: Path) -> None:
    a, b = tmp_path / "a.parquet", tmp_path / "b.mcap"
    a.write_bytes(b"old a")
    with atomic_outputs([a, b]) as (ta, tb):
        ta.write_bytes(b"new a")
        tb.write_bytes(b"new b")
        assert a.read_bytes() == b"old a" and not b.exists()
    assert (a.read_bytes(), b.read_bytes()) == (b"new a", b"new b")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.parquet", "b.mcap"]


@pytest.mark.parametrize("error", [_Boom, KeyboardInterrupt])
def test_a_failure_before_the_renames_writes_none_of_the_outputs(
    tmp_path: Path, error: type
) -> None:
    a, b = tmp_path / "a.parquet", tmp_path / "b.mcap"
    a.write_bytes(b"old a")
    with pytest.raises(error):
        with atomic_outputs([a, b]) as (ta, tb):
            ta.write_bytes(b"new a")
            tb.write_bytes(b"half of b")
            raise error()
    assert a.read_bytes() == b"old a" and not b.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.parquet"]


def test_an_output_that_cannot_be_created_writes_none(tmp_path: Path) -> None:
    a = tmp_path / "a.parquet"
    a.write_bytes(b"old a")
    long_name = tmp_path / ("x" * 256)
    with pytest.raises(OSError):
        with atomic_outputs([a, long_name]) as _:
            raise AssertionError("the body must not run")
    assert a.read_bytes() == b"old a"
    assert [p.name for p in tmp_path.iterdir()] == ["a.parquet"]


def test_a_failure_while_flushing_writes_none(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    a, b = tmp_path / "a.parquet", tmp_path / "b.mcap"
    calls = []

    def fsync(fd: int) -> None:
        calls.append(fd)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", fsync)
    with pytest.raises(OSError):
        with atomic_outputs([a, b]) as (ta, tb):
            ta.write_bytes(b"a")
            tb.write_bytes(b"b")
    assert list(tmp_path.iterdir()) == []


def test_a_failing_rename_is_best_effort_and_leaves_no_temporary(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Documented: a rename that fails leaves the earlier targets replaced, the later ones as
    they were, and no temporary file."""
    a, b = tmp_path / "a.parquet", tmp_path / "b.mcap"
    b.write_bytes(b"old b")
    real = os.replace

    def replace(source, target) -> None:
        if Path(target) == b:
            raise OSError(30, "Read-only file system")
        real(source, target)

    monkeypatch.setattr(os, "replace", replace)
    with pytest.raises(OSError):
        with atomic_outputs([a, b]) as (ta, tb):
            ta.write_bytes(b"new a")
            tb.write_bytes(b"new b")
    assert (a.read_bytes(), b.read_bytes()) == (b"new a", b"old b")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.parquet", "b.mcap"]


def test_a_writer_handed_a_temporary_path_writes_it_in_place(tmp_path: Path) -> None:
    """Writers that are atomic themselves (write_parquet, write_model) called on the temporary
    paths of an enclosing atomic_outputs: no temporary of a temporary, the lock is kept, and
    the enclosing call decides."""
    a, b = tmp_path / "a.parquet", tmp_path / "b.bin"
    table = experiences_to_table(small_experiences())
    with pytest.raises(_Boom):
        with atomic_outputs([a, b]) as (ta, tb):
            write_parquet(table, ta)
            inode = ta.stat().st_ino
            with atomic_output(tb) as inner:
                assert inner == tb
                inner.write_bytes(b"b")
            assert ta.stat().st_ino == inode  # still the locked file
            assert sorted(p.name for p in tmp_path.iterdir()) == sorted([ta.name, tb.name])
            raise _Boom()
    assert list(tmp_path.iterdir()) == []
    with atomic_outputs([a, b]) as (ta, tb):
        write_parquet(table, ta, kind="experiences")
        atomic.write_bytes_atomically(tb, b"b")
    assert output_kind(a) == "experiences" and b.read_bytes() == b"b"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.parquet", "b.bin"]


def test_an_output_named_twice_is_an_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="named twice"):
        with atomic_outputs([tmp_path / "a.parquet", tmp_path / "." / "a.parquet"]):
            pass
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("mode", [0o600, 0o640, 0o664, 0o444])
def test_a_replaced_output_keeps_its_permission_bits(tmp_path: Path, mode: int) -> None:
    target = tmp_path / "out.parquet"
    target.write_bytes(b"old")
    target.chmod(mode)
    previous = os.umask(0o022)
    try:
        with atomic_output(target) as temporary:
            temporary.write_bytes(b"new")
    finally:
        os.umask(previous)
    assert target.read_bytes() == b"new"
    assert stat.S_IMODE(target.stat().st_mode) == mode


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_a_new_output_follows_the_umask(tmp_path: Path, umask: int, mode: int) -> None:
    target = tmp_path / "new.parquet"
    previous = os.umask(umask)
    try:
        with atomic_output(target) as temporary:
            temporary.write_bytes(b"new")
    finally:
        os.umask(previous)
    assert stat.S_IMODE(target.stat().st_mode) == mode


def _aged(path: Path, seconds: float = 60.0) -> Path:
    when = time.time() - seconds
    os.utime(path, (when, when), follow_symlinks=False)
    return path


def test_stale_temporaries_of_the_target_and_only_those_are_removed(tmp_path: Path) -> None:
    target = tmp_path / "out.parquet"
    stale = tmp_path / ".out.parquet.ab_c1234.tmp"
    stale.write_bytes(b"left by a killed run")
    _aged(stale)
    young = tmp_path / ".out.parquet.zzzzzzzz.tmp"
    young.write_bytes(b"just made: perhaps not locked yet")
    kept = {
        ".out.parquet.abc.tmp": b"not our pattern (3 characters)",
        ".out.parquet.ABCDEFGH.tmp": b"not our pattern (capitals)",
        ".other.parquet.abcdefgh.tmp": b"another target's",
        "out.parquet.abcdefgh.tmp": b"not hidden",
        ".out.parquet.abcdefgh.tmp.bak": b"something else",
        "notes.txt": b"the user's",
    }
    for name, data in kept.items():
        (tmp_path / name).write_bytes(data)
        _aged(tmp_path / name)
    folder = tmp_path / ".out.parquet.folder00.tmp"
    folder.mkdir()
    _aged(folder)
    link = tmp_path / ".out.parquet.link0000.tmp"
    link.symlink_to(tmp_path / "notes.txt")
    _aged(link)
    locked = tmp_path / ".out.parquet.locked00.tmp"
    locked.write_bytes(b"a live writer's")
    _aged(locked)
    import fcntl

    with open(locked, "rb") as holder:
        fcntl.flock(holder.fileno(), fcntl.LOCK_EX)
        with atomic_output(target) as temporary:
            temporary.write_bytes(b"result")
    assert not stale.exists()
    assert young.exists() and locked.exists() and folder.is_dir() and link.is_symlink()
    for name, data in kept.items():
        assert (tmp_path / name).read_bytes() == data
    assert target.read_bytes() == b"result"
    young.unlink()
    assert remove_stale_temporaries(target) == [locked]  # its writer is gone now


def test_a_long_target_name_gets_a_temporary_name_that_fits(tmp_path: Path) -> None:
    target = tmp_path / TOO_LONG_FOR_TEMPORARY
    with atomic_output(target) as temporary:
        assert len(temporary.name) <= 255
        assert temporary_name_pattern(target).match(temporary.name)
        temporary.write_bytes(b"x")
    assert target.read_bytes() == b"x"


def test_check_replaceable(tmp_path: Path) -> None:
    target = tmp_path / "results.parquet"
    assert check_replaceable(target, force=False) == target
    target.write_text("not ours")
    with pytest.raises(InputError, match=r"results.parquet: exists; --force replaces it"):
        check_replaceable(target, force=False)
    assert check_replaceable(target, force=True) == target
    with pytest.raises(InputError, match="folder"):
        check_replaceable(tmp_path, force=True)
    pipe = B.fifo(tmp_path / "pipe.parquet")
    with pytest.raises(InputError, match="not a regular file"):
        check_replaceable(pipe, force=True)
    dangling = tmp_path / "dangling.parquet"
    dangling.symlink_to(tmp_path / "nowhere")
    with pytest.raises(InputError, match="--force"):
        check_replaceable(dangling, force=False)
    assert check_replaceable(dangling, force=True) == dangling
    with pytest.raises(InputError, match="--force"):
        check_output(target, [], (".parquet",), force=False)
    assert check_output(target, [], (".parquet",)) == target  # the default keeps replacing
    assert target.read_text() == "not ours"
