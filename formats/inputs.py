"""Finding and sniffing input files: LOG... may name files or folders, in any mix."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

from .errors import InputError

PARQUET_MAGIC = b"PAR1"
MCAP_MAGIC = b"\x89MCAP0\r\n"

#: File endings looked for inside folders.
LOG_SUFFIXES = (".parquet", ".mcap")


def sniff_format(path: Path) -> str:
    """``"parquet"`` or ``"mcap"``, from the file's first bytes (never from its name)."""
    try:
        with open(path, "rb") as stream:
            head = stream.read(8)
    except OSError as error:
        raise InputError(path, f"cannot read: {error.strerror}") from None
    if head.startswith(PARQUET_MAGIC):
        return "parquet"
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    if not head:
        raise InputError(path, "the file is empty")
    raise InputError(path, "not a Parquet or MCAP file (unknown leading bytes)")


def expand_inputs(paths: Iterable[str | Path]) -> list[Path]:
    """Files named directly, plus the log files found (recursively, sorted) in named folders."""
    found: list[Path] = []
    for raw in paths:
        path = Path(raw)
        if path.is_dir():
            inside = sorted(
                p for p in path.rglob("*") if p.is_file() and p.suffix.lower() in LOG_SUFFIXES
            )
            if not inside:
                raise InputError(path, "the folder holds no .parquet or .mcap log")
            found.extend(inside)
        elif path.exists():
            found.append(path)
        else:
            raise InputError(path, "no such file or folder")
    if not found:
        raise InputError(None, "no input logs given")
    return found


def check_output(target: str | Path, inputs: Sequence[Path], suffixes: Sequence[str]) -> Path:
    """Validate an output path: a known ending, an existing folder, and never one of the inputs."""
    target = Path(target)
    if suffixes and target.suffix.lower() not in suffixes:
        raise InputError(target, f"output must end in {' or '.join(suffixes)}")
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(target, f"output folder {folder} does not exist")
    if target.exists():
        for path in inputs:
            if path.exists() and target.samefile(path):
                raise InputError(target, "refusing to overwrite an input file")
    if target.is_dir():
        raise InputError(target, "output is a folder")
    return target
