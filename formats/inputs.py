"""Finding and sniffing input files: LOG... may name files or folders, in any mix."""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from pathlib import Path

from .errors import InputError

#: Leading bytes of each format we read.
MAGIC = {
    "parquet": b"PAR1",
    "mcap": b"\x89MCAP0\r\n",
    "rosbag1": b"#ROSBAG V2.0\n",
    "rosbag1-old": b"#ROSBAG V",  # v1.1 and v1.2, from before ROS C Turtle
    "sqlite3": b"SQLite format 3\x00",
    "zstd": b"\x28\xb5\x2f\xfd",  # a compressed storage file of a rosbag2 folder
}

#: File endings looked for inside folders; ``.zstd`` only inside rosbag2 folders.
LOG_SUFFIXES = (".parquet", ".mcap", ".bag", ".db3", ".zstd")


def is_bag_folder(folder: Path) -> bool:
    """A rosbag2 folder: its ``metadata.yaml`` lists the storage files beside it."""
    return (folder / "metadata.yaml").is_file()


def sniff_format(path: Path) -> str:
    """The format of a file from its first bytes (never from its name): one of ``MAGIC``'s
    keys. A ROS 1 bag older than v2.0 and a file that is not a log are InputError."""
    try:
        if not path.is_file():
            raise InputError(path, "not a regular file (a pipe, a device or a socket?)")
        with open(path, "rb") as stream:
            head = stream.read(16)
    except OSError as error:
        raise InputError(path, f"cannot read: {error.strerror}") from None
    for kind, magic in MAGIC.items():
        if head.startswith(magic):
            if kind == "rosbag1-old":
                version = head[len(magic) :].split(b"\n")[0].decode("ascii", "replace")
                raise InputError(
                    path,
                    f"ROS 1 bag v{version} is not supported, only v2.0: rewrite it with "
                    f"`rosbag filter {path} out.bag True`",
                )
            if kind == "zstd" and not is_bag_folder(path.parent):
                break
            return kind
    if not head:
        raise InputError(path, "the file is empty")
    raise InputError(path, "not a Parquet, MCAP, ROS 1 bag or rosbag2 file (unknown leading bytes)")


def expand_inputs(paths: Iterable[str | Path]) -> list[Path]:
    """Files named directly, plus the log files found (recursively, sorted) in named folders.

    A rosbag2 folder contributes its storage files (``.db3``, ``.mcap``, or ``.zstd`` when
    compressed per file); they are read together as one recording.

    A file reached twice (named twice, or also inside a named folder) is read once. Inside
    folders, diagnoses tables that ``execmodel diagnose`` wrote there are passed over, so that a
    folder of daily logs can hold its own results.
    """
    found: list[Path] = []
    seen: set[Path] = set()

    def add(path: Path) -> None:
        key = path.resolve()
        if key not in seen:
            seen.add(key)
            found.append(path)

    for raw in paths:
        path = Path(raw)
        if path.is_dir():
            inside = sorted(
                p
                for p in path.rglob("*")
                if p.is_file()
                and p.suffix.lower() in LOG_SUFFIXES
                and (p.suffix.lower() != ".zstd" or is_bag_folder(p.parent))
            )
            logs = [p for p in inside if not _is_diagnoses_file(p)]
            if not logs:
                raise InputError(
                    path, "the folder holds no log (.parquet, .mcap, .bag or rosbag2 folder)"
                )
            for p in logs:
                add(p)
        elif path.exists():
            add(path)
        else:
            raise InputError(path, "no such file or folder")
    if not found:
        raise InputError(None, "no input logs given")
    return found


def _is_diagnoses_file(path: Path) -> bool:
    """A table or MCAP file of diagnoses (not experiences), recognised by its columns/topics."""
    try:
        kind = sniff_format(path)
    except InputError:
        return False
    if kind == "parquet":
        import pyarrow.parquet as pq

        try:
            names = set(pq.read_schema(path).names)
        except Exception:  # noqa: BLE001 - unreadable files are reported when read
            return False
        return {"relations", "support", "falsifying_x"} <= names and "gripper_x" not in names
    if kind != "mcap":
        return False
    from .mcap_reader import mcap_topics

    topics = mcap_topics(path) or set()
    return "/execmodel/diagnoses" in topics


def check_output(target: str | Path, inputs: Sequence[Path], suffixes: Sequence[str]) -> Path:
    """Validate an output path: a known ending, an existing folder, and never one of the inputs."""
    target = Path(target)
    if suffixes and target.suffix.lower() not in suffixes:
        raise InputError(target, f"output must end in {' or '.join(suffixes)}")
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(target, f"output folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InputError(target, f"output folder {folder} is not writable")
    if target.exists():
        for path in inputs:
            if path.exists() and target.samefile(path):
                raise InputError(target, "refusing to overwrite an input file")
    if target.is_dir():
        raise InputError(target, "output is a folder")
    return target
