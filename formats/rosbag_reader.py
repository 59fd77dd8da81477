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
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .errors import InputError
from .inputs import LOG_SUFFIXES, check_regular_file
from .recording import Recording, Sink
from .ros2_messages import DETECTIONS_TYPE, ros2msg_schema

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
    """A ROS 1 ``.bag`` file, or a rosbag2 folder or bare ``.db3`` file, read with rosbags.

    Parameters
    ----------
    path : Path
        The ``.bag`` file, the rosbag2 folder (holding ``metadata.yaml``) or the ``.db3`` file.
    name : str
        The prefix of the recording's episode ids.
    """

    def __init__(self, path: Path, name: str) -> None:
        self.source = path
        self.name = name
        self.ros1 = path.is_file() and path.suffix.lower() == ".bag"

    def _check_files(self) -> None:
        """Every file rosbags may open is a regular file (a pipe would block it forever)."""
        if not self.source.is_dir():
            check_regular_file(self.source)
            return
        for entry in sorted(self.source.iterdir()):
            if entry.name == "metadata.yaml" or entry.suffix.lower() in LOG_SUFFIXES:
                check_regular_file(entry)

    def _reader(self):
        from rosbags.rosbag1 import Reader as Ros1Reader
        from rosbags.rosbag2 import Reader as Ros2Reader

        self._check_files()
        try:
            return Ros1Reader(self.source) if self.ros1 else Ros2Reader(self.source)
        except Exception as error:  # noqa: BLE001 - rosbags raises several kinds here
            problem = f"cannot read the bag: {_advice(self.source, error)}"
            raise InputError(self.source, problem) from None

    @contextlib.contextmanager
    def _opened(self):
        reader = self._reader()
        try:
            reader.open()
        except Exception as error:  # noqa: BLE001 - ReaderError, OSError, YAML, sqlite errors
            raise InputError(
                self.source, f"cannot read the bag: {_advice(self.source, error)}"
            ) from None
        try:
            yield reader
        finally:
            with contextlib.suppress(Exception):
                reader.close()

    def topic_types(self) -> dict[str, str]:
        with self._opened() as reader:
            return {c.topic: c.msgtype for c in reader.connections}

    def read(self, topics: Sequence[str], sink: Sink, salvage: bool) -> str:
        with self._opened() as reader:
            wanted = [c for c in reader.connections if c.topic in set(topics)]
            if not wanted:
                return ""
            decode = _decoders(self.source, wanted, self.ros1, getattr(reader, "ros_distro", None))
            messages = reader.messages(connections=wanted)
            while True:
                try:
                    connection, time, raw = next(messages)
                except StopIteration:
                    return ""
                except Exception as error:  # noqa: BLE001 - damaged chunk, sqlite, zstd errors
                    problem = f"truncated or corrupt bag ({_advice(self.source, error)})"
                    raise InputError(self.source, problem) from None
                try:
                    message = decode[connection.id](raw)
                except Exception as error:  # noqa: BLE001 - any serde failure is bad bytes
                    raise InputError(
                        self.source,
                        f"cannot decode {connection.topic} ({connection.msgtype}) at log time "
                        f"{time}: {type(error).__name__}: {error}",
                    ) from None
                sink(connection.topic, time, message)


def _decoders(path: Path, connections, ros1: bool, distro: str | None) -> dict[int, Any]:
    """``connection id -> decode(raw bytes)`` for the wanted connections."""
    from rosbags.interfaces import MessageDefinitionFormat
    from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

    stored = get_typestore(Stores.EMPTY)  # the recording's own definitions
    known = None  # the distribution's definitions, for connections without their own
    decoders: dict[int, Any] = {}
    for connection in connections:
        definition = connection.msgdef
        try:
            if definition.format == MessageDefinitionFormat.NONE:
                if known is None:
                    known = _known_types(ros1, distro)
                store = known
            else:
                if definition.format == MessageDefinitionFormat.MSG:
                    types = get_types_from_msg(definition.data, connection.msgtype)
                else:
                    types = {}
                    for block in definition.data.split("=" * 80 + "\n"):
                        idl = block.split("\n", 1)[1] if block.startswith("IDL: ") else block
                        if idl.strip():
                            types.update(get_types_from_idl(idl))
                stored.register(types)
                store = stored
            if connection.msgtype not in store.types:
                raise KeyError(connection.msgtype)
        except KeyError:
            raise InputError(
                path,
                f"{connection.topic}: no definition of {connection.msgtype} in the bag, and it is "
                "not a standard message type",
            ) from None
        except Exception as error:  # noqa: BLE001 - a definition that does not parse
            raise InputError(
                path,
                f"{connection.topic}: cannot parse the definition of {connection.msgtype}: "
                f"{type(error).__name__}",
            ) from None
        deserialize = store.deserialize_ros1 if ros1 else store.deserialize_cdr
        decoders[connection.id] = lambda raw, d=deserialize, t=connection.msgtype: d(raw, t)
    return decoders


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
