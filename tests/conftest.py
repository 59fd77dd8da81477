"""Session-wide set-up: slow inputs are made in the background while other tests run.

``tests/test_robot_bags.py`` and ``tests/test_mcap_reading.py`` each read a folder of recordings
that takes seconds to write (``hsr_fixtures.write_all``, ``mcap_fixtures.write_all``: the same
independent writers, nothing of ``execmodel``). When a module of them is collected, its folder is
written by a process of its own from the start of the session, on the core that the tests,
which mostly run one at a time, leave idle; the module's fixture takes the finished folder (the
``fixture_files`` fixture). The files are those the writer's ``write_all`` makes in the test
process: ``python tests/hsr_fixtures.py DIR`` is the same call.

Likewise the plain Algorithm 1's samples that ``tests/test_diagnosis_oracle.py`` compares
against (about 10 s of pure Python): ``python tests/test_diagnosis_oracle.py OUT.npz`` makes them
with the module's own seeds, and the module runs last, so that they are ready by then.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

HERE = Path(__file__).parent

#: Test module -> the fixture writer whose ``write_all`` makes its folder.
WRITERS = {"test_robot_bags.py": "hsr_fixtures", "test_mcap_reading.py": "mcap_fixtures"}

_BACKGROUND: dict[str, tuple[subprocess.Popen[str], Path]] = {}

_LEFT: list[Path] = []  # folders of finished background work, removed at the end

ORACLE_MODULE = "test_diagnosis_oracle.py"


def pytest_collection_modifyitems(session: pytest.Session, config, items: list) -> None:
    """The oracle module last: its samples are being made meanwhile."""
    items.sort(key=lambda item: Path(str(item.fspath)).name == ORACLE_MODULE)


def pytest_collection_finish(session: pytest.Session) -> None:
    collected = {Path(str(item.fspath)).name for item in session.items}
    if ORACLE_MODULE in collected:
        folder = Path(tempfile.mkdtemp(prefix="execmodel-oracle-"))
        process = subprocess.Popen(
            [sys.executable, str(HERE / ORACLE_MODULE), str(folder / "samples.npz")],
            cwd=HERE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        _BACKGROUND["oracle"] = (process, folder / "files")
    for module, writer in WRITERS.items():
        if module in collected:
            folder = Path(tempfile.mkdtemp(prefix=f"execmodel-{writer}-")) / "files"
            process = subprocess.Popen(
                [sys.executable, str(HERE / f"{writer}.py"), str(folder)],
                cwd=HERE,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
            _BACKGROUND[writer] = (process, folder)


def pytest_sessionfinish(session: pytest.Session) -> None:
    for process, folder in _BACKGROUND.values():
        if process.poll() is None:
            process.kill()
        process.communicate()
        shutil.rmtree(folder.parent, ignore_errors=True)
    for folder in _LEFT:
        shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture(scope="session")
def oracle_samples():
    """``oracle_samples()``: the path of the oracle samples made in the background, once they
    are made, or None when no process was started (then the module makes them itself)."""

    def wait() -> Path | None:
        started = _BACKGROUND.pop("oracle", None)
        if started is None:
            return None
        process, folder = started
        _LEFT.append(folder.parent)
        _, err = process.communicate()
        assert process.returncode == 0, err
        return folder.parent / "samples.npz"

    return wait


@pytest.fixture(scope="session")
def fixture_files():
    """``fixture_files(writer, root)``: ``writer.write_all(root).paths`` (see the module)."""
    return _fixture_files


def _fixture_files(writer, root: Path) -> dict[str, Path]:
    """``writer.write_all(root).paths``: the folder the background process wrote, moved into
    ``root`` (empty), or, without one, written here and now."""
    started = _BACKGROUND.pop(writer.__name__, None)
    if started is None:
        return dict(writer.write_all(root).paths)
    process, folder = started
    out, err = process.communicate()
    assert process.returncode == 0, err
    for entry in folder.iterdir():
        shutil.move(entry, root / entry.name)
    shutil.rmtree(folder.parent)
    paths = {}
    for line in out.splitlines():
        name, path = line.split(None, 1)
        paths[name] = root / Path(path).relative_to(folder)
    return paths
