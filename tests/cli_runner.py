"""Running the execmodel command line from tests: exit codes and streams as a shell sees them.

By default each command runs in this process (``tests/inprocess.py``: the console entry point
with ``sys.argv``, the working folder, the environment and the streams swapped for the call),
one at a time, which spares every command the interpreter's start-up and imports. With
``EXECMODEL_TEST_SUBPROCESS=1`` every command is a real process instead, run concurrently; CI
runs a few modules that way too (``tests/test_subprocess.py``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

CLI = [sys.executable, "-m", "execmodel.cli.app"]

#: Environment variables that change what the tool prints or stamps; the tests set them explicitly.
CONTROLLED = ("SOURCE_DATE_EPOCH", "FORCE_COLOR", "NO_COLOR", "TTY_COMPATIBLE", "TTY_INTERACTIVE")


@dataclass(frozen=True)
class Job:
    """One command line, with the environment variables it sets."""

    args: tuple[str, ...]
    env: dict[str, str] = field(default_factory=dict)


def job(*args: str, **env: str) -> Job:
    return Job(tuple(args), dict(env))


#: Every command in a process of its own (what a shell sees) rather than in this one.
SUBPROCESS = os.environ.get("EXECMODEL_TEST_SUBPROCESS") == "1"

#: Held by whatever changes os.environ, sys.argv or the cwd for a while: the in-process commands
#: share them (and so does the start of ``forked_cli``'s server).
PROCESS_STATE = threading.Lock()


def exit_code(stop: SystemExit) -> int:
    """The exit code a process ends with on ``stop``, as the interpreter maps it."""
    return stop.code if isinstance(stop.code, int) else (0 if stop.code is None else 1)


#: Read when the terminal console is made (at the first report of the process), so a command
#: that sets them needs its own process.
TERMINAL = ("FORCE_COLOR", "NO_COLOR", "TTY_COMPATIBLE", "TTY_INTERACTIVE")


def run_cli(cwd: Path, command: Job) -> subprocess.CompletedProcess[str]:
    if SUBPROCESS or set(command.env) & set(TERMINAL):
        return run_process(cwd, command)
    import inprocess

    with PROCESS_STATE:
        saved = dict(os.environ)
        try:
            for name in CONTROLLED:
                os.environ.pop(name, None)
            os.environ.update(command.env)
            result = inprocess.run(cwd, *command.args)
        finally:
            os.environ.clear()
            os.environ.update(saved)
    return subprocess.CompletedProcess(
        [*CLI, *command.args], result.returncode, result.stdout, result.stderr
    )


def run(cwd: Path, *args: str | Path, **env: str) -> subprocess.CompletedProcess[str]:
    """``execmodel ARGS...`` in ``cwd`` (in this process unless told otherwise, as above)."""
    return run_cli(cwd, job(*map(str, args), **env))


def run_process(cwd: Path, command: Job) -> subprocess.CompletedProcess[str]:
    """The command as a real process."""
    env = {k: v for k, v in os.environ.items() if k not in CONTROLLED}
    env.update(command.env)
    return subprocess.run(
        [*CLI, *command.args], cwd=cwd, env=env, capture_output=True, text=True, timeout=300
    )


def run_all(cwd: Path, jobs: dict[str, Job]) -> dict[str, subprocess.CompletedProcess[str]]:
    """Run independent commands (concurrently when they are processes)."""
    if not SUBPROCESS:
        return {name: run_cli(cwd, command) for name, command in jobs.items()}
    workers = min(8, max(2, os.cpu_count() or 2))
    with ThreadPoolExecutor(max_workers=workers) as pool:
        futures = {name: pool.submit(run_cli, cwd, command) for name, command in jobs.items()}
        return {name: future.result() for name, future in futures.items()}


def ok(cwd: Path, *args: str | Path, **env: str) -> subprocess.CompletedProcess[str]:
    """``execmodel ARGS...`` in ``cwd`` (as :func:`run`), which must exit 0 (else its stderr
    is the failure); its result."""
    done = run(cwd, *args, **env)
    assert done.returncode == 0, done.stderr
    return done


def only_json_line(result: subprocess.CompletedProcess[str]) -> dict:
    """The command succeeded and its stdout is exactly one JSON object on one line."""
    assert result.returncode == 0, result.stderr
    assert result.stdout.endswith("\n") and result.stdout.count("\n") == 1, result.stdout
    summary = json.loads(result.stdout)
    assert isinstance(summary, dict)
    return summary


def bad_input(result: subprocess.CompletedProcess[str]) -> str:
    """Exit 2, exactly one line on stderr, no traceback; returns the line.

    stdout is empty, or with ``--json`` one JSON object whose ``error`` is that line's message.
    """
    assert result.returncode == 2, (result.returncode, result.stderr)
    if "--json" in result.args:
        error = json.loads(result.stdout)
        assert result.stdout.count("\n") == 1 and set(error) == {"error", "exit_code"}
        assert error["exit_code"] == 2 and error["error"] in result.stderr
    else:
        assert result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    return lines[0]
