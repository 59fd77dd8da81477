"""Running the execmodel command line from the benchmark scripts."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

PAPER_PRECONDITIONS = (
    "in_front_of_x=1,far_in_front_of_x=0,behind_x=0,in_front_of_y=0,behind_y=0,"
    "above=0,below=0,centered_along_x=0,centered_along_z=1"
)

#: The options of `learn` in the reproductions of the paper's experiments: its kernel (constant
#: × isotropic RBF, no noise term), so that F, and the corrections and proposals it ranks, are
#: the published ones. benchmarks/success_model.py measures the default kernel against it.
KERNEL = ("--kernel", "paper")

#: Commands that write nothing, so take no --force.
READ_ONLY = ("evaluate", "info")


def execmodel(*args: str) -> dict:
    """Run ``execmodel ARGS --json`` and return its JSON summary.

    Benchmarks write into their own scratch folders (and docs/), where replacing an output of
    an earlier step or run is intended: writing commands get ``--force``.
    """
    force = () if args[0] in READ_ONLY else ("--force",)
    out = subprocess.run(
        [sys.executable, "-m", "execmodel.cli.app", *args, *force, "--json"],
        check=True,
        capture_output=True,
        text=True,
    )
    return json.loads(out.stdout)


def measured(*args: str, stdout=None, stderr=None) -> tuple[int, float, float]:
    """Run ``execmodel ARGS`` as a process of its own: ``(exit code, wall s, peak RSS MB)``,
    the peak from that process's own rusage (``os.wait4``; ``ru_maxrss`` is KiB on Linux)."""
    started = time.perf_counter()
    process = subprocess.Popen(
        [sys.executable, "-m", "execmodel.cli.app", *args], stdout=stdout, stderr=stderr
    )
    _, status, usage = os.wait4(process.pid, 0)
    process.returncode = os.waitstatus_to_exitcode(status)  # reaped here, not by Popen
    return process.returncode, time.perf_counter() - started, usage.ru_maxrss / 1024
