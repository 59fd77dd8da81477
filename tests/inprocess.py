"""Running the execmodel command line inside the test process (no interpreter start-up).

:func:`run` calls the console entry point exactly as the ``execmodel`` script does, with
``sys.argv``, the working folder and the standard streams swapped for the call, and returns
what a subprocess would: the exit code, stdout and stderr. Commands run one at a time (they
share the process's globals); the subprocess tests in ``cli_runner`` cover the real process.
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import typer.main
from cli_runner import exit_code
from execmodel.cli.app import app, main

_build_command = typer.main.get_command
_COMMAND = _build_command(app)


def _built_once(typer_instance: typer.Typer):
    """typer builds the click command from the functions' signatures on every call (about
    20 ms); here the command line's is built once, as a process that ran many commands would
    (click commands hold no state between invocations)."""
    return _COMMAND if typer_instance is app else _build_command(typer_instance)


typer.main.get_command = _built_once


@dataclass(frozen=True)
class Result:
    returncode: int
    stdout: str
    stderr: str


def run(cwd: Path, *args: str) -> Result:
    out, err = io.StringIO(), io.StringIO()
    argv, folder = sys.argv, os.getcwd()
    sys.argv = ["execmodel", *map(str, args)]
    code = 0
    try:
        os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                main()
            except SystemExit as stop:
                code = exit_code(stop)
    finally:
        sys.argv = argv
        os.chdir(folder)
    return Result(code, out.getvalue(), err.getvalue())
