"""Killed writes: ``simulate`` killed with SIGKILL at several moments of a long write leaves the
older output as it was; a later run removes the temporary file the killed one left, and a
temporary file that a live writer holds is never removed. Real processes (``slow``): a new
interpreter for the kill while it starts, processes forked from one that has imported the tool
(``forked_cli``) for the kills while it writes.
"""

from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest
from cli_runner import run
from execmodel.formats import atomic
from execmodel.formats.atomic import remove_stale_temporaries, temporary_name_pattern
from execmodel.formats.foxglove_layout import layout_path
from forked_cli import ForkedProcess
from reliability_helpers import process_env


def _force(command: str) -> list[str]:
    """``--force`` where the command has it (an existing output is refused without it)."""
    import typer.main
    from execmodel.cli.app import app

    params = typer.main.get_command(app).commands[command].params  # type: ignore[attr-defined]
    return ["--force"] if any("--force" in p.opts for p in params) else []


def _start(cwd: Path, *args: str) -> subprocess.Popen[bytes]:
    """A new interpreter, which imports the tool before it writes anything."""
    return subprocess.Popen(
        [sys.executable, "-m", "execmodel.cli.app", *args],
        cwd=cwd,
        env=process_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def _start_writing(cwd: Path, *args: str) -> ForkedProcess:
    """A process forked from one that has imported the tool: it starts writing at once (a new
    interpreter spent half a second importing before it did, for each of the kills)."""
    return ForkedProcess(cwd, list(args), process_env())


def _temporaries(target: Path) -> list[Path]:
    pattern = temporary_name_pattern(target)
    return sorted(p for p in target.parent.iterdir() if pattern.match(p.name))


def _wait_for_new_temporary(target: Path, known: list[Path], process) -> Path:
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        new = [p for p in _temporaries(target) if p not in known]
        if new:
            return new[0]
        assert process.poll() is None, "the write ended before its temporary file was seen"
        time.sleep(0.005)
    raise AssertionError("no temporary file appeared")


def _wait_until_written(path: Path, process) -> None:
    """A temporary file is locked before its first byte; a file seen with none may still be
    in the instant between its creation and its lock (which the stale age covers)."""
    deadline = time.monotonic() + 60
    while path.stat().st_size == 0:
        assert process.poll() is None, "the write ended before it wrote"
        assert time.monotonic() < deadline, "nothing was written"
        time.sleep(0.005)


def _kill(process: subprocess.Popen[bytes] | ForkedProcess) -> None:
    process.send_signal(signal.SIGKILL)
    assert process.wait(timeout=30) == -signal.SIGKILL, "the write ended before it was killed"


LONG_WRITE = ("simulate", "--episodes", "50000", "--seed", "5")  # writes for seconds


@pytest.mark.slow
def test_a_killed_write_keeps_the_old_output_and_a_later_run_cleans_up(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    target = tmp_path / "big.mcap"
    old = b"an older output that must survive\n"
    target.write_bytes(old)
    target.chmod(0o640)
    command = [*LONG_WRITE, "-o", target.name, *_force("simulate")]

    def unharmed() -> None:
        assert target.read_bytes() == old
        assert stat.S_IMODE(target.stat().st_mode) == 0o640

    # Killed while it starts, before it writes anything.
    early = _start(tmp_path, *command)
    time.sleep(0.2)
    _kill(early)
    unharmed()
    assert _temporaries(target) == []

    # Killed as its temporary file appears, then in the middle of writing it. Each run may
    # remove what the run before it left (once that is older than STALE_AFTER_SECONDS).
    seen: list[Path] = []
    for delay in (0.0, 0.5):
        process = _start_writing(tmp_path, *command)
        own = _wait_for_new_temporary(target, seen, process)
        time.sleep(delay)
        _kill(process)
        unharmed()
        assert own in _temporaries(target)
        seen.append(own)
        assert set(_temporaries(target)) <= set(seen)

    # A temporary file that a live writer holds is never removed, however old it looks; the
    # dead runs' files are.
    monkeypatch.setattr(atomic, "STALE_AFTER_SECONDS", -1.0)
    live = _start_writing(tmp_path, *command)
    held = _wait_for_new_temporary(target, seen, live)
    _wait_until_written(held, live)
    removed = remove_stale_temporaries(target)
    assert held not in removed and held.exists()
    assert set(removed) <= set(seen)
    assert _temporaries(target) == [held]
    _kill(live)
    monkeypatch.undo()
    unharmed()

    # A later run removes what the killed one left, writes its output, keeps the permissions.
    # Aged by their times rather than by waiting (a file the killed runs left, of the
    # recording or of its layout, is removed once older than STALE_AFTER_SECONDS).
    aged = time.time() - atomic.STALE_AFTER_SECONDS - 60
    for output in (target, layout_path(target)):
        for left in _temporaries(output):
            os.utime(left, (aged, aged))
    finished = run(tmp_path, "simulate", "--episodes", "3", "-o", target.name, *_force("simulate"))
    assert finished.returncode == 0, finished.stderr
    assert _temporaries(target) == []
    assert target.read_bytes().startswith(b"\x89MCAP0\r\n")
    assert stat.S_IMODE(target.stat().st_mode) == 0o640
    # The MCAP and its Foxglove layout, and no temporary file of either.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["big.layout.json", "big.mcap"]
