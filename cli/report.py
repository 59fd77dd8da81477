"""Where the reports go: stderr (or stdout, for ``info`` and ``actions``), as rich text on a
terminal and as plain lines elsewhere, and a progress bar only on a terminal. What the reports
say is :mod:`execmodel.formats.terminal_report`."""

from __future__ import annotations

import contextlib
import functools
import sys
from collections.abc import Callable, Iterable, Iterator
from typing import TYPE_CHECKING

from execmodel.formats.terminal_report import plain_text

if TYPE_CHECKING:  # imported where used: a command that fails on its input imports none
    from rich.console import Console


class Report:
    """Where the reports go: stderr, as rich text on a terminal and as plain text elsewhere.

    On a terminal: rich tables, colour (unless ``NO_COLOR``), progress bars. In a pipe or a
    cron job: no colour, prose and paths never wrapped, tables as plain Markdown-style rows,
    no trailing spaces, so that ``grep`` and mail readers see whole lines. ``quiet``: nothing.
    """

    def __init__(self) -> None:
        self.quiet = False

    @functools.cached_property
    def terminal(self) -> Console:
        """The rich console on stderr, made at its first use (it reads the environment then)."""
        from rich.console import Console

        return Console(stderr=True, highlight=False)

    @property
    def is_terminal(self) -> bool:
        return self.terminal.is_terminal

    def print(self, *objects, **options) -> None:
        if self.quiet:
            return
        if self.is_terminal:
            self.terminal.print(*objects, **options)
            return
        sys.stderr.write(plain_text(*objects, **options) + "\n")


#: The report, on stderr (``--quiet``: nothing).
out = Report()


@contextlib.contextmanager
def progress(label: str, total: int) -> Iterator[Callable[[int], None]]:
    """A progress bar on an interactive terminal; nothing in pipelines and cron jobs."""
    if not out.is_terminal or out.quiet or total == 0:
        yield lambda done: None
        return
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    columns = (f"[bold]{label}", BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=out.terminal, transient=True) as bar:
        task = bar.add_task(label, total=total)
        yield lambda done: bar.advance(task, done)


def show(items: Iterable, to_stdout: bool = False) -> None:
    """Print a report's items (rich tables, lines of rich markup) one after another.

    ``to_stdout``: the items are the command's output (``info x.bag | grep goal``), on stdout,
    as a terminal or a pipe takes it; otherwise they are a report, on stderr.
    """
    shown = _stdout_report() if to_stdout else out
    for item in items:
        shown.print(item)


def _stdout_report() -> Report:
    """A report on stdout: rich on a terminal, plain lines in a pipe (as on stderr)."""

    class Stdout(Report):
        @functools.cached_property
        def terminal(self) -> Console:
            from rich.console import Console

            return Console(highlight=False)  # stdout

        def print(self, *objects, **options) -> None:
            if self.is_terminal or self.quiet:
                super().print(*objects, **options)
                return
            with contextlib.redirect_stderr(sys.stdout):  # the plain text goes to sys.stderr
                super().print(*objects, **options)

    report = Stdout()
    report.quiet = out.quiet
    return report
