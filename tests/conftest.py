"""Session-wide set-up: slow inputs are made once per run, in the background, while tests run.

Some test modules read a folder of recordings that takes seconds to write: ``write_all`` of a
fixture writer in ``tests/fixtures/`` (independent writers, nothing of ``execmodel``), see
:data:`WRITERS`. When a module that reads one is collected, the folder is written in the
background from the start of the session (``fixtures/background.py``: one process imports the
writers, and forks one child a writer); the module's fixture takes a copy of the finished folder
(the ``fixture_files`` fixture). The files are those the writer's ``write_all`` makes in
the test process: ``python tests/fixtures/hsr_fixtures.py DIR`` is the same call.

Likewise the plain Algorithm 1's samples that ``tests/test_diagnosis_oracle.py`` compares
against (about 20 s of pure Python): they are committed (``tests/fixtures/oracle_samples.npz``,
with the key of the code that made them); only when that file is not current are they made by
``python tests/test_diagnosis_oracle.py OUT.npz`` in the background, and the module runs after
the slow ones (:data:`FIRST`), so that they are ready by then.

The suite runs in parallel (pytest-xdist, ``-n auto --dist loadfile`` in pyproject.toml: each
module runs whole in one worker, so its module-scoped fixtures are made once). Every worker
collects every test, so the background work is claimed by whichever worker makes its folder
first, inside the folder the workers share (the parent of their ``--basetemp``); the others
wait for the ``returncode`` file that the owner writes when the process ends. A run in one
process (``-n 0``) does the same in a temporary folder of its own.
"""

from __future__ import annotations

import atexit
import gc
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from fixtures.background import write_returncode

HERE = Path(__file__).parent

if os.environ.get("PYTEST_XDIST_WORKER"):
    # The workers are the parallelism: a worker whose BLAS starts a thread per core as well
    # oversubscribes the cores, and OpenBLAS's threads spin while they wait for one (the
    # Gaussian-process tests took three times the CPU). Set before numpy is first imported,
    # and inherited by the commands the tests run as processes.
    for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_variable, "1")

    def _end_at_once() -> None:
        """A worker's results are all with the controller when it exits, and the exit
        handlers registered after this one (multiprocessing's, logging's) have run: what is
        left, tearing down the interpreter's modules and objects (a quarter of a million of
        them), took a second at the end of every run, while the controller waited for it."""
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)

    atexit.register(_end_at_once)  # registered first, so run last

#: Fixture writer (a module of tests/fixtures/) -> the test modules that read the folder its
#: ``write_all`` makes.
WRITERS = {
    "hsr_fixtures": ("test_robot_bags.py",),
    "mcap_fixtures": ("test_mcap_reading.py",),
    "tf_fixtures": ("test_tf_rules.py", "test_info.py"),
    "recording_copies": ("test_containers.py",),
}

ORACLE_MODULE = "test_diagnosis_oracle.py"

#: The slowest modules, slowest first (seconds per module, measured in a parallel run): they
#: run before the others, so that the workers end on short modules, and together. Two
#: exceptions: the bad-input corpus, whose pipe cases have a short timeout, once the fixture
#: writers are done, and the oracle module last of these, so that its samples, made in the
#: background from the start when the committed ones are not current, are ready. A new module
#: that takes more than a second and a half goes in here.
FIRST = (
    "test_containers.py",
    "test_info.py",
    "test_robot_bags.py",
    "test_scale.py",
    "test_html_report.py",
    "test_readme.py",
    "test_reports.py",
    "test_outcomes.py",
    "test_mcap_reading.py",
    "test_fuzz.py",
    "test_subprocess.py",
    "test_killed_writes.py",
    "test_bad_input_corpus.py",
    "test_figures.py",
    "test_verify_command.py",
    "test_success_model_scale.py",
    "test_simulation.py",
    "test_success_model.py",
    "test_tf_rules.py",
    "test_cli.py",
    "test_experiments.py",
    "test_run_actions.py",
    "test_sample_actions.py",
    "test_transforms.py",
    ORACLE_MODULE,
)

#: The shared folder's name inside the controller's basetemp, when running under xdist.
SHARED_NAME = "execmodel-background"
#: Seconds a worker waits for background work another worker owns before it gives up (the
#: slowest, the fixture writers, take seconds; this only keeps a broken run from hanging).
WAIT_SECONDS = 900.0

#: The folder for this run's background work, and whether this process removes it at the end.
_SHARED: list[tuple[Path, bool]] = []
#: Background work this process started: its process, and the thread that writes its
#: ``returncode`` file when it ends.
_OWNED: dict[str, tuple[subprocess.Popen[bytes], threading.Thread]] = {}


def pytest_xdist_auto_num_workers(config: pytest.Config) -> int | None:
    """``-n auto`` (in addopts) on one named module: no workers. Starting them and collecting
    in each costs more than a module gains from them; the whole suite gets one per core."""
    modules = {arg.split("::")[0] for arg in config.args}
    if len(modules) == 1 and next(iter(modules)).endswith(".py"):
        return 0
    return None  # xdist's own count: one worker per core


def _is_xdist_worker(config: pytest.Config) -> bool:
    return hasattr(config, "workerinput")


def _shared_folder(config: pytest.Config) -> Path:
    """Where this run's background work lives: shared by all xdist workers, or a temporary
    folder of this process's own."""
    if not _SHARED:
        if _is_xdist_worker(config) and config.option.basetemp:
            folder = Path(config.option.basetemp).parent / SHARED_NAME
            folder.mkdir(parents=True, exist_ok=True)
            _SHARED.append((folder, False))  # the controller removes it
        else:
            _SHARED.append((Path(tempfile.mkdtemp(prefix="execmodel-background-")), True))
    return _SHARED[0][0]


def pytest_collection_modifyitems(session: pytest.Session, config, items: list) -> None:
    """The modules of :data:`FIRST` first, in its order; the others after them, as collected
    (xdist hands the modules out in this order: ``--no-loadscope-reorder``)."""
    rank = {name: k for k, name in enumerate(FIRST)}
    items.sort(key=lambda item: rank.get(Path(str(item.fspath)).name, len(FIRST)))


def pytest_collection_finish(session: pytest.Session) -> None:
    collected = {Path(str(item.fspath)).name for item in session.items}
    if not collected:
        return  # the xdist controller, which collects nothing itself
    _fewer_collections()
    shared = _shared_folder(session.config)
    if ORACLE_MODULE in collected and _oracle_module().committed_samples() is None:
        _start(shared, "oracle", ORACLE_MODULE, lambda folder: folder / "samples.npz")
    writers = [
        writer
        for writer, modules in WRITERS.items()
        if collected.intersection(modules) and _claim(shared / writer)
    ]
    if writers:  # one process for them all (see fixtures/background.py)
        command = [sys.executable, str(HERE / "fixtures" / "background.py"), str(shared)]
        folders = [shared / w for w in writers]
        logs = (shared / "writers.stdout", shared / "writers.stderr")
        _launch("writers", [*command, *writers], folders, *logs)


def _fewer_collections() -> None:
    """Fewer cyclic garbage collections in this process from here on: the modules collected
    so far are frozen out of them, and the youngest generation is collected every 50,000
    allocations instead of 700. A worker holds some 300,000 objects (numpy, scikit-learn,
    matplotlib, the test modules) that every full collection walked; collections took 6 of
    the suite's 130 CPU seconds, 3 with this. Memory is no concern at this scale; the
    commands the tests run as processes keep Python's defaults."""
    gc.collect()
    gc.freeze()
    gc.set_threshold(50_000, 20, 100)


def _oracle_module():
    """The collected oracle module (it says whether its committed samples are current)."""
    return next(
        m
        for m in list(sys.modules.values())
        if Path(getattr(m, "__file__", None) or "").name == ORACLE_MODULE
    )


def _claim(folder: Path) -> bool:
    """Whether this process takes the background work of ``folder`` (it made the folder;
    another worker that made it first does the work)."""
    try:
        folder.mkdir()
    except FileExistsError:
        return False
    return True


def _start(shared: Path, name: str, script: str, output: Callable[[Path], Path]) -> None:
    """``python tests/SCRIPT OUTPUT`` in the background, OUTPUT inside ``shared/name``, unless
    another worker has already claimed ``name``."""
    folder = shared / name
    if _claim(folder):
        command = [sys.executable, str(HERE / script), str(output(folder))]
        _launch(name, command, [folder], folder / "stdout", folder / "stderr")


def _launch(name: str, command: list[str], folders: list[Path], out: Path, err: Path) -> None:
    """Start ``command``, its output in the files ``out`` and ``err``; when it ends, each of
    ``folders`` that has no ``returncode`` file yet gets one with its exit code
    (``fixtures.background.write_returncode``), and a copy of ``err`` if it has no ``stderr``
    of its own."""
    with open(out, "wb") as stdout, open(err, "wb") as stderr:
        process = subprocess.Popen(
            command, cwd=HERE, stdout=stdout, stderr=stderr, start_new_session=True
        )

    def announce() -> None:
        code = process.wait()
        for folder in folders:
            if (folder / "returncode").exists():
                continue
            if not (folder / "stderr").exists():
                shutil.copyfile(err, folder / "stderr")
            write_returncode(folder, code)

    thread = threading.Thread(target=announce, daemon=True)
    thread.start()
    _OWNED[name] = (process, thread)


def _finished(name: str) -> tuple[str, Path] | None:
    """Background work ``name`` once done (by whichever process owns it): its standard output
    and its folder; None when no process started it."""
    if not _SHARED:
        return None
    folder = _SHARED[0][0] / name
    if not folder.is_dir():
        return None
    deadline = time.monotonic() + WAIT_SECONDS
    while not (folder / "returncode").exists():
        assert time.monotonic() < deadline, f"background {name} not done in {WAIT_SECONDS} s"
        time.sleep(0.05)
    code = int((folder / "returncode").read_text())
    assert code == 0, (folder / "stderr").read_text()
    return (folder / "stdout").read_text(), folder


def pytest_sessionfinish(session: pytest.Session) -> None:
    config = session.config
    for process, announce in _OWNED.values():
        # A worker waits for the work it started: another worker may still need it. A run of
        # its own stops work nobody took (a -x failure, or a module not run after all).
        if not _is_xdist_worker(config) and process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)  # with the writers it forked
        announce.join(WAIT_SECONDS)
    _OWNED.clear()
    for folder, own in _SHARED:
        if own:
            shutil.rmtree(folder, ignore_errors=True)
    _SHARED.clear()
    if not _is_xdist_worker(config):
        # Under xdist this is the controller, and its basetemp holds the folder its workers
        # shared (pytest keeps the last few basetemps; the recordings need not stay in them).
        factory = getattr(config, "_tmp_path_factory", None)
        basetemp = getattr(factory, "_basetemp", None)
        if basetemp is not None:
            shutil.rmtree(Path(basetemp) / SHARED_NAME, ignore_errors=True)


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
    """``writer.write_all(root).paths``: the folder the background process wrote, copied into
    ``root`` (empty; the tests may change their copy), or, without one, written here and now."""
    name = writer.__name__.rpartition(".")[2]  # fixtures.hsr_fixtures: hsr_fixtures
    done = _finished(name)
    if done is None:
        return dict(writer.write_all(root).paths)
    out, folder = done
    files = folder / "files"
    for entry in files.iterdir():
        if entry.is_dir():
            shutil.copytree(entry, root / entry.name, symlinks=True)
        else:
            shutil.copy2(entry, root / entry.name, follow_symlinks=False)
    paths = {}
    for line in out.splitlines():
        key, path = line.split(None, 1)
        paths[key] = root / Path(path).relative_to(files)
    return paths
