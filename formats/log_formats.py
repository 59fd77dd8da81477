"""The log formats read, in one table (:data:`LOG_FORMATS`), and telling a file's format from its
leading bytes (:func:`log_format`), never from its name.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .errors import InputError
from .files import open_regular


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
        What a file of it is, as ``info`` describes a recording.
    name : str
        The format's name in messages that list what is read ("not a Parquet, MCAP, ROS 1 bag
        or rosbag2 file"); the storage formats of rosbag2 folders share :data:`ROSBAG2`.
    bag_folder_only : bool
        A log only as a storage file of a rosbag2 folder (beside ``metadata.yaml``).
    """

    kind: str
    magic: bytes
    endings: tuple[str, ...]
    reader: str
    words: str
    name: str
    bag_folder_only: bool = False


#: The name shared by the storage formats of rosbag2 folders (:attr:`LogFormat.name`).
ROSBAG2 = "rosbag2"

#: The log formats read, by their leading bytes: the one table that sniffing, folder scans, the
#: grouping of files into recordings and ``info`` go by.
LOG_FORMATS: tuple[LogFormat, ...] = (
    LogFormat("parquet", b"PAR1", (".parquet",), "experiences", "Parquet table", "Parquet"),
    LogFormat("mcap", b"\x89MCAP0\r\n", (".mcap",), "mcap_reader", "MCAP", "MCAP"),
    LogFormat("rosbag1", b"#ROSBAG V2.0\n", (".bag",), "rosbag_reader", "ROS 1 bag", "ROS 1 bag"),
    LogFormat(
        "sqlite3",
        b"SQLite format 3\x00",
        (".db3",),
        "rosbag_reader",
        "rosbag2 sqlite3 file",
        ROSBAG2,
    ),
    LogFormat(
        "zstd",
        b"\x28\xb5\x2f\xfd",
        (".zstd",),
        "rosbag_reader",
        "zstd-compressed rosbag2 storage file",
        ROSBAG2,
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


def named_as_log(path: Path) -> bool:
    """The file's name ends as a log's of a format it may be where it is: a storage file of a
    rosbag2 folder only beside ``metadata.yaml`` (``bag_folder_only``)."""
    ending = path.suffix.lower()
    return any(
        ending in log.endings and (not log.bag_folder_only or is_bag_folder(path.parent))
        for log in LOG_FORMATS
    )


def _or_list(words: list[str]) -> str:
    return ", ".join(words[:-1]) + " or " + words[-1]


#: What LOG... may hold, for the message about a folder without a log: the endings of the files
#: read alone, or a rosbag2 folder ("``.parquet, .mcap, .bag or rosbag2 folder``").
LOG_KINDS_IN_WORDS = _or_list(
    [log.endings[0] for log in LOG_FORMATS if log.name != ROSBAG2] + [f"{ROSBAG2} folder"]
)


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
    names = list(dict.fromkeys(log.name for log in LOG_FORMATS))
    raise InputError(path, f"not a {_or_list(names)} file (unknown leading bytes)")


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
