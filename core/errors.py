"""The errors core raises for data it cannot work with, so that callers need not read messages.

A :class:`DataError` is about the experiences (too few to learn from, a mode the model has
not seen, an unknown relation in an annotation): ``source`` names where the offending rows came
from (an experience's ``source``), and the command line reports it as bad input in that file. A
setting out of its bounds is a :class:`~.settings.SettingError`, which names its field.
"""

from __future__ import annotations


class DataError(ValueError):
    """Experiences core cannot work with; ``source`` is where they came from (or None)."""

    def __init__(self, source: str | None, problem: str) -> None:
        self.source = source
        self.problem = problem
        super().__init__(problem)

    def __reduce__(self):  # pickles with its fields, to cross process boundaries
        return (type(self), (self.source, self.problem))


class SchedulerError(ValueError):
    """A Dask scheduler that cannot be used: not an address, not answering, not installed."""
