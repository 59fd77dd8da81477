"""Session-wide set-up: slow inputs are made in the background while other tests run.

``tests/test_robot_bags.py`` and ``tests/test_mcap_reading.py`` each read a folder of recordings
that takes seconds to write (``write_all`` of ``fixtures/hsr_fixtures.py`` and of
``fixtures/mcap_fixtures.py``: independent writers, nothing of ``execmodel``). When a module of
them is collected, its folder is written by a process of its own from the start of the session,
on the core that the tests, which mostly run one at a time, leave idle; the module's fixture takes the finished folder (the
``fixture_files`` fixture). The files are those the writer's ``write_all`` makes in the test
process: ``python tests/fixtures/hsr_fixtures.py DIR`` is the same call.

Likewise the plain Algorithm 1's samples that ``tests/test_diagnosis_oracle.py`` compares
against (about 10 s of pure Python): ``python tests/test_diagnosis_oracle.py OUT.npz`` makes them
with the module's own seeds, and the module runs last, so that they are ready by then.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import pytest

HERE = Path(__file__).parent

#: Test module -> the fixture writer (a module of tests/fixtures/) whose ``write_all`` makes
#: its folder.
WRITERS = {"test_robot_bags.py": "hsr_fixtures", "test_mcap_reading.py": "mcap_fixtures"}

ORACLE_MODULE = "test_diagnosis_oracle.py"

#: Background work by name: its process and its temporary folder (removed at the end).
_BACKGROUND: dict[str, tuple[subprocess.Popen[str], Path]] = {}
_FINISHED: list[Path] = []  # the folders of background work already taken


def pytest_collection_modifyitems(session: pytest.Session, config, items: list) -> None:
    """The oracle module last: its samples are being made meanwhile."""
    items.sort(key=lambda item: Path(str(item.fspath)).name == ORACLE_MODULE)


def pytest_collection_finish(session: pytest.Session) -> None:
    collected = {Path(str(item.fspath)).name for item in session.items}
    if ORACLE_MODULE in collected:
        _start("oracle", ORACLE_MODULE, lambda folder: folder / "samples.npz")
    for module, writer in WRITERS.items():
        if module in collected:
            _start(writer, f"fixtures/{writer}.py", lambda folder: folder / "files")


def _start(name: str, script: str, output: Callable[[Path], Path]) -> None:
    """``python tests/SCRIPT OUTPUT`` in the background, OUTPUT inside a new temporary folder."""
    folder = Path(tempfile.mkdtemp(prefix=f"execmodel-{name}-"))
    process = subprocess.Popen(
        [sys.executable, str(HERE / script), str(output(folder))],
        cwd=HERE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    _BACKGROUND[name] = (process, folder)


def _finished(name: str) -> tuple[str, Path] | None:
    """Background work ``name`` once done: its standard output and its folder; None when it
    was not started."""
    started = _BACKGROUND.pop(name, None)
    if started is None:
        return None
    process, folder = started
    _FINISHED.append(folder)
    out, err = process.communicate()
    assert process.returncode == 0, err
    return out, folder


def pytest_sessionfinish(session: pytest.Session) -> None:
    for process, folder in _BACKGROUND.values():
        if process.poll() is None:
            process.kill()
        process.communicate()
        shutil.rmtree(folder, ignore_errors=True)
    for folder in _FINISHED:
        shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture(scope="session")
def oracle_samples():
    """``oracle_samples()``: the path of the oracle samples made in the background, once they
    are made, or None when no process was started (then the module makes them itself)."""

    def wait() -> Path | None:
        done = _finished("oracle")
        return None if done is None else done[1] / "samples.npz"

    return wait


@pytest.fixture(scope="session")
def fixture_files():
    """``fixture_files(writer, root)``: ``writer.write_all(root).paths`` (see the module)."""
    return _fixture_files


def _fixture_files(writer, root: Path) -> dict[str, Path]:
    """``writer.write_all(root).paths``: the folder the background process wrote, moved into
    ``root`` (empty), or, without one, written here and now."""
    done = _finished(writer.__name__.rpartition(".")[2])  # fixtures.hsr_fixtures: hsr_fixtures
    if done is None:
        return dict(writer.write_all(root).paths)
    out, folder = done
    files = folder / "files"
    for entry in files.iterdir():
        shutil.move(entry, root / entry.name)
    paths = {}
    for line in out.splitlines():
        name, path = line.split(None, 1)
        paths[name] = root / Path(path).relative_to(files)
    return paths
