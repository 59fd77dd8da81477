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

from execmodel.cli.app import main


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
                code = stop.code if isinstance(stop.code, int) else (0 if stop.code is None else 1)
    finally:
        sys.argv = argv
        os.chdir(folder)
    return Result(code, out.getvalue(), err.getvalue())
