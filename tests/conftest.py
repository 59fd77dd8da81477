"""Session-wide set-up: slow inputs are made in the background while other tests run.

Some test modules read a folder of recordings that takes seconds to write: ``write_all`` of a
fixture writer in ``tests/fixtures/`` (independent writers, nothing of ``execmodel``), see
:data:`WRITERS`. When a module that reads one is collected, the folder is written by a process
of its own from the start of the session, on the core that the tests, which mostly run one at a
time, leave idle; the module's fixture takes the finished folder (the ``fixture_files``
fixture), a copy of its own when another collected module reads it too. The files are those the
writer's ``write_all`` makes in the test process: ``python tests/fixtures/hsr_fixtures.py DIR``
is the same call.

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

#: Fixture writer (a module of tests/fixtures/) -> the test modules that read the folder its
#: ``write_all`` makes.
WRITERS = {
    "hsr_fixtures": ("test_robot_bags.py",),
    "mcap_fixtures": ("test_mcap_reading.py",),
    "tf_fixtures": ("test_tf_rules.py", "test_info.py"),
    "recording_copies": ("test_containers.py",),
}

ORACLE_MODULE = "test_diagnosis_oracle.py"

#: Background work by name: its process and its temporary folder (removed at the end).
_BACKGROUND: dict[str, tuple[subprocess.Popen[str], Path]] = {}
_FINISHED: list[Path] = []  # the folders of background work already taken
#: Finished fixture folders by writer: the writer's standard output, the folder, and how many
#: collected modules are still to take it (the last one is handed the files themselves).
_WRITTEN: dict[str, tuple[str, Path]] = {}
_READERS: dict[str, int] = {}


def pytest_collection_modifyitems(session: pytest.Session, config, items: list) -> None:
    """The oracle module last: its samples are being made meanwhile."""
    items.sort(key=lambda item: Path(str(item.fspath)).name == ORACLE_MODULE)


def pytest_collection_finish(session: pytest.Session) -> None:
    collected = {Path(str(item.fspath)).name for item in session.items}
    if ORACLE_MODULE in collected:
        _start("oracle", ORACLE_MODULE, lambda folder: folder / "samples.npz")
    for writer, modules in WRITERS.items():
        readers = len(collected.intersection(modules))
        if readers:
            _READERS[writer] = readers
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
    ``root`` (empty) for the last module that reads it and copied for the others, or, without
    one, written here and now."""
    name = writer.__name__.rpartition(".")[2]  # fixtures.hsr_fixtures: hsr_fixtures
    if name not in _WRITTEN:
        done = _finished(name)
        if done is None:
            return dict(writer.write_all(root).paths)
        _WRITTEN[name] = done
    out, folder = _WRITTEN[name]
    _READERS[name] -= 1
    last = _READERS[name] <= 0
    if last:
        del _WRITTEN[name]  # a module that reads it after all the counted ones writes its own
    files = folder / "files"
    for entry in files.iterdir():
        if last:
            shutil.move(entry, root / entry.name)
        elif entry.is_dir():
            shutil.copytree(entry, root / entry.name, symlinks=True)
        else:
            shutil.copy2(entry, root / entry.name, follow_symlinks=False)
    paths = {}
    for line in out.splitlines():
        key, path = line.split(None, 1)
        paths[key] = root / Path(path).relative_to(files)
    return paths
