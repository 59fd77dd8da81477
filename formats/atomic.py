"""Atomic output: write to a temporary file beside the target, then rename it into place.

- **One output** (:func:`atomic_output`) or **several** (:func:`atomic_outputs`): every temporary
  file is written first, and only when all of them are complete are they renamed onto their
  targets, so a command that writes several files commits all of them or none. If anything
  fails before the renames (the body raises, a temporary file cannot be made, a disk fills up,
  Ctrl-C), every temporary file is removed and every target is left as it was. The renames
  themselves are the one step that is best effort: ``os.replace`` of a complete file in the same
  folder does not fail in practice, but if one does (the folder was removed or made read-only in
  between), the targets renamed before it stay replaced, the others are left as they were, and
  every remaining temporary file is removed.
- **Permissions.** An output that replaces a file keeps that file's permission bits; a new file
  gets the usual ``0o666`` less the umask.
- **Temporary files** are named ``.NAME.XXXXXXXX.tmp`` (``NAME`` the target's name, shortened
  where the whole would be longer than the 255 bytes a file name may have; eight random
  characters from ``tempfile``) and held under an exclusive ``flock`` from creation to rename.
  A run killed meanwhile (even by SIGKILL) leaves its temporary file behind, but the kernel drops
  the lock with the process. Before writing a target, :func:`remove_stale_temporaries` removes the
  temporary files of that same target that match the pattern exactly, are regular files, are
  older than :data:`STALE_AFTER_SECONDS` (the moment between creating a file and locking it), and
  whose lock it can take, that is, whose writer is gone. A file being written right now is never
  removed, nor is any other file; where the file system has no locks, nothing is removed.
- **Names.** A target name longer than its folder takes fails before any temporary file is made
  (not at its rename). A target that is itself one of this process's temporary files (an atomic
  writer handed the temporary path of an enclosing :func:`atomic_outputs`) is written in place.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import re
import stat
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from .errors import InputError

#: A temporary file younger than this is left alone even when unlocked (it may be between its
#: creation and its lock); seconds.
STALE_AFTER_SECONDS = 2.0

_RANDOM = r"[a-z0-9_]{8}"  # tempfile's eight random characters


#: The longest file name most file systems take (bytes), and what the temporary name adds to it.
_NAME_MAX = 255
_ADDED = len(".") + len(".") + 8 + len(".tmp")


def _stem(target: Path) -> str:
    """The target's name as it appears in its temporary files' names: shortened (by whole
    characters) where the temporary name would be longer than a file name may be."""
    name = target.name
    while len(os.fsencode(name)) + _ADDED > _NAME_MAX and name:
        name = name[:-1]
    return name


def temporary_name_pattern(target: str | Path) -> re.Pattern[str]:
    """The names of the temporary files of ``target``: ``.NAME.XXXXXXXX.tmp``."""
    name = _stem(Path(target))
    return re.compile(re.escape(f".{name}.") + _RANDOM + re.escape(".tmp") + r"\Z")


def _folder(target: Path) -> Path:
    return target.parent if str(target.parent) else Path(".")


def remove_stale_temporaries(target: str | Path) -> list[Path]:
    """Remove the temporary files a killed run left beside ``target``; returns those removed.

    Only files named like :func:`temporary_name_pattern` of this target, regular, older than
    :data:`STALE_AFTER_SECONDS` and not locked by a live writer are removed; anything that cannot
    be checked is left alone.
    """
    target = Path(target)
    folder = _folder(target)
    pattern = temporary_name_pattern(target)
    removed: list[Path] = []
    try:
        entries = [entry.name for entry in os.scandir(folder) if pattern.match(entry.name)]
    except OSError:
        return removed
    now = time.time()
    for name in sorted(entries):
        path = folder / name
        try:
            seen = os.lstat(path)
        except OSError:
            continue
        if not stat.S_ISREG(seen.st_mode) or now - seen.st_mtime < STALE_AFTER_SECONDS:
            continue
        if _remove_if_unlocked(path, seen):
            removed.append(path)
    return removed


def _remove_if_unlocked(path: Path, seen: os.stat_result) -> bool:
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError:
        return False
    try:
        opened = os.fstat(fd)
        if (opened.st_dev, opened.st_ino) != (seen.st_dev, seen.st_ino):
            return False
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return False  # a live writer holds it (or the file system has no locks)
        try:
            current = os.lstat(path)
        except OSError:
            return False
        if (current.st_dev, current.st_ino) != (opened.st_dev, opened.st_ino):
            return False
        try:
            os.unlink(path)
        except OSError:
            return False
        return True
    finally:
        os.close(fd)


def check_replaceable(target: str | Path, force: bool) -> Path:
    """An output path that may be written: absent, or (with ``force``) a regular file.

    An existing output is InputError ``"exists; --force replaces it"`` unless ``force``; a folder,
    a pipe or a device in its place is InputError even with ``force``.
    """
    target = Path(target)
    try:
        found = os.stat(target)
    except FileNotFoundError:
        if os.path.lexists(target):  # a dangling symbolic link
            if not force:
                raise InputError(target, "exists (a broken link); --force replaces it") from None
        return target
    except OSError as error:
        raise InputError(target, f"cannot check the output: {error.strerror}") from None
    if stat.S_ISDIR(found.st_mode):
        raise InputError(target, "output is a folder")
    if not stat.S_ISREG(found.st_mode):
        raise InputError(target, "exists and is not a regular file (a pipe, a device or a socket?)")
    if not force:
        raise InputError(target, "exists; --force replaces it")
    return target


@dataclass
class _Temporary:
    """One temporary file: its path, the descriptor that holds its lock, and its target."""

    target: Path
    path: Path
    fd: int
    renamed: bool = False

    @classmethod
    def create(cls, target: Path) -> _Temporary:
        _check_name_length(target)
        remove_stale_temporaries(target)
        fd, name = tempfile.mkstemp(prefix=f".{_stem(target)}.", suffix=".tmp", dir=_folder(target))
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as error:
            if error.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.EINVAL):
                os.close(fd)
                with contextlib.suppress(OSError):
                    os.unlink(name)
                raise
            # A file system without locks: write unlocked (and nothing is ever removed there).
        return cls(target, Path(name), fd)

    def finish(self) -> None:
        """Flush the written bytes to disk and give the file the target's permission bits."""
        with open(self.path, "rb+") as stream:  # by name: the body may have made a new file
            os.fsync(stream.fileno())
        os.chmod(self.path, _mode_for(self.target))

    def discard(self) -> None:
        if not self.renamed:
            with contextlib.suppress(FileNotFoundError):
                self.path.unlink()

    def close(self) -> None:
        with contextlib.suppress(OSError):
            os.close(self.fd)


def _check_name_length(target: Path) -> None:
    """A target name the folder cannot hold fails now, before any output is written (and not
    at its rename, when the others may already be in place)."""
    try:
        limit = os.pathconf(_folder(target), "PC_NAME_MAX")
    except (OSError, ValueError):
        limit = _NAME_MAX
    if len(os.fsencode(target.name)) > limit:
        raise OSError(errno.ENAMETOOLONG, os.strerror(errno.ENAMETOOLONG), str(target))


def _mode_for(target: Path) -> int:
    """The permission bits of the file ``target`` replaces; a new file's from the umask."""
    try:
        found = os.stat(target)
    except OSError:
        return 0o666 & ~_umask()
    if stat.S_ISREG(found.st_mode):
        return stat.S_IMODE(found.st_mode)
    return 0o666 & ~_umask()


#: The temporary files this process is writing now (absolute paths): a write into one of them
#: (a writer called on the temporary path by an enclosing ``atomic_outputs``) writes it in place.
_ACTIVE: set[str] = set()


@contextlib.contextmanager
def atomic_outputs(targets: Sequence[str | Path]) -> Iterator[list[Path]]:
    """Yield one temporary path per target (same order); on success rename them all into place.

    Every temporary file is complete (written, flushed to disk) before the first rename. If the
    body raises, or a temporary file cannot be made, every temporary file is removed and no
    target is touched. A failure during the renames is best effort (see the module's notes).
    A target named twice is InputError. A target that is itself a temporary file an enclosing
    ``atomic_outputs`` is writing (a writer handed that temporary path) is yielded as it is and
    written in place: the enclosing call commits it, or removes it.
    """
    paths = [Path(t) for t in targets]
    keys = [os.path.abspath(p) for p in paths]
    for i, key in enumerate(keys):
        if key in keys[:i]:
            raise InputError(paths[i], "named twice as an output")
    temporaries: list[_Temporary] = []
    yielded: list[Path] = []
    try:
        try:
            for target, key in zip(paths, keys, strict=True):
                if key in _ACTIVE:
                    yielded.append(target)
                    continue
                temporary = _Temporary.create(target)
                temporaries.append(temporary)
                _ACTIVE.add(os.path.abspath(temporary.path))
                yielded.append(temporary.path)
            yield yielded
            for temporary in temporaries:
                temporary.finish()
        except BaseException:
            for temporary in temporaries:
                temporary.discard()
            raise
        try:
            for temporary in temporaries:
                os.replace(temporary.path, temporary.target)
                temporary.renamed = True
        finally:
            for temporary in temporaries:
                temporary.discard()
        for folder in dict.fromkeys(_folder(t.target) for t in temporaries):
            _sync_folder(folder)
    finally:
        for temporary in temporaries:
            _ACTIVE.discard(os.path.abspath(temporary.path))
            temporary.close()  # releases the lock


@contextlib.contextmanager
def atomic_output(target: str | Path) -> Iterator[Path]:
    """Yield a temporary path in the target's folder; on success rename it onto ``target``.

    If the body raises, the temporary file is removed and ``target`` is left untouched, so a crash
    never leaves half a file. ``atomic_outputs`` with one target.
    """
    with atomic_outputs([target]) as (temporary,):
        yield temporary


def write_bytes_atomically(target: str | Path, data: bytes) -> None:
    with atomic_output(target) as temporary:
        temporary.write_bytes(data)


def _sync_folder(folder: Path) -> None:
    """Make the renames durable (best effort: not every file system can sync a folder)."""
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
