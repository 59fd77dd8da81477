"""Files on disk: the checks before a byte of an input is read, bounded whole reads, TOML, and
the checks on an output path before anything is written.

Every reader refuses what is not a regular file before reading a byte of it (a named pipe
would block the reader forever, a device such as ``/dev/zero`` never ends): it opens the file
with :func:`open_regular` (or :func:`read_regular_bytes`), or, where a library opens the path
itself (pyarrow, rosbags), checks it first with :func:`check_regular_file`. Files read whole
into memory (TOML profiles and preconditions, JSON) are refused beyond :data:`READ_WHOLE_LIMIT`
(64 MiB) before they are read; logs are streamed or read by column and have no size limit.
"""

from __future__ import annotations

import os
import stat
from collections.abc import Sequence
from pathlib import Path
from typing import BinaryIO

from .atomic import check_replaceable
from .errors import InputError

#: The largest file read whole into memory (TOML profiles and preconditions, JSON model files).
READ_WHOLE_LIMIT = 64 * 2**20

NOT_REGULAR = "not a regular file (a pipe, a device or a socket?)"


def _size_in_words(count: int) -> str:
    if count >= 2**20:
        return f"{count / 2**20:.0f} MiB"
    return f"{count} bytes"


def check_regular_file(path: str | Path) -> os.stat_result:
    """The file's status, if it is a regular file (following links); InputError otherwise:
    missing, a folder, a pipe, a device, a socket, or not accessible."""
    path = Path(path)
    try:
        found = os.stat(path)
    except OSError as error:
        raise InputError(path, f"cannot read: {error.strerror or error}") from None
    if stat.S_ISDIR(found.st_mode):
        raise InputError(path, "is a folder, not a file")
    if not stat.S_ISREG(found.st_mode):
        raise InputError(path, NOT_REGULAR)
    return found


def open_regular(path: str | Path, limit: int | None = None) -> BinaryIO:
    """Open a regular file for reading (binary); InputError for anything else.

    The path is checked before it is opened (so a device is never opened), opened without
    blocking (so a pipe put there in between cannot hang the open) and checked again through the
    open descriptor. With ``limit``, a file larger than ``limit`` bytes is InputError too.
    """
    path = Path(path)
    check_regular_file(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as error:
        raise InputError(path, f"cannot read: {error.strerror or error}") from None
    try:
        found = os.fstat(fd)
        if not stat.S_ISREG(found.st_mode):
            raise InputError(path, NOT_REGULAR)
        if limit is not None and found.st_size > limit:
            size, most = _size_in_words(found.st_size), _size_in_words(limit)
            raise InputError(path, f"too large ({size}; at most {most} is read)")
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_regular_bytes(path: str | Path, limit: int = READ_WHOLE_LIMIT) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes (see :func:`open_regular`)."""
    path = Path(path)
    with open_regular(path, limit) as stream:
        try:
            data = stream.read(limit + 1)
        except OSError as error:
            raise InputError(path, f"cannot read: {error.strerror or error}") from None
    if len(data) > limit:  # it grew since it was checked
        raise InputError(path, f"too large (more than {_size_in_words(limit)})")
    return data


def read_regular_text(path: str | Path, limit: int = READ_WHOLE_LIMIT) -> str:
    """A regular file's UTF-8 text, of at most ``limit`` bytes."""
    data = read_regular_bytes(path, limit)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise InputError(path, f"not UTF-8 text (byte {error.start})") from None


def read_toml(path: str | Path, what: str) -> dict:
    """A TOML document from a regular UTF-8 file of at most 64 MiB; ``what`` names it in the
    error ("cannot read the profile: ...")."""
    import tomllib

    from .errors import one_line

    text = read_regular_text(path)
    try:
        return tomllib.loads(text)
    except (tomllib.TOMLDecodeError, RecursionError) as error:
        raise InputError(path, f"cannot read {what}: {one_line(error, 200)}") from None


def check_output(
    target: str | Path, inputs: Sequence[Path], suffixes: Sequence[str], force: bool = True
) -> Path:
    """Validate an output path: a known ending, an existing folder, never one of the inputs, and
    (``force`` False) not an existing file (:func:`~.atomic.check_replaceable`)."""
    target = Path(target)
    if suffixes and target.suffix.lower() not in suffixes:
        raise InputError(target, f"output must end in {' or '.join(suffixes)}")
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(target, f"output folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InputError(target, f"output folder {folder} is not writable")
    if target.exists():
        for path in inputs:
            if path.exists() and target.samefile(path):
                raise InputError(target, "refusing to overwrite an input file")
    if target.is_dir():
        raise InputError(target, "output is a folder")
    check_replaceable(target, force)
    return target
