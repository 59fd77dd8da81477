"""Reading experiences from any mix of logs: Parquet tables (and, later, MCAP recordings)."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from .errors import InputError
from .experiences import Experiences, concatenate, read_parquet_experiences
from .inputs import expand_inputs, sniff_format


def read_logs(paths: Iterable[str | Path]) -> tuple[Experiences, list[Path]]:
    """All experiences in the given files and folders, and the files they came from."""
    files = expand_inputs(paths)
    parts = []
    for path in files:
        kind = sniff_format(path)
        if kind == "parquet":
            parts.append(read_parquet_experiences(path))
        else:
            raise InputError(path, "MCAP recordings are not supported by this version yet")
    return concatenate(parts), files
