"""The one error type for bad input: it names the file and says what is wrong in one line."""

from __future__ import annotations

from pathlib import Path


class InputError(Exception):
    """A file (or an argument) that cannot be used as given.

    ``str(error)`` is one line: ``"<path>: <problem>"``.
    """

    def __init__(self, path: str | Path | None, problem: str) -> None:
        self.path = None if path is None else str(path)
        self.problem = problem
        super().__init__(problem if path is None else f"{path}: {problem}")
