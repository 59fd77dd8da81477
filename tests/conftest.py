"""Session-wide set-up: the robot-log fixture folders are written in the background.

``tests/test_robot_bags.py`` and ``tests/test_mcap_reading.py`` each read a folder of recordings
that takes seconds to write (``hsr_fixtures.write_all``, ``mcap_fixtures.write_all``: the same
independent writers, nothing of ``execmodel``). When a module of them is collected, its folder is
written by a process of its own from the start of the session, on the core that the tests,
which mostly run one at a time, leave idle; the module's fixture takes the finished folder (the
``fixture_files`` fixture). The files are those the writer's ``write_all`` makes in the test
process: ``python tests/hsr_fixtures.py DIR`` is the same call.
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


def pytest_collection_finish(session: pytest.Session) -> None:
    collected = {Path(str(item.fspath)).name for item in session.items}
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
