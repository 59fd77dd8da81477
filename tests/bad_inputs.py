"""Bad inputs for the reliability suite, made here from good ones (nothing is stored).

- :func:`write_session_mcap`: a small JSON-encoded robot recording written with the ``mcap``
  library (detections, goals, outcomes; goals optionally in ``odom`` with the transform on
  ``/tf`` and ``/tf_static``), with a hook that changes one message.
- :func:`corrupt_chunk`: damage the compressed bytes of one chunk of an MCAP file.
- :func:`rewrite_mcap`: copy an MCAP file, changing the JSON messages of one topic.
- Parquet helpers that change one column of a table.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

DETECTIONS = "/handle_detector/detections"
GOAL = "/grasp_handle/goal_pose"
OUTCOME = "/grasp_handle/outcome"
TF = "/tf"
TF_STATIC = "/tf_static"

T0_NS = 1_767_700_000 * 10**9
PERIOD_NS = 10 * 10**9
DETECTION_LEAD_NS = 500_000_000
OUTCOME_DELAY_NS = 6_000_000_000

#: (handle centre, gripper offset from it) of attempt i, cycling; outcomes alternate.
_CENTRES = ((0.712, 0.031, 0.548), (0.688, 0.112, 0.433), (0.745, -0.058, 0.612))
_OFFSETS = ((-0.009, -0.002, 0.003), (-0.098, -0.003, 0.002), (-0.009, 0.001, 0.053))
SIZE = (0.021, 0.135, 0.027)

Message = dict
#: ``change(topic, index, message)`` may edit the message of ``topic`` number ``index`` in place.
Change = Callable[[str, int, Message], None]


def _stamp(ns: int) -> dict:
    return {"sec": ns // 10**9, "nanosec": ns % 10**9}


def _pose(position) -> dict:
    x, y, z = position
    return {
        "position": {"x": x, "y": y, "z": z},
        "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
    }


def session_messages(attempts: int, goal_frame: str = "base_link") -> list[tuple[str, int, dict]]:
    """(topic, log time, message) of a session, in log-time order.

    With ``goal_frame`` other than ``base_link`` the goals are in that frame, and the recording
    has an identity transform ``base_link`` -> ``goal_frame`` on ``/tf_static`` and one sample
    per attempt on ``/tf`` (``goal_frame`` -> ``goal_frame/moving``, unused by the chain but
    read: it exercises the TF stamps).
    """
    messages: list[tuple[str, int, dict]] = []
    if goal_frame != "base_link":
        messages.append((TF_STATIC, T0_NS - 10**9, _tf("base_link", goal_frame, T0_NS - 10**9)))
    for i in range(attempts):
        centre = _CENTRES[i % len(_CENTRES)]
        offset = _OFFSETS[i % len(_OFFSETS)]
        gripper = tuple(c + o for c, o in zip(centre, offset, strict=True))
        goal = T0_NS + i * PERIOD_NS
        seen = goal - DETECTION_LEAD_NS
        box = {"center": _pose(centre), "size": dict(zip("xyz", SIZE, strict=True))}
        detection = {
            "header": {"frame_id": "base_link", "stamp": _stamp(seen)},
            "detections": [{"bbox": box}],
        }
        messages.append((DETECTIONS, seen, detection))
        if goal_frame != "base_link":
            messages.append((TF, goal - 1000, _tf(goal_frame, f"{goal_frame}/moving", goal - 1000)))
        pose = {"header": {"frame_id": goal_frame, "stamp": _stamp(goal)}, "pose": _pose(gripper)}
        messages.append((GOAL, goal, pose))
        outcome = {"data": "success" if i % 2 == 0 else "failure"}
        messages.append((OUTCOME, goal + OUTCOME_DELAY_NS, outcome))
    return messages


def _tf(parent: str, child: str, ns: int) -> dict:
    return {
        "transforms": [
            {
                "header": {"frame_id": parent, "stamp": _stamp(ns)},
                "child_frame_id": child,
                "transform": {
                    "translation": {"x": 0.0, "y": 0.0, "z": 0.0},
                    "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
                },
            }
        ]
    }


def write_session_mcap(
    path: Path,
    attempts: int = 6,
    goal_frame: str = "base_link",
    change: Change | None = None,
    compression: CompressionType = CompressionType.NONE,
    chunk_size: int = 1 << 20,
    encoded: Callable[[bytes], bytes] | None = None,
) -> Path:
    """A JSON-encoded recording; ``change`` edits messages before they are written, and
    ``encoded`` edits every message's bytes (for what ``json.dumps`` cannot write)."""
    counts: dict[str, int] = {}
    with open(path, "wb") as stream:
        writer = Writer(stream, chunk_size=chunk_size, compression=compression)
        writer.start(profile="", library="execmodel-tests (bad inputs)")
        schema = writer.register_schema("object", "jsonschema", b'{"type": "object"}')
        channels: dict[str, int] = {}
        for sequence, (topic, time, message) in enumerate(session_messages(attempts, goal_frame)):
            index = counts.get(topic, 0)
            counts[topic] = index + 1
            if change is not None:
                change(topic, index, message)
            if topic not in channels:
                channels[topic] = writer.register_channel(topic, "json", schema)
            data = json.dumps(message).encode()
            if encoded is not None:
                data = encoded(data)
            writer.add_message(channels[topic], time, data, time, sequence)
        writer.finish()
    return path


def set_goal_stamp(index: int, sec: object) -> Change:
    """A change: goal ``index``'s ``header.stamp.sec`` becomes ``sec``."""

    def change(topic: str, i: int, message: Message) -> None:
        if topic == GOAL and i == index:
            message["header"]["stamp"]["sec"] = sec

    return change


def deeply_nested(depth: int) -> tuple[Change, Callable[[bytes], bytes]]:
    """A change and an encoding: the second outcome gets a list nested ``depth`` deep."""

    def change(topic: str, i: int, message: Message) -> None:
        if topic == OUTCOME and i == 1:
            message["deep"] = []

    def encoded(data: bytes) -> bytes:
        return data.replace(b'"deep": []', b'"deep": ' + b"[" * depth + b"]" * depth)

    return change, encoded


def set_tf_stamp(index: int, sec: object) -> Change:
    """A change: the ``index``-th ``/tf`` message's transform stamp ``sec`` becomes ``sec``."""

    def change(topic: str, i: int, message: Message) -> None:
        if topic == TF and i == index:
            message["transforms"][0]["header"]["stamp"]["sec"] = sec

    return change


def chunk_offsets(path: Path) -> list[tuple[int, int, int]]:
    """(start offset, length, compressed size) of every chunk, in file order."""
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None
    return sorted(
        (c.chunk_start_offset, c.chunk_length, c.compressed_size) for c in summary.chunk_indexes
    )


def corrupt_chunk(source: Path, target: Path, index: int) -> tuple[int, int]:
    """Copy ``source`` with the middle of chunk ``index``'s compressed records inverted.

    Returns the chunk's (start offset, length).
    """
    start, length, compressed = chunk_offsets(source)[index]
    data = bytearray(source.read_bytes())
    middle = start + length - compressed // 2  # the records end the chunk record
    for k in range(8):
        data[middle + k] ^= 0xFF
    target.write_bytes(bytes(data))
    return start, length


def rewrite_mcap(source: Path, target: Path, topic: str, change: Callable[[int, dict], None]):
    """Copy an MCAP file record by record, ``change(index, row)`` editing ``topic``'s JSON."""
    with open(source, "rb") as stream:
        reader = make_reader(stream)
        messages = list(reader.iter_messages())
    with open(target, "wb") as stream:
        writer = Writer(stream)
        writer.start(profile="", library="execmodel-tests (rewritten)")
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        count = 0
        for schema, channel, message in messages:
            if schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(
                    schema.name, schema.encoding, schema.data
                )
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schemas[schema.id]
                )
            data = message.data
            if channel.topic == topic:
                row = json.loads(data)
                change(count, row)
                count += 1
                data = json.dumps(row).encode()
            writer.add_message(
                channels[channel.id], message.log_time, data, message.publish_time, message.sequence
            )
        writer.finish()
    return target


# ---------------------------------------------------------------------------------------------
# Parquet
# ---------------------------------------------------------------------------------------------


def replaced(table: pa.Table, name: str, array: pa.Array) -> pa.Table:
    """``table`` with column ``name`` replaced by ``array`` (whatever its type)."""
    index = table.schema.get_field_index(name)
    return table.set_column(index, pa.field(name, array.type), array)


def write_table(table: pa.Table, path: Path) -> Path:
    pq.write_table(table, path)
    return path


def sparse_file(path: Path, size: int, head: bytes = b"") -> Path:
    """A file of ``size`` bytes that takes no room on disk (beyond ``head``)."""
    with open(path, "wb") as stream:
        stream.write(head)
        stream.truncate(size)
    return path


def fifo(path: Path) -> Path:
    os.mkfifo(path)
    return path
