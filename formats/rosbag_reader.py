"""ROS 1 ``.bag`` files and rosbag2 folders (sqlite3 or compressed storage), through rosbags.

rosbags is a pure-Python reader of both formats: ROS 1 bags v2.0 (chunks compressed with bz2 or
lz4), and rosbag2 folders (``metadata.yaml`` beside one or more ``.db3`` or ``.mcap`` files,
split or zstd-compressed per file or per message). Messages are decoded from the definitions the
recording stores (every ROS 1 bag; rosbag2 from Iron on); a rosbag2 recording without them (Humble
and older) is decoded with the standard definitions of its ROS distribution as rosbags ships
them, plus the ``vision_msgs`` detections of the handle-grasp profile. Only the connections of
the topics asked for are read, so camera images are never decoded.
"""

from __future__ import annotations

import contextlib
import functools
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .errors import InputError
from .files import check_regular_file, open_regular
from .log_formats import LOG_FORMAT, has_log_ending, is_sidecar, sniff_format
from .recording import Recording, Sink
from .ros2_messages import DETECTIONS_TYPE, ros2msg_schema
from .times import iso_time

#: The ending rosbags needs a sqlite3 storage file to have.
_SQLITE3_ENDING = LOG_FORMAT["sqlite3"].endings[0]

#: What rosbags says, and what to tell the user instead (matched on the start of the message).
_ADVICE = {
    "Bag is not indexed": (
        "ROS 1 bag without an index (a recording that was not closed cleanly): "
        "run `rosbag reindex {path}` and read the reindexed bag"
    ),
    "Bag index looks damaged": (
        "ROS 1 bag with a damaged index: run `rosbag reindex {path}` and read the reindexed bag"
    ),
    "Bag version": (
        "{detail}: this reads ROS 1 bags v2.0; rewrite it with `rosbag filter {path} out.bag True`"
    ),
    "Storage plugin": "{detail} (the readable storages are sqlite3 and mcap)",
}


def _advice(path: Path, error: BaseException) -> str:
    detail = str(error).strip().rstrip(".") or type(error).__name__
    for start, text in _ADVICE.items():
        if detail.startswith(start):
            if start == "Bag version":
                detail = detail.replace("Bag version", "ROS 1 bag version")
            return text.format(path=path, detail=detail)
    return detail


class RosbagsRecording(Recording):
    """A ROS 1 bag (one file, or the files of a split bag), a rosbag2 folder, or a bare sqlite3
    storage file, read with rosbags. Formats are told by their bytes, never by their names.

    Parameters
    ----------
    path : Path
        The ROS 1 bag (the first file of a split bag), the rosbag2 folder (holding
        ``metadata.yaml``) or the sqlite3 file.
    name : str
        The recording's name, the start of its episode ids.
    files : sequence of Path, optional
        A split ROS 1 bag's files, in reading order (``path`` first); they are read one after
        the other as one recording.
    """

    def __init__(self, path: Path, name: str, files: Sequence[Path] | None = None) -> None:
        self.source = path
        self.name = name
        self.files = list(files) if files else [path]
        self.ros1 = path.is_file() and sniff_format(path) == "rosbag1"
        self._origin: dict[str, Path] = {}
        self._starts: dict[Path, int | None] = {}
        self._staged: _Staged | None = None

    def __getstate__(self) -> dict:
        # A staged copy belongs to the process that made it; another stages its own.
        return {**self.__dict__, "_staged": None}

    def close(self) -> None:
        staged, self._staged = self._staged, None
        if staged is not None:
            staged.remove()

    def _check_files(self) -> None:
        """Every file rosbags or the staging may open is a regular file (a pipe would block
        it forever): the bag's files, a folder's ``metadata.yaml``, storage files and logs."""
        if not self.source.is_dir():
            for path in self.files:
                check_regular_file(path)
            return
        for entry in sorted(self.source.iterdir()):
            name = entry.name.lower()
            if name == "metadata.yaml" or name.endswith("-wal") or has_log_ending(entry):
                check_regular_file(entry)

    def _readable(self) -> Path:
        """What rosbags opens for a rosbag2 recording: the folder or file itself, or its staged
        copy (:class:`_Staged`) when sqlite3 storage holds messages in a write-ahead log, or a
        bare file's name does not end in ``.db3``."""
        if self._staged is not None:
            return self._staged.path
        wal = _with_wal(self.source)
        if not wal and (self.source.is_dir() or self.source.suffix.lower() == _SQLITE3_ENDING):
            return self.source
        self._staged = _Staged(self.source, wal)
        return self._staged.path

    def _reader(self, path: Path):
        from rosbags.rosbag1 import Reader as Ros1Reader
        from rosbags.rosbag2 import Reader as Ros2Reader

        try:
            return Ros1Reader(path) if self.ros1 else Ros2Reader(self._readable())
        except InputError:
            raise
        except Exception as error:  # noqa: BLE001 - rosbags raises several kinds here
            raise InputError(path, f"cannot read the bag: {_advice(path, error)}") from None

    @contextlib.contextmanager
    def _opened(self, path: Path):
        reader = self._reader(path)
        try:
            reader.open()
        except Exception as error:  # noqa: BLE001 - ReaderError, OSError, YAML, sqlite errors
            raise InputError(path, f"cannot read the bag: {_advice(path, error)}") from None
        try:
            self._starts.setdefault(path, _start_or_none(reader.start_time))
            yield reader
        finally:
            with contextlib.suppress(Exception):
                reader.close()

    def _units(self) -> list[Path]:
        """What is opened one after the other: each file of a ROS 1 bag, else the recording."""
        self._check_files()
        return self.files if self.ros1 else [self.source]

    def start_ns(self) -> int:
        """The bag's start as rosbags reads it: a ROS 1 bag's earliest chunk (a split bag's
        first file's), a rosbag2 folder's ``starting_time`` in ``metadata.yaml``, a bare
        sqlite3 file's earliest message (with its write-ahead log). 0: no message."""
        for path in self._units():
            if path not in self._starts:
                with self._opened(path):
                    pass
            if self._starts[path] is not None:
                return self._starts[path]  # type: ignore[return-value]
        return 0

    def file_of(self, topic: str) -> Path:
        return self._origin.get(topic, self.source)

    def topic_types(self) -> dict[str, str]:
        types: dict[str, str] = {}
        for path in self._units():
            with self._opened(path) as reader:
                types.update({c.topic: c.msgtype for c in reader.connections})
        return types

    def read(self, topics: Sequence[str], sink: Sink, salvage: bool) -> str:
        for path in self._units():
            self._read(path, topics, sink)
        return ""

    def _read(self, path: Path, topics: Sequence[str], sink: Sink) -> None:
        with self._opened(path) as reader:
            wanted = [c for c in reader.connections if c.topic in set(topics)]
            if not wanted:
                return
            decode = _decoders(path, wanted, self.ros1, getattr(reader, "ros_distro", None))
            messages = reader.messages(connections=wanted)
            while True:
                try:
                    connection, time, raw = next(messages)
                except StopIteration:
                    return
                except Exception as error:  # noqa: BLE001 - damaged chunk, sqlite, zstd errors
                    problem = f"truncated or corrupt bag ({_advice(path, error)})"
                    raise InputError(path, problem) from None
                try:
                    message = decode[connection.id](raw)
                except Exception as error:  # noqa: BLE001 - any serde failure is bad bytes
                    raise InputError(
                        path,
                        f"cannot decode {connection.topic} ({connection.msgtype}) at "
                        f"{iso_time(time)}: {type(error).__name__}: {error}",
                    ) from None
                self._origin.setdefault(connection.topic, path)
                sink(connection.topic, time, message)


def _start_or_none(start: int) -> int | None:
    """rosbags' start time, None for a bag without messages (it says 2**63 - 1)."""
    return None if start >= 2**63 - 1 else int(start)


def _wal_of(database: Path) -> Path | None:
    """The write-ahead log beside an sqlite3 file, if it holds anything."""
    wal = database.with_name(database.name + "-wal")
    try:
        return wal if wal.stat().st_size > 0 else None
    except OSError:
        return None


def _with_wal(source: Path) -> dict[Path, Path]:
    """sqlite3 storage file -> its non-empty write-ahead log, for a rosbag2 folder or a file."""
    if not source.is_dir():
        wal = _wal_of(source)
        return {source: wal} if wal is not None else {}
    found = {}
    for entry in sorted(source.iterdir()):
        if entry.is_file() and not is_sidecar(entry) and (wal := _wal_of(entry)) is not None:
            found[entry] = wal
    return found


class _Staged:
    """A copy of a rosbag2 recording, in a temporary folder, for rosbags to read.

    rosbags opens sqlite3 storage ``immutable``: SQLite then reads the database file alone and
    ignores its write-ahead log, where a recorder killed before a checkpoint (``ros2 bag record``
    with ``--storage-preset-profile resilient``, say) leaves its last messages. SQLite's own way
    to read a WAL database read-only (https://www.sqlite.org/wal.html, "Read-Only Databases")
    needs the ``-shm`` index beside it: present (opened with ``readonly_shm``), or created in the
    bag's folder, which would change the input; ``immutable`` is the third way, the one that
    ignores the log. So a database with a log is copied here with its log (never its ``-shm``)
    and the copy is checkpointed, by a connection of its own; the bag's files are only read,
    and no ``-shm`` is made beside them. This needs free space for the database and its log in
    the temporary folder (``TMPDIR``) while the recording is read; the copy is removed when the
    recording is closed. The other files (``metadata.yaml``, storage files without a log) are
    linked, not copied; a bare sqlite3 file whose name does not end in ``.db3`` (which rosbags
    needs) is linked under one that does.
    """

    def __init__(self, source: Path, wal: dict[Path, Path]) -> None:
        import tempfile

        self._folder = tempfile.TemporaryDirectory(prefix="execmodel-bag-")
        root = Path(self._folder.name)
        try:
            if source.is_dir():
                self.path = root / source.name
                self.path.mkdir()
                for entry in sorted(source.iterdir()):
                    if entry.name == "metadata.yaml" or (entry.is_file() and not is_sidecar(entry)):
                        self._place(entry, self.path / entry.name, wal.get(entry))
            else:
                self.path = root / f"{source.stem or 'storage'}{_SQLITE3_ENDING}"
                self._place(source, self.path, wal.get(source))
        except BaseException:
            self.remove()
            raise

    @staticmethod
    def _place(original: Path, target: Path, wal: Path | None) -> None:
        if wal is None:
            target.symlink_to(original.resolve())
            return
        _copy(original, target)
        _copy(wal, target.with_name(target.name + "-wal"))
        import sqlite3

        try:
            connection = sqlite3.connect(target)  # the copy's, read and written here only
            try:
                connection.execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchall()
                connection.execute("PRAGMA journal_mode=DELETE").fetchall()
            finally:
                connection.close()
        except sqlite3.Error as error:
            raise InputError(
                original, f"cannot read the write-ahead log {wal.name}: {error}"
            ) from None

    def remove(self) -> None:
        with contextlib.suppress(OSError):
            self._folder.cleanup()


def _copy(source: Path, target: Path) -> None:
    with open_regular(source) as stream, open(target, "xb") as out:
        try:
            shutil.copyfileobj(stream, out, 1 << 20)
        except OSError as error:
            raise InputError(source, f"cannot copy: {error.strerror or error}") from None


def _decoders(path: Path, connections, ros1: bool, distro: str | None) -> dict[int, Any]:
    """``connection id -> decode(raw bytes)`` for the wanted connections."""
    from rosbags.interfaces import MessageDefinitionFormat

    recorded = [c for c in connections if c.msgdef.format != MessageDefinitionFormat.NONE]
    try:  # the recording's own definitions
        stored = _recorded_store(tuple(_definition(c) for c in recorded))
    except _DefinitionError as failed:
        connection = recorded[failed.index]
        raise InputError(path, _definition_problem(connection, failed.error)) from None
    decoders: dict[int, Any] = {}
    for connection in connections:
        # the distribution's definitions, for connections without their own
        store = stored if connection in recorded else _known_types(ros1, distro)
        if connection.msgtype not in store.types:
            raise InputError(path, _definition_problem(connection, KeyError()))
        deserialize = store.deserialize_ros1 if ros1 else store.deserialize_cdr
        decoders[connection.id] = lambda raw, d=deserialize, t=connection.msgtype: d(raw, t)
    return decoders


def _definition(connection) -> tuple[str, bool, str]:
    """``(type, whether MSG (else IDL), text)`` of a connection's recorded definition."""
    from rosbags.interfaces import MessageDefinitionFormat

    definition = connection.msgdef
    return connection.msgtype, definition.format == MessageDefinitionFormat.MSG, definition.data


def _definition_problem(connection, error: Exception) -> str:
    if isinstance(error, KeyError):
        return (
            f"{connection.topic}: no definition of {connection.msgtype} in the bag, and it is "
            "not a standard message type"
        )
    return (
        f"{connection.topic}: cannot parse the definition of {connection.msgtype}: "
        f"{type(error).__name__}"
    )


class _DefinitionError(Exception):
    """The definition at ``index`` did not parse or register (``error``)."""

    def __init__(self, index: int, error: Exception) -> None:
        self.index, self.error = index, error


@functools.lru_cache(maxsize=16)
def _recorded_store(definitions: tuple[tuple[str, bool, str], ...]):
    """A typestore of a recording's own definitions (:func:`_definition` of each connection),
    registered in order. Made once per set of definitions: parsing them and generating their
    code is most of the cost of opening a short bag, and a session's bags share them."""
    from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

    store = get_typestore(Stores.EMPTY)
    for index, (msgtype, is_msg, data) in enumerate(definitions):
        try:
            if is_msg:
                types = get_types_from_msg(data, msgtype)
            else:
                types = {}
                for block in data.split("=" * 80 + "\n"):
                    idl = block.split("\n", 1)[1] if block.startswith("IDL: ") else block
                    if idl.strip():
                        types.update(get_types_from_idl(idl))
            store.register(types)
        except Exception as error:  # noqa: BLE001 - a definition that does not parse
            raise _DefinitionError(index, error) from None
    return store


@functools.lru_cache(maxsize=4)
def _known_types(ros1: bool, distro: str | None):
    """rosbags' definitions of the recording's ROS distribution (Humble when unknown), with the
    ROS 2 ``vision_msgs`` detections registered."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    if ros1:
        return get_typestore(Stores.ROS1_NOETIC)
    store_name = f"ROS2_{(distro or 'humble').upper()}"
    store = get_typestore(getattr(Stores, store_name, Stores.ROS2_HUMBLE))
    with contextlib.suppress(Exception):  # a distribution whose geometry_msgs differ
        store.register(get_types_from_msg(ros2msg_schema(DETECTIONS_TYPE), DETECTIONS_TYPE))
    return store
