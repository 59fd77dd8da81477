"""Running the execmodel command line from tests: real processes, real exit codes and streams.

Each CLI process pays the imports (about a second), so tests run their independent commands
concurrently with :func:`run_all`.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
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


def run_cli(cwd: Path, command: Job) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in CONTROLLED}
    env.update(command.env)
    return subprocess.run(
        [*CLI, *command.args], cwd=cwd, env=env, capture_output=True, text=True, timeout=300
    )


def run_all(cwd: Path, jobs: dict[str, Job]) -> dict[str, subprocess.CompletedProcess[str]]:
    """Run independent commands concurrently (they only share read-only inputs)."""
    workers = min(8, max(2, os.cpu_count() or 2))
    with ThreadPoolExecutor(max_workers=workers) as pool:
        futures = {name: pool.submit(run_cli, cwd, command) for name, command in jobs.items()}
        return {name: future.result() for name, future in futures.items()}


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
