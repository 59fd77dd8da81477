"""The command line as a real process, forked from a server that has imported it already.

A case that may block (a pipe) or read a device needs a process of its own: one that can be
killed when it hangs, under a memory cap, with its own file descriptors and exit code; so does
a write that a test kills. Started with ``python -m execmodel.cli.app``, each such process
spends most of its time starting the interpreter and importing numpy, typer and the tool.
Here a multiprocessing ``forkserver`` imports the tool once; each command is a process forked
from it, which calls the console entry point (``execmodel.cli.app:main``) exactly as the
``execmodel`` script does, its stdout and stderr being files, its stdin ``/dev/null``.
"""

from __future__ import annotations

import contextlib
import importlib
import multiprocessing
import multiprocessing.forkserver
import os
import pkgutil
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

from cli_runner import PROCESS_STATE, exit_code

_CONTEXT = multiprocessing.get_context("forkserver")
# The server imports this module, where the child's target lives (and so what it imports).
_CONTEXT.set_forkserver_preload([__name__])
_started = False
#: Set in the environment the server starts with: only there does importing this module
#: import the whole tool (a test process imports what its tests use, when they use it).
_IN_SERVER = "EXECMODEL_TESTS_FORK_SERVER"


def _import_the_tool() -> None:
    """Every module of the tool (the command line imports most of them lazily) and what
    building its command line imports; not the libraries a command imports to compute."""
    import typer.main
    from execmodel import cli, core, formats

    for package in (cli, core, formats):
        for module in pkgutil.iter_modules(package.__path__, f"{package.__name__}."):
            importlib.import_module(module.name)
    from execmodel.cli.app import app

    typer.main.get_command(app)
    for name in ("pydantic", "typer._adapters", "zoneinfo"):  # what typer imports to run one
        with contextlib.suppress(ImportError):
            importlib.import_module(name)


if os.environ.get(_IN_SERVER):
    _import_the_tool()


def _start_server() -> None:
    """Start the fork server, once, with this folder on its path (it is started with the test
    process's environment, and does not take its ``sys.path``)."""
    global _started
    if _started:
        return
    with PROCESS_STATE:  # os.environ is the in-process commands' too
        saved = os.environ.get("PYTHONPATH")
        here = str(Path(__file__).parent)
        os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (here, saved) if p)
        os.environ[_IN_SERVER] = "1"
        try:
            multiprocessing.forkserver.ensure_running()
            _started = True
        finally:
            del os.environ[_IN_SERVER]
            if saved is None:
                del os.environ["PYTHONPATH"]
            else:
                os.environ["PYTHONPATH"] = saved


def _child(cwd: str, args: list[str], env: dict[str, str], memory: int, out: str, err: str):
    resource.setrlimit(resource.RLIMIT_AS, (memory, memory))
    streams = ((0, os.devnull, os.O_RDONLY), (1, out, os.O_WRONLY), (2, err, os.O_WRONLY))
    for fd, path, flags in streams:
        opened = os.open(path, flags)
        os.dup2(opened, fd)
        os.close(opened)
    os.chdir(cwd)
    os.environ.clear()
    os.environ.update(env)
    sys.argv = ["execmodel", *args]
    from execmodel.cli.app import main

    code = 0
    try:
        main()
    except SystemExit as stop:
        code = exit_code(stop)
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
    os._exit(code)  # as the interpreter's exit would, without the server's exit handlers


class ForkedProcess:
    """``execmodel ARGS`` in ``cwd``, forked from the server and left running, under an
    address-space limit of ``memory`` bytes (none by default), its stdout and stderr into the
    files ``out`` and ``err`` (discarded by default): what the tests use of
    ``subprocess.Popen`` (``poll``, ``send_signal``, ``wait``, ``kill``)."""

    def __init__(
        self,
        cwd: Path,
        args: list[str],
        env: dict[str, str],
        memory: int = resource.RLIM_INFINITY,
        out: str = os.devnull,
        err: str = os.devnull,
    ) -> None:
        _start_server()
        self._process = _CONTEXT.Process(
            target=_child, args=(str(cwd), list(args), env, memory, out, err)
        )
        self._process.start()

    def poll(self) -> int | None:
        return self._process.exitcode

    def send_signal(self, signal: int) -> None:
        os.kill(self._process.pid, signal)

    def kill(self) -> None:
        self._process.kill()

    def wait(self, timeout: float | None = None) -> int:
        self._process.join(timeout)
        if self._process.exitcode is None:
            raise subprocess.TimeoutExpired(str(self._process.pid), timeout or 0.0)
        return self._process.exitcode


def run_forked(
    cwd: Path, args: list[str], env: dict[str, str], memory: int, timeout: float
) -> subprocess.CompletedProcess[str]:
    """``execmodel ARGS`` in ``cwd`` as a forked process under an address-space limit of
    ``memory`` bytes; one that outlives ``timeout`` seconds is killed and reported with
    returncode None."""
    with tempfile.TemporaryDirectory(prefix="forked-cli-") as folder:
        out, err = Path(folder, "stdout"), Path(folder, "stderr")
        out.touch()
        err.touch()
        process = ForkedProcess(cwd, args, env, memory, str(out), str(err))
        try:
            code = process.wait(timeout)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
            return subprocess.CompletedProcess(args, None, "", f"(timed out after {timeout} s)")  # type: ignore[arg-type]
        return subprocess.CompletedProcess(args, code, out.read_text(), err.read_text())
