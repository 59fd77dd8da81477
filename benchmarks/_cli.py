"""Running the execmodel command line from the benchmark scripts."""

from __future__ import annotations

import json
import subprocess
import sys

PAPER_PRECONDITIONS = (
    "in_front_of_x=1,far_in_front_of_x=0,behind_x=0,in_front_of_y=0,behind_y=0,"
    "above=0,below=0,centered_along_x=0,centered_along_z=1"
)


def execmodel(*args: str) -> dict:
    """Run ``execmodel ARGS --json`` and return its JSON summary."""
    out = subprocess.run(
        [sys.executable, "-m", "execmodel.cli.app", *args, "--json"],
        check=True, capture_output=True, text=True,
    )  # fmt: skip
    return json.loads(out.stdout)
