"""Finding and sniffing input files: LOG... may name files or folders, in any mix.

Every reader refuses what is not a regular file before reading a byte of it (a named pipe
would block the reader forever, a device such as ``/dev/zero`` never ends): it opens the file
with :func:`open_regular` (or :func:`read_regular_bytes`), or, where a library opens the path
itself (pyarrow, rosbags), checks it first with :func:`check_regular_file`. Files read whole
into memory (TOML profiles and preconditions, JSON) are refused beyond :data:`READ_WHOLE_LIMIT`
(64 MiB) before they are read; logs are streamed or read by column and have no size limit.

Our own outputs say what they are in their metadata (:func:`output_kind`): Parquet key-value
metadata ``execmodel.kind``, and in MCAP a metadata record ``execmodel`` with a ``kind`` key.
"""

from __future__ import annotations

import os
import stat
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from .atomic import check_replaceable
from .errors import InputError

#: The largest file read whole into memory (TOML profiles and preconditions, JSON model files).
READ_WHOLE_LIMIT = 64 * 2**20

#: Parquet key-value metadata key, and MCAP metadata record name, of our own outputs' marker.
KIND_KEY = "execmodel.kind"
MCAP_METADATA_NAME = "execmodel"

#: What an output of ours can be (the value of its marker).
OUTPUT_KINDS = (
    "experiences",
    "simulated",
    "proposals",
    "synthetic",
    "diagnoses",
    "sweep",
    "predictions",
)


@dataclass(frozen=True)
class LogFormat:
    """One format of log file, as :data:`LOG_FORMATS` lists them.

    Attributes
    ----------
    kind : str
        What :func:`sniff_format` returns for it.
    magic : bytes
        Its leading bytes: the only thing a file is recognised by.
    endings : tuple of str
        The endings it is usually given (lower case). A file with one of them found in a folder
        is taken as a log whatever its bytes (so that a damaged log is reported, not passed
        over); a file without one is taken when its bytes are a log's.
    reader : str
        The module that reads it: ``experiences`` (Parquet tables), ``mcap_reader`` (MCAP files,
        and rosbag2 folders whose storage files are all MCAP), ``rosbag_reader`` (rosbags).
    words : str
        What it is, for messages and ``info``.
    bag_folder_only : bool
        A log only as a storage file of a rosbag2 folder (beside ``metadata.yaml``).
    """

    kind: str
    magic: bytes
    endings: tuple[str, ...]
    reader: str
    words: str
    bag_folder_only: bool = False


#: The log formats read, by their leading bytes: the one table that sniffing, folder scans, the
#: grouping of files into recordings and ``info`` go by.
LOG_FORMATS: tuple[LogFormat, ...] = (
    LogFormat("parquet", b"PAR1", (".parquet",), "experiences", "Parquet table"),
    LogFormat("mcap", b"\x89MCAP0\r\n", (".mcap",), "mcap_reader", "MCAP file"),
    LogFormat("rosbag1", b"#ROSBAG V2.0\n", (".bag",), "rosbag_reader", "ROS 1 bag"),
    LogFormat(
        "sqlite3", b"SQLite format 3\x00", (".db3",), "rosbag_reader", "rosbag2 sqlite3 file"
    ),
    LogFormat(
        "zstd",
        b"\x28\xb5\x2f\xfd",
        (".zstd",),
        "rosbag_reader",
        "zstd-compressed rosbag2 storage file",
        bag_folder_only=True,
    ),
)
#: ``kind`` -> its :class:`LogFormat`.
LOG_FORMAT = {log.kind: log for log in LOG_FORMATS}

#: ROS 1 bags older than v2.0 (v1.1 and v1.2, from before ROS C Turtle): recognised, refused.
OLD_ROSBAG_MAGIC = b"#ROSBAG V"

#: Leading bytes of each format we read (and of the old ROS 1 bags we refuse).
MAGIC = {log.kind: log.magic for log in LOG_FORMATS} | {"rosbag1-old": OLD_ROSBAG_MAGIC}

#: File endings of logs (``.zstd`` only inside rosbag2 folders).
LOG_SUFFIXES = tuple(ending for log in LOG_FORMATS for ending in log.endings)

#: Files that sit beside a log and are never one: a rosbag2 folder's ``metadata.yaml``, and
#: SQLite's write-ahead log, its index and its rollback journal beside a ``.db3``.
SIDECAR_NAMES = ("metadata.yaml",)
SIDECAR_ENDINGS = ("-wal", "-shm", "-journal")


def is_sidecar(path: Path) -> bool:
    """A file that belongs to a log but is none (:data:`SIDECAR_NAMES`, :data:`SIDECAR_ENDINGS`)."""
    name = path.name.lower()
    return name in SIDECAR_NAMES or name.endswith(SIDECAR_ENDINGS)


def has_log_ending(path: Path) -> bool:
    """The file's name ends as a log's usually does (:data:`LOG_SUFFIXES`)."""
    return path.suffix.lower() in LOG_SUFFIXES


NOT_REGULAR = "not a regular file (a pipe, a device or a socket?)"


def _size(count: int) -> str:
    if count >= 2**20:
        return f"{count / 2**20:.0f} MiB"
    return f"{count} bytes"


def check_regular_file(path: str | Path) -> os.stat_result:
    """The file's status, if it is a regular file (following links); InputError otherwise:
    missing, a folder, a pipe, a device, a socket, or not accessible."""
    path = Path(path)
    try:
        found = os.stat(path)
    except OSError as error:
        raise InputError(path, f"cannot read: {error.strerror or error}") from None
    if stat.S_ISDIR(found.st_mode):
        raise InputError(path, "is a folder, not a file")
    if not stat.S_ISREG(found.st_mode):
        raise InputError(path, NOT_REGULAR)
    return found


def open_regular(path: str | Path, limit: int | None = None) -> BinaryIO:
    """Open a regular file for reading (binary); InputError for anything else.

    The path is checked before it is opened (so a device is never opened), opened without
    blocking (so a pipe put there in between cannot hang the open) and checked again through the
    open descriptor. With ``limit``, a file larger than ``limit`` bytes is InputError too.
    """
    path = Path(path)
    check_regular_file(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as error:
        raise InputError(path, f"cannot read: {error.strerror or error}") from None
    try:
        found = os.fstat(fd)
        if not stat.S_ISREG(found.st_mode):
            raise InputError(path, NOT_REGULAR)
        if limit is not None and found.st_size > limit:
            raise InputError(
                path, f"too large ({_size(found.st_size)}; at most {_size(limit)} is read)"
            )
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_regular_bytes(path: str | Path, limit: int = READ_WHOLE_LIMIT) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes (see :func:`open_regular`)."""
    path = Path(path)
    with open_regular(path, limit) as stream:
        try:
            data = stream.read(limit + 1)
        except OSError as error:
            raise InputError(path, f"cannot read: {error.strerror or error}") from None
    if len(data) > limit:  # it grew since it was checked
        raise InputError(path, f"too large (more than {_size(limit)})")
    return data


def read_regular_text(path: str | Path, limit: int = READ_WHOLE_LIMIT) -> str:
    """A regular file's UTF-8 text, of at most ``limit`` bytes."""
    data = read_regular_bytes(path, limit)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise InputError(path, f"not UTF-8 text (byte {error.start})") from None


def read_toml(path: str | Path, what: str) -> dict:
    """A TOML document from a regular UTF-8 file of at most 64 MiB; ``what`` names it in the
    error ("cannot read the profile: ...")."""
    import tomllib

    from .errors import one_line

    text = read_regular_text(path)
    try:
        return tomllib.loads(text)
    except (tomllib.TOMLDecodeError, RecursionError) as error:
        raise InputError(path, f"cannot read {what}: {one_line(error, 200)}") from None


def is_bag_folder(folder: Path) -> bool:
    """A rosbag2 folder: its ``metadata.yaml`` lists the storage files beside it."""
    return (folder / "metadata.yaml").is_file()


def _leading_bytes(path: Path) -> bytes:
    with open_regular(path) as stream:
        try:
            return stream.read(16)
        except OSError as error:
            raise InputError(path, f"cannot read: {error.strerror or error}") from None


def _format_of(path: Path, head: bytes) -> LogFormat | None:
    """The format whose magic ``head`` starts with (None: no log's, or an old ROS 1 bag's)."""
    for log in LOG_FORMATS:
        if head.startswith(log.magic):
            if log.bag_folder_only and not is_bag_folder(path.parent):
                return None
            return log
    return None


def log_format(path: Path) -> LogFormat:
    """The format of a file from its first bytes (never from its name), from
    :data:`LOG_FORMATS`. A ROS 1 bag older than v2.0 and a file that is not a log are
    InputError."""
    head = _leading_bytes(path)
    found = _format_of(path, head)
    if found is not None:
        return found
    if head.startswith(OLD_ROSBAG_MAGIC):
        version = head[len(OLD_ROSBAG_MAGIC) :].split(b"\n")[0].decode("ascii", "replace")
        raise InputError(
            path,
            f"ROS 1 bag v{version} is not supported, only v2.0: rewrite it with "
            f"`rosbag filter {path} out.bag True`",
        )
    if not head:
        raise InputError(path, "the file is empty")
    raise InputError(path, "not a Parquet, MCAP, ROS 1 bag or rosbag2 file (unknown leading bytes)")


def sniff_format(path: Path) -> str:
    """The ``kind`` of :func:`log_format`: ``parquet``, ``mcap``, ``rosbag1``, ``sqlite3`` or
    ``zstd``."""
    return log_format(path).kind


def looks_like_log(path: Path) -> bool:
    """Whether a file's leading bytes are a log's (an old ROS 1 bag's too, so that it is reported
    when read); False for a file that cannot be read. Never raises."""
    try:
        head = _leading_bytes(path)
    except InputError:
        return False
    return _format_of(path, head) is not None or head.startswith(OLD_ROSBAG_MAGIC)


#: Our outputs that are not experience logs: passed over in folders, refused when named.
NOT_LOGS = {
    "diagnoses": "diagnoses written by execmodel diagnose",
    "sweep": "a sweep table written by execmodel sweep",
    "predictions": "predictions written by execmodel predict",
}
#: Our outputs that are experiences but not recordings of the robot: passed over in folders
#: (name them to use them, as retrain does with corrections).
NOT_RECORDED = {
    "synthetic": "synthetic experiences written by execmodel correct",
    "proposals": "proposed grasps written by execmodel sample",
}


def expand_inputs(
    paths: Iterable[str | Path], passed_over: list[tuple[Path, str]] | None = None
) -> list[Path]:
    """Files named directly, plus the log files found (recursively, sorted) in named folders.

    A rosbag2 folder contributes its storage files (``.db3``, ``.mcap``, or ``.zstd`` when
    compressed per file); they are read together as one recording.

    A file reached twice (named twice, or also inside a named folder) is read once. Inside
    folders, our own results (diagnoses, sweep tables, synthetic experiences, proposals) are
    passed over, so that a folder of daily logs can hold its own results; each is appended to
    ``passed_over`` with what it is. A diagnoses file or sweep table named directly is bad
    input saying what it is.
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
            logs = _logs_in_folder(path, passed_over)
            for p in logs:
                add(p)
        elif path.exists():
            what = NOT_LOGS.get(output_kind(path))
            if what is not None:
                raise InputError(path, f"{what}, not experiences: not a log")
            add(path)
        else:
            raise InputError(path, "no such file or folder")
    if not found:
        raise InputError(None, "no input logs given")
    return found


def _logs_in_folder(folder: Path, passed_over: list[tuple[Path, str]] | None) -> list[Path]:
    """The log files in a folder, recursively and sorted, less our own results.

    A file is a log by its bytes (:func:`looks_like_log`); a file with a log's ending
    (:data:`LOG_SUFFIXES`) is taken whatever its bytes, so that a damaged log is an error rather
    than passed over, except a ``.zstd`` outside a rosbag2 folder. Sidecar files
    (:func:`is_sidecar`: ``metadata.yaml``, SQLite's ``-wal``, ``-shm``, ``-journal``) are never
    logs; any other file is passed over silently.
    """
    inside = sorted(
        p
        for p in folder.rglob("*")
        if p.is_file()
        and not is_sidecar(p)
        and (
            (has_log_ending(p) and (p.suffix.lower() != ".zstd" or is_bag_folder(p.parent)))
            or looks_like_log(p)
        )
    )
    logs = []
    for p in inside:
        ours = output_kind(p) or ("diagnoses" if _is_diagnoses_file(p) else None)
        what = NOT_LOGS.get(ours) or NOT_RECORDED.get(ours)
        if what is None:
            logs.append(p)
        elif passed_over is not None:
            passed_over.append((p, what))
    if not logs:
        raise InputError(
            folder, "the folder holds no log (.parquet, .mcap, .bag or rosbag2 folder)"
        )
    return logs


def _is_diagnoses_file(path: Path) -> bool:
    """A table or MCAP file of diagnoses (not experiences): by its marker (:func:`output_kind`),
    or, for files written before there was one, by its columns or topics."""
    try:
        kind = sniff_format(path)
    except InputError:
        return False
    marked = output_kind(path)
    if marked is not None:
        return marked == "diagnoses"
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


def output_kind(path: str | Path) -> str | None:
    """What an output of ours is (one of :data:`OUTPUT_KINDS`, or another value a newer version
    wrote), from its marker; None for any file without one (a robot's log, a table someone else
    made, a file that cannot be read: its reader reports why).

    Cheap: a Parquet file's footer only, an MCAP file's summary and its one metadata record.
    Never raises for what the file holds, never blocks on a pipe.
    """
    path = Path(path)
    try:
        kind = sniff_format(path)
    except InputError:
        return None
    try:
        if kind == "parquet":
            import pyarrow.parquet as pq

            value = (pq.read_metadata(path).metadata or {}).get(KIND_KEY.encode())
            return None if value is None else value.decode("utf-8", "replace")
        if kind == "mcap":
            with open_regular(path) as stream:
                return _mcap_kind(stream)
    except Exception:  # noqa: BLE001 - a damaged footer or summary: no marker can be read
        return None
    return None


def _mcap_kind(stream: BinaryIO) -> str | None:
    from mcap.reader import make_reader
    from mcap.records import Metadata
    from mcap.stream_reader import StreamReader

    size = os.fstat(stream.fileno()).st_size
    summary = make_reader(stream).get_summary()
    if summary is None:
        return None  # streamed without a summary: not written by us
    for index in summary.metadata_indexes:
        if index.name != MCAP_METADATA_NAME:
            continue
        stream.seek(index.offset)
        record = next(StreamReader(stream, skip_magic=True, record_size_limit=size).records)
        if isinstance(record, Metadata):
            return record.metadata.get("kind")
    return None


def check_output(
    target: str | Path, inputs: Sequence[Path], suffixes: Sequence[str], force: bool = True
) -> Path:
    """Validate an output path: a known ending, an existing folder, never one of the inputs, and
    (``force`` False) not an existing file (:func:`~.atomic.check_replaceable`)."""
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
    check_replaceable(target, force)
    return target
