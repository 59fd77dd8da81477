"""Results as MCAP: diagnoses or synthetic experiences, one JSON message per table row, plus a 3D
scene per attempt (``foxglove.SceneUpdate``) so a person can scrub through the failures in Foxglove.

Tables go on their own topic with a JSON Schema derived from the Arrow schema (string -> string,
float -> number, int -> integer, bool -> boolean, timestamp -> ``{sec, nsec}`` as Foxglove's time,
list -> array); a null value is left out of its message, so nullable columns are simply not
required (Foxglove's JSON Schema support takes one type per field, never ``[type, "null"]``);
log time = publish time = the row's stamp. The bytes
depend only on the inputs: no wall-clock time, a fixed library string, messages in log-time order.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
from mcap.exceptions import McapError
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader
from mcap.writer import Writer
from zstandard import ZstdError

from .atomic import atomic_output
from .diagnoses import (
    FALSIFYING_COLUMNS,
    DiagnosisRecords,
    check_point_columns,
    falsifying_columns,
    library_of_points,
)
from .errors import InputError, one_line
from .experiences import SCHEMA as EXPERIENCE_SCHEMA
from .experiences import Experiences, experiences_from_table
from .files import open_regular
from .output_markers import DIAGNOSES_TOPIC, EXPERIENCES_TOPIC, MCAP_METADATA_NAME
from .recording import FieldError, time_ns
from .tables import timestamp_ns
from .times import iso_time
from .value_types import is_json_number

#: The topics of results: DIAGNOSES_TOPIC and EXPERIENCES_TOPIC (:mod:`.output_markers`, which
#: also recognises our files by them), and the scenes.
SCENE_TOPIC = "/execmodel/scene"

DIAGNOSIS_SCHEMA_NAME = "execmodel.Diagnosis"
EXPERIENCE_SCHEMA_NAME = "execmodel.Experience"
SCENE_SCHEMA_NAME = "foxglove.SceneUpdate"
SCENE_SCHEMA_FILE = "foxglove.SceneUpdate.json"

#: Written in the MCAP header; fixed so that the same input gives the same bytes.
LIBRARY = "execmodel"

_NS = 1_000_000_000

# Scene look (colours rgba in 0..1, sizes in metres unless said otherwise).
BOX_COLOUR = (0.55, 0.65, 0.80, 0.35)  # translucent grey-blue
FAILED_COLOUR = (0.90, 0.10, 0.10, 1.0)  # red
FALSIFYING_COLOUR = (1.00, 0.55, 0.00, 1.0)  # orange
CORRECTED_COLOUR = (0.10, 0.75, 0.20, 1.0)  # green
TEXT_COLOUR = (1.0, 1.0, 1.0, 1.0)
SPHERE_DIAMETER = 0.015
LINE_THICKNESS = 0.003
TEXT_HEIGHT_ABOVE_BOX = 0.04
FONT_SIZE_PX = 14.0  # scale-invariant text: screen pixels
_DELETE_ALL = 1  # foxglove.SceneEntityDeletionType.ALL
_LINE_LIST = 2  # foxglove.LineType.LINE_LIST


@dataclass(frozen=True)
class AttemptScene:
    """What a person needs to see why one grasp failed; absolute robot-base-frame metres."""

    episode_id: str
    stamp_ns: int  # the attempt's time (log time of its messages)
    frame: str  # e.g. "base_link"
    box: np.ndarray  # (6,) min_x, min_y, min_z, max_x, max_y, max_z of the detected handle
    failed: np.ndarray  # (3,) the failed grasp (gripper position)
    falsifying: np.ndarray | None  # (3,) x_f, None when no diagnosis
    corrected: np.ndarray | None  # (3,) the corrected grasp, None when none
    label: str  # short text, e.g. the explanation or the diagnosed relations


# --------------------------------------------------------------------------------------------
# Writing


def write_diagnoses_mcap(
    target: str | Path, table: pa.Table, scenes: Sequence[AttemptScene] = ()
) -> None:
    """The diagnoses table (formats.diagnoses.SCHEMA) on DIAGNOSES_TOPIC, plus scenes."""
    write_table_mcap(
        target, table, DIAGNOSES_TOPIC, DIAGNOSIS_SCHEMA_NAME, "stamp", scenes, kind="diagnoses"
    )


def write_experiences_mcap(
    target: str | Path, table: pa.Table, scenes: Sequence[AttemptScene] = ()
) -> None:
    """A (synthetic) experience table on EXPERIENCES_TOPIC, plus scenes."""
    write_table_mcap(
        target, table, EXPERIENCES_TOPIC, EXPERIENCE_SCHEMA_NAME, "stamp", scenes, kind="synthetic"
    )


def write_table_mcap(
    target: str | Path,
    table: pa.Table,
    topic: str,
    schema_name: str,
    stamp_column: str,
    scenes: Sequence[AttemptScene],
    kind: str | None = None,
) -> None:
    """Write ``table`` (one JSON message per row on ``topic``) and ``scenes`` (one
    ``foxglove.SceneUpdate`` each on SCENE_TOPIC) as an MCAP file, atomically.

    Rows are stamped with ``stamp_column``; all messages are written in log-time order (ties: table
    rows before scenes, then in input order). The table's channel exists even with no rows; the
    scene channel only when there are scenes. ``kind`` (``output_markers.OUTPUT_KINDS``) is
    written as a metadata record ``execmodel`` (``{"kind": kind}``), the marker of our own
    outputs.

    A row stamped before 1970 (which an MCAP log time cannot hold, though a Parquet table can) is
    InputError naming the target and the row's episode. Raises ValueError/TypeError on other
    tables or scenes that cannot be written (a bug upstream, not bad user input).
    """
    _check_log_times(target, table, stamp_column)
    stamps = _stamps_ns(table, stamp_column)
    rows = _row_payloads(table)
    scene_payloads = [_encode(scene_update(scene)) for scene in scenes]
    events = [(stamps[i], 0, i, rows[i]) for i in range(len(rows))]
    events += [(int(s.stamp_ns), 1, i, scene_payloads[i]) for i, s in enumerate(scenes)]
    events.sort(key=lambda e: e[:3])

    table_schema = _encode(table_json_schema(table.schema, schema_name))
    with atomic_output(target) as temporary, open(temporary, "wb") as stream:
        writer = Writer(stream)
        writer.start(profile="", library=LIBRARY)
        if kind is not None:
            writer.add_metadata(MCAP_METADATA_NAME, {"kind": kind})
        table_channel = writer.register_channel(
            topic, "json", writer.register_schema(schema_name, "jsonschema", table_schema)
        )
        scene_channel = None
        if scenes:
            scene_channel = writer.register_channel(
                SCENE_TOPIC,
                "json",
                writer.register_schema(SCENE_SCHEMA_NAME, "jsonschema", scene_schema_bytes()),
            )
        sequence = {0: 0, 1: 0}
        for log_time, kind, _, data in events:
            writer.add_message(
                table_channel if kind == 0 else scene_channel,
                log_time=log_time,
                data=data,
                publish_time=log_time,
                sequence=sequence[kind],
            )
            sequence[kind] += 1
        writer.finish()


@cache
def scene_schema_bytes() -> bytes:
    """The bytes of Foxglove's SceneUpdate JSON Schema, shipped in ``formats/schemas``."""
    return resources.files(__package__).joinpath("schemas", SCENE_SCHEMA_FILE).read_bytes()


def _encode(value: object) -> bytes:
    return json.dumps(value, ensure_ascii=False, separators=(",", ":"), allow_nan=False).encode()


def _time(ns: int) -> dict:
    return {"sec": ns // _NS, "nsec": ns % _NS}


# --- Arrow schema -> JSON Schema


def _time_schema() -> dict:
    """Foxglove's time: whole seconds and nanoseconds since the Unix epoch."""
    return {
        "type": "object",
        "title": "time",
        "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": _NS - 1},
        },
        "required": ["sec", "nsec"],
    }


def _type_schema(kind: pa.DataType, where: str) -> dict:
    if pa.types.is_dictionary(kind):
        return _type_schema(kind.value_type, where)
    if pa.types.is_string(kind) or pa.types.is_large_string(kind):
        return {"type": "string"}
    if pa.types.is_floating(kind):
        return {"type": "number"}
    if pa.types.is_integer(kind):
        return {"type": "integer"}
    if pa.types.is_boolean(kind):
        return {"type": "boolean"}
    if pa.types.is_timestamp(kind):
        return _time_schema()
    if pa.types.is_list(kind) or pa.types.is_large_list(kind):
        # Items are never null (checked when writing), whatever the Arrow item field says.
        return {"type": "array", "items": _type_schema(kind.value_type, where)}
    raise TypeError(f"column {where!r}: Arrow type {kind} has no JSON mapping")


def table_json_schema(schema: pa.Schema, title: str) -> dict:
    """The JSON Schema of one row of a table with this Arrow schema.

    Non-nullable columns are required; a nullable column's key is absent where it is null.
    """
    properties = {field.name: _type_schema(field.type, field.name) for field in schema}
    return {
        "title": title,
        "type": "object",
        "properties": properties,
        "required": [field.name for field in schema if not field.nullable],
        "additionalProperties": False,
    }


# --- Arrow rows -> JSON values


def _json_values(array: pa.Array, where: str) -> list:
    """The values of one column as JSON-ready Python values (None for null)."""
    kind = array.type
    if pa.types.is_dictionary(kind):
        return _json_values(array.cast(kind.value_type), where)
    if pa.types.is_timestamp(kind):
        ns = timestamp_ns(array).to_pylist()
        if any(v is not None and v < 0 for v in ns):
            raise ValueError(f"column {where!r}: time before 1970 cannot be written")
        return [None if v is None else _time(v) for v in ns]
    if pa.types.is_list(kind) or pa.types.is_large_list(kind):
        inner = _json_values(array.flatten(), where)
        if any(v is None for v in inner):
            raise ValueError(f"column {where!r}: null inside a list cannot be written")
        out, start = [], 0
        for length in pc.list_value_length(array).to_pylist():
            if length is None:
                out.append(None)
            else:
                out.append(inner[start : start + length])
                start += length
        return out
    values = array.to_pylist()
    if pa.types.is_floating(kind):
        for row, v in enumerate(values):
            if v is not None and not math.isfinite(v):
                raise ValueError(f"column {where!r}, row {row}: NaN or infinite value")
    return values


def _row_payloads(table: pa.Table) -> list[bytes]:
    for field in table.schema:
        _type_schema(field.type, field.name)  # fail early on unmappable types
    columns = [_json_values(table.column(n).combine_chunks(), n) for n in table.column_names]
    names = table.column_names
    return [
        _encode({n: v for n, v in zip(names, values, strict=True) if v is not None})
        for values in zip(*columns, strict=True)
    ]


def _check_log_times(target: str | Path, table: pa.Table, name: str) -> None:
    """A stamp before 1970 is the user's data, not a bug: InputError naming the episode."""
    if name not in table.column_names or not pa.types.is_timestamp(table.column(name).type):
        return
    column = table.column(name)
    ns = timestamp_ns(column)
    negative = np.flatnonzero(np.nan_to_num(ns.to_numpy(zero_copy_only=False), nan=0.0) < 0)
    if len(negative):
        row = int(negative[0])
        episode = (
            table.column("episode_id")[row].as_py() if "episode_id" in table.column_names else row
        )
        raise InputError(
            target,
            f"episode {episode!r} is stamped before 1970, which an MCAP log time cannot hold "
            "(write .parquet instead)",
        )


def _stamps_ns(table: pa.Table, name: str) -> list[int]:
    if name not in table.column_names:
        raise ValueError(f"stamp column {name!r} is not in the table")
    column = table.column(name)
    if not pa.types.is_timestamp(column.type):
        raise TypeError(f"stamp column {name!r}: expected a timestamp, found {column.type}")
    if column.null_count:
        raise ValueError(f"stamp column {name!r}: null stamp")
    ns = timestamp_ns(column).to_pylist()
    if any(v < 0 for v in ns):
        raise ValueError(f"stamp column {name!r}: time before 1970 cannot be a log time")
    return ns


# --- Scenes


def _point(values, size: int, what: str, episode: str) -> list[float]:
    array = np.asarray(values, dtype=float)
    if array.shape != (size,) or not np.all(np.isfinite(array)):
        raise ValueError(f"scene {episode!r}: {what} must be {size} finite numbers, got {values!r}")
    return [float(v) for v in array]


def _vector(p: Sequence[float]) -> dict:
    return {"x": p[0], "y": p[1], "z": p[2]}


def _colour(rgba: tuple[float, float, float, float]) -> dict:
    return {"r": rgba[0], "g": rgba[1], "b": rgba[2], "a": rgba[3]}


def _pose(position: Sequence[float]) -> dict:
    return {
        "position": _vector(position),
        "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
    }


def _sphere(position: Sequence[float], rgba) -> dict:
    d = SPHERE_DIAMETER
    return {"pose": _pose(position), "size": {"x": d, "y": d, "z": d}, "color": _colour(rgba)}


def _segment(start: Sequence[float], end: Sequence[float], rgba) -> dict:
    return {
        "type": _LINE_LIST,
        "pose": _pose((0.0, 0.0, 0.0)),
        "thickness": LINE_THICKNESS,
        "scale_invariant": False,
        "points": [_vector(start), _vector(end)],
        "color": _colour(rgba),
        "colors": [],
        "indices": [],
    }


def scene_update(scene: AttemptScene) -> dict:
    """One ``foxglove.SceneUpdate`` (as JSON-ready dict): delete everything older, then one entity
    with the handle box, the failed / falsifying / corrected grasps, segments between them, and a
    text label above the box."""
    episode = str(scene.episode_id)
    stamp = int(scene.stamp_ns)
    if stamp < 0:
        raise ValueError(f"scene {episode!r}: negative stamp {stamp}")
    box = _point(scene.box, 6, "box", episode)
    low, high = box[:3], box[3:]
    if any(a > b for a, b in zip(low, high, strict=True)):
        raise ValueError(f"scene {episode!r}: box min > max")
    failed = _point(scene.failed, 3, "failed", episode)
    falsifying = None if scene.falsifying is None else _point(scene.falsifying, 3, "x_f", episode)
    corrected = (
        None if scene.corrected is None else _point(scene.corrected, 3, "corrected", episode)
    )
    centre = [(a + b) / 2 for a, b in zip(low, high, strict=True)]
    size = [b - a for a, b in zip(low, high, strict=True)]

    spheres = [_sphere(failed, FAILED_COLOUR)]
    lines = []
    if falsifying is not None:
        spheres.append(_sphere(falsifying, FALSIFYING_COLOUR))
        lines.append(_segment(failed, falsifying, FALSIFYING_COLOUR))
    if corrected is not None:
        spheres.append(_sphere(corrected, CORRECTED_COLOUR))
        lines.append(_segment(failed, corrected, CORRECTED_COLOUR))
    text = {
        "pose": _pose([centre[0], centre[1], high[2] + TEXT_HEIGHT_ABOVE_BOX]),
        "billboard": True,
        "font_size": FONT_SIZE_PX,
        "scale_invariant": True,
        "color": _colour(TEXT_COLOUR),
        "text": str(scene.label),
    }
    time = _time(stamp)
    entity = {
        "timestamp": time,
        "frame_id": str(scene.frame),
        "id": episode,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [
            {"key": "episode_id", "value": episode},
            {"key": "label", "value": str(scene.label)},
        ],
        "arrows": [],
        "cubes": [{"pose": _pose(centre), "size": _vector(size), "color": _colour(BOX_COLOUR)}],
        "spheres": spheres,
        "cylinders": [],
        "lines": lines,
        "triangles": [],
        "texts": [text],
        "models": [],
    }
    return {
        "deletions": [{"timestamp": time, "type": _DELETE_ALL, "id": ""}],
        "entities": [entity],
    }


# --------------------------------------------------------------------------------------------
# Reading


def _reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not a JSON number")


#: Also raised on corrupt files: lz4's errors (RuntimeError), and a damaged length field inside a
#: record (OverflowError, or MemoryError when the reader tries to allocate it).
_CORRUPT = (RuntimeError, OverflowError, MemoryError)


def _read_topic(path: Path, topic: str) -> list[tuple[int, bytes]]:
    """(log time, payload) of every message on ``topic``, in log-time order (stable)."""
    channels: dict[int, Channel] = {}
    messages: list[tuple[int, bytes]] = []
    try:
        with open_regular(path) as stream:
            size = os.fstat(stream.fileno()).st_size  # no record is longer than the file
            reader = StreamReader(stream, validate_crcs=True, record_size_limit=size)
            for record in reader.records:
                if isinstance(record, Channel):
                    if record.topic == topic:
                        channels[record.id] = record
                elif isinstance(record, Message) and record.channel_id in channels:
                    messages.append((record.log_time, record.data))
    except OSError as error:
        raise InputError(path, f"cannot read: {error.strerror or error}") from None
    except (McapError, ZstdError, struct.error, EOFError, ValueError, *_CORRUPT) as error:
        raise InputError(path, f"not a readable MCAP file ({_error_text(error)})") from None
    if not channels:
        raise InputError(path, f"no {topic} topic (not an execmodel results file?)")
    for channel in channels.values():
        if channel.message_encoding != "json":
            raise InputError(
                path, f"topic {topic}: message encoding {channel.message_encoding!r}, expected json"
            )
    messages.sort(key=lambda m: m[0])
    return messages


def _error_text(error: BaseException) -> str:
    return one_line(error, 200) or type(error).__name__


def read_diagnoses_mcap(path: str | Path, library=None) -> DiagnosisRecords:
    """The diagnoses on DIAGNOSES_TOPIC of an MCAP file, in log-time order, with x_f in the
    fields of ``library``'s parameters (``falsifying_<name>``; None: of the library the first
    message's fields name, ``diagnoses.library_of_points``)."""
    path = Path(path)
    messages = _read_topic(path, DIAGNOSES_TOPIC)
    if library is None:
        with contextlib.suppress(ValueError, TypeError):  # the reading below says why
            library = library_of_points(list(json.loads(messages[0][1]))) if messages else None
    point_fields = (
        FALSIFYING_COLUMNS if library is None else falsifying_columns(library.parameter_names)
    )
    rows = [
        _diagnosis(
            path, f"message {i} on {DIAGNOSES_TOPIC} (at {iso_time(log_time)})", data, point_fields
        )
        for i, (log_time, data) in enumerate(messages)
    ]
    return DiagnosisRecords(
        episode_id=np.array([r[0] for r in rows], dtype=object),
        relations=tuple(r[1] for r in rows),
        support=tuple(r[2] for r in rows),
        falsifying=np.array([r[3] for r in rows], dtype=float).reshape(-1, len(point_fields)),
        source=str(path),
        model_ids=frozenset(r[4] for r in rows if r[4] is not None),
    )


def _diagnosis(path: Path, where: str, data: bytes, point_fields: Sequence[str]) -> tuple:
    """(episode_id, relations, support, x_f) of one diagnosis message, validated (x_f from
    ``point_fields``)."""
    try:
        row = json.loads(data, parse_constant=_reject_constant)
    except ValueError as error:  # includes UnicodeDecodeError and JSONDecodeError
        raise InputError(path, f"{where}: not valid JSON ({_error_text(error)})") from None
    if not isinstance(row, dict):
        raise InputError(path, f"{where}: expected a JSON object")

    def field(name: str, expected: str, ok) -> object:
        if name not in row:
            raise InputError(path, f"{where}: field {name!r} missing")
        if not ok(row[name]):
            raise InputError(path, f"{where}: field {name!r}: expected {expected}")
        return row[name]

    episode = field("episode_id", "a string", lambda v: isinstance(v, str))
    names = field(
        "relations",
        "a list of strings",
        lambda v: isinstance(v, list) and all(isinstance(n, str) for n in v),
    )
    support = field(
        "support",
        f"a list of numbers, one per relation ({len(names)})",
        lambda v: isinstance(v, list) and len(v) == len(names) and all(map(is_json_number, v)),
    )
    check_point_columns(path, list(row), point_fields)
    point = [
        field(name, "a finite number", lambda v: is_json_number(v) and math.isfinite(v))
        for name in point_fields
    ]
    model = row.get("model_id")
    model = model if isinstance(model, str) else None
    return (
        episode,
        tuple(names),
        tuple(float(s) for s in support),
        [float(v) for v in point],
        model,
    )


def read_experiences_mcap(path: str | Path) -> Experiences:
    """Experiences written by ``execmodel correct -o X.mcap`` (EXPERIENCES_TOPIC), validated as
    any experience table is; columns that are absent from a message were null."""
    path = Path(path)
    rows = []
    for i, (log_time, data) in enumerate(_read_topic(path, EXPERIENCES_TOPIC)):
        where = f"message {i} on {EXPERIENCES_TOPIC} (at {iso_time(log_time)})"
        try:
            row = json.loads(data, parse_constant=_reject_constant)
        except ValueError as error:
            raise InputError(path, f"{where}: not valid JSON ({_error_text(error)})") from None
        if not isinstance(row, dict):
            raise InputError(path, f"{where}: expected a JSON object")
        stamp = row.get("stamp")
        if not (isinstance(stamp, dict) and {"sec", "nsec"} <= set(stamp)):
            raise InputError(path, f"{where}: field 'stamp': expected {{sec, nsec}}")
        try:
            row["stamp"] = time_ns(stamp["sec"], stamp["nsec"], "field 'stamp'")
        except FieldError as error:
            raise InputError(path, f"{where}: {error}") from None
        rows.append(row)
    names = list(dict.fromkeys([f.name for f in EXPERIENCE_SCHEMA] + [k for r in rows for k in r]))
    types = {f.name: f.type for f in EXPERIENCE_SCHEMA}
    types["stamp"] = pa.int64()
    try:
        # The schema's types where known, so that an empty or all-null column keeps its type.
        columns = {name: pa.array([r.get(name) for r in rows], types.get(name)) for name in names}
        columns["stamp"] = columns["stamp"].cast(pa.timestamp("ns", tz="UTC"))
        table = pa.table(columns)
    except (pa.ArrowException, TypeError, ValueError) as error:
        problem = f"{EXPERIENCES_TOPIC}: inconsistent fields ({_error_text(error)})"
        raise InputError(path, problem) from None
    return experiences_from_table(table, path)
