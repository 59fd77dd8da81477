"""The one error type for bad input: it names the file and says what is wrong in one line."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path


def one_line(text: str, limit: int | None = None) -> str:
    """``text`` on one line: every run of whitespace (newlines too) becomes one space; cut to
    ``limit`` characters (ending in "...") when given."""
    flat = " ".join(str(text).split())
    if limit is not None and len(flat) > limit:
        flat = flat[: max(limit - 3, 0)] + "..."
    return flat


def _printable(name: str) -> str:
    """A file name as it can be printed on one line: control characters escaped."""
    if name.isprintable():
        return name
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in name)


class InputError(Exception):
    """A file (or an argument) that cannot be used as given.

    ``str(error)`` is one line: ``"<path>: <problem>"``. Line breaks in the problem (a library's
    multi-line message) become spaces, and control characters in the path are escaped, so that
    the line is one line whatever the file was called.
    """

    def __init__(self, path: str | Path | None, problem: str) -> None:
        self.path = None if path is None else str(path)
        self.problem = one_line(problem)
        shown = None if self.path is None else _printable(self.path)
        super().__init__(self.problem if shown is None else f"{shown}: {self.problem}")

    def __reduce__(self):
        # Rebuilt from (path, problem), so that an error raised in a worker process or on a
        # cluster reaches the client as the same one-line error.
        return (type(self), (self.path, self.problem))


def bad_input_errors() -> tuple[type[Exception], ...]:
    """What errors are bad input (exit 2), whatever raised them: ours, core's, the machine's."""
    from execmodel.core.errors import DataError, SchedulerError
    from execmodel.core.settings import SettingError

    return (InputError, SettingError, DataError, SchedulerError, OSError)


def bad_input_line(error: Exception, option_of: Callable[[str], str]) -> str:
    """The one line of bad input: a file and its problem, an option and what it allows
    (``option_of`` names the option of a setting's field), or the machine's answer about a
    file (full disk, permissions)."""
    from execmodel.core.errors import DataError, SchedulerError
    from execmodel.core.settings import SettingError

    if isinstance(error, SettingError):
        return f"{option_of(error.field)}: {error}"
    if isinstance(error, DataError):
        return str(InputError(error.source, error.problem))
    if isinstance(error, SchedulerError):
        return f"--scheduler {error}"
    if isinstance(error, OSError) and not isinstance(error, InputError):
        where = f"{error.filename}: " if error.filename else ""
        return f"{where}{error.strerror or error}"
    return str(error)
