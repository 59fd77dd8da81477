"""Reading grasp experiences from robot recordings (MCAP) through a topic profile.

Encodings: ROS 2 (``cdr`` / ``ros2msg``, as ``ros2 bag record -s mcap`` writes), ROS 1 (``ros1`` /
``ros1msg``, as ``mcap convert`` writes from a ``.bag``) and JSON (``json`` / ``jsonschema``),
decoded by the mcap library's ROS decoder packages from the schemas embedded in the file. Only
the profile's topics are decoded, through the file's chunk index where it has one, so camera
images on other topics are never decoded and memory stays bounded by the chunk size.

Segmentation (SPEC): an attempt is one goal pose, the last detection at or before it, and the
first outcome after it and before the next goal; the annotation, if any, likewise. The handle used
is the detected box nearest the robot (smallest norm of its centre).
"""

from __future__ import annotations

import bisect
import contextlib
import json
import struct
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.decoder import DecoderFactory
from mcap.exceptions import DecoderNotFoundError, McapError
from mcap.reader import NonSeekingReader, breakup_chunk, make_reader
from mcap.records import Chunk, Message, MessageIndex, Schema
from mcap_ros1.decoder import DecoderFactory as Ros1DecoderFactory
from mcap_ros1.decoder import McapROS1DecodeError
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory
from mcap_ros2.decoder import McapROS2DecodeError

from .errors import InputError
from .experiences import Experiences, concatenate
from .profile import HSR_HANDLE_GRASP, TopicProfile


class JsonDecodeError(McapError):
    """A ``json`` message whose payload is not JSON."""


class _JsonDecoderFactory(DecoderFactory):
    """Decodes ``json`` messages (schema ``jsonschema`` or none) into plain dicts."""

    def decoder_for(self, message_encoding: str, schema: Schema | None):
        if message_encoding != "json":
            return None

        def decode(data: bytes) -> Any:
            try:
                return json.loads(data)
            except (UnicodeDecodeError, json.JSONDecodeError) as error:
                raise JsonDecodeError(f"a json message is not JSON ({error})") from None

        return decode


_ZSTD_FRAME = b"\x28\xb5\x2f\xfd"


class _MessageCompressed(DecoderFactory):
    """A decoder factory that first undoes rosbag2's per-message zstd compression.

    ``ros2 bag record --compression-mode message`` stores each CDR payload as a zstd frame; a CDR
    payload itself starts with its encapsulation header (00 00/01 ...), never with zstd's magic.
    """

    def __init__(self, inner: DecoderFactory) -> None:
        self._inner = inner

    def decoder_for(self, message_encoding: str, schema: Schema | None):
        decode = self._inner.decoder_for(message_encoding, schema)
        if decode is None:
            return None

        def decompress_then_decode(data: bytes) -> Any:
            if data[:4] == _ZSTD_FRAME:
                data = zstandard.ZstdDecompressor().decompressobj().decompress(data)
            return decode(data)

        return decompress_then_decode


def _decoders() -> list[DecoderFactory]:
    """Fresh decoder factories for one file: the ROS factories cache their decoders by schema
    id, and schema ids belong to a file."""
    return [_MessageCompressed(Ros2DecoderFactory()), Ros1DecoderFactory(), _JsonDecoderFactory()]


@dataclass(frozen=True)
class ExtractionReport:
    """What reading one recording found and skipped."""

    source: str
    goals: int = 0
    skipped_without_outcome: int = 0
    skipped_without_detection: int = 0
    skipped_unknown_outcome: int = 0
    skipped_damaged: int = 0  # attempts whose messages sat in a damaged chunk (--salvage)
    salvage: str = ""  # what --salvage could not read, "" when the file was intact


class FieldError(Exception):
    """A message lacks a field the profile needs, or holds a non-finite number there."""


def _get(message: Any, path: str) -> Any:
    """A field by dotted path, from decoded ROS objects or JSON dicts alike."""
    value = message
    for name in path.split("."):
        try:
            value = value[name] if isinstance(value, dict) else getattr(value, name)
        except (KeyError, AttributeError, TypeError):
            raise FieldError(f"no field {path!r}") from None
    return value


def _vector(message: Any, path: str) -> tuple[float, float, float]:
    """The (x, y, z) of a Point or Vector3 field, finite."""
    v = _get(message, path)
    raw = [_get(v, axis) for axis in "xyz"]
    # Numbers only: a JSON string or boolean is not a coordinate (float() would take both).
    if not all(isinstance(x, int | float) and not isinstance(x, bool) for x in raw):
        raise FieldError(f"field {path!r} is not numeric")
    values = tuple(float(x) for x in raw)
    if not all(np.isfinite(values)):
        raise FieldError(f"field {path!r} holds NaN or infinity")
    return values  # type: ignore[return-value]


@dataclass
class _Stream:
    """Decoded messages of one topic, in log-time order."""

    times: list[int] = field(default_factory=list)
    messages: list[Any] = field(default_factory=list)

    def add(self, time: int, message: Any) -> None:
        self.times.append(time)
        self.messages.append(message)

    def sort(self) -> None:
        order = sorted(range(len(self.times)), key=self.times.__getitem__)
        self.times = [self.times[i] for i in order]
        self.messages = [self.messages[i] for i in order]

    def last_at_or_before(self, time: int) -> int | None:
        i = bisect.bisect_right(self.times, time) - 1
        return i if i >= 0 else None

    def first_in(self, start: int, end: int) -> int | None:
        """First message with start <= time < end."""
        i = bisect.bisect_left(self.times, start)
        return i if i < len(self.times) and self.times[i] < end else None


_DAMAGE = (McapError, EOFError, struct.error, ValueError, KeyError, IndexError, OSError)
#: Errors of messages that are intact but cannot be decoded (checked before damage).
_UNDECODABLE = (DecoderNotFoundError, McapROS1DecodeError, McapROS2DecodeError, JsonDecodeError)


def _decoded(path: Path, topics: list[str], salvage: bool) -> tuple[list, str]:
    """``[(topic, log_time, decoded)]`` of the given topics, and what salvage had to skip."""
    with open(path, "rb") as stream:
        try:
            reader = make_reader(stream, validate_crcs=True, decoder_factories=_decoders())
            messages = reader.iter_decoded_messages(topics=topics, log_time_order=False)
            return [(c.topic, m.log_time, d) for _, c, m, d in messages], ""
        except _UNDECODABLE as error:
            raise InputError(path, f"cannot decode: {_describe(error)}") from None
        except _DAMAGE as error:
            if not salvage:
                problem = f"truncated or corrupt MCAP ({_describe(error)})"
                raise InputError(path, problem + "; --salvage reads what is intact") from None
        except Exception as error:  # a schema that does not parse, say
            raise InputError(path, f"cannot decode: {_describe(error)}") from None
        return _salvage(stream, path, topics)


def _salvage(stream, path: Path, topics: list[str]) -> tuple[list, str]:
    """What is intact in a damaged file.

    With a readable summary, every indexed chunk is read on its own and damaged chunks are
    skipped; without one (a truncated file), records are read in order up to the damage.
    """
    try:
        stream.seek(0)
        summary = make_reader(stream).get_summary()
    except _DAMAGE:
        summary = None
    if summary is None or not summary.chunk_indexes:
        out: list[tuple[str, int, Any]] = []
        stream.seek(0)
        try:
            reader = NonSeekingReader(stream, validate_crcs=True, decoder_factories=_decoders())
            for _, channel, message, decoded in reader.iter_decoded_messages(
                topics=topics, log_time_order=False
            ):
                out.append((channel.topic, message.log_time, decoded))
        except _UNDECODABLE as error:
            raise InputError(path, f"cannot decode: {_describe(error)}") from None
        except _DAMAGE as error:
            return out, f"read {len(out)} messages up to the damage ({_describe(error)})"
        return out, ""

    wanted = {cid: ch for cid, ch in summary.channels.items() if ch.topic in topics}
    factories = _decoders()
    decoders: dict[int, Any] = {}
    out, skipped = [], []
    for index in sorted(summary.chunk_indexes, key=lambda i: i.chunk_start_offset):
        if not any(cid in wanted for cid in index.message_index_offsets):
            continue
        try:
            stream.seek(index.chunk_start_offset + 1 + 8)  # past the opcode and record length
            chunk = Chunk.read(ReadDataStream(stream))
            batch = []
            for record in breakup_chunk(chunk, validate_crc=True):
                if isinstance(record, Message) and record.channel_id in wanted:
                    channel = wanted[record.channel_id]
                    if record.channel_id not in decoders:
                        decoders[record.channel_id] = _decoder_for(
                            path, factories, channel, summary.schemas.get(channel.schema_id)
                        )
                    decoded = decoders[record.channel_id](record.data)
                    batch.append((channel.topic, record.log_time, decoded))
            out.extend(batch)
        except _UNDECODABLE as error:
            raise InputError(path, f"cannot decode: {_describe(error)}") from None
        except (*_DAMAGE, zstandard.ZstdError, RuntimeError) as error:
            skipped.append(f"byte {index.chunk_start_offset} ({_describe(error)})")
            out.extend(_lost_messages(stream, index, wanted))
    if not skipped:
        return out, ""
    return out, f"skipped {len(skipped)} damaged chunk(s): " + "; ".join(skipped)


#: Stands for a message of a damaged chunk: its time is known from the chunk's message index.
LOST = object()


def _lost_messages(stream, index, wanted) -> list[tuple[str, int, Any]]:
    """Placeholders for the wanted messages of a damaged chunk, from its message index records
    (written after the chunk), so that attempts keep their goal numbers and no attempt is paired
    with the wrong detection or outcome."""
    lost = []
    for channel_id, offset in index.message_index_offsets.items():
        if channel_id not in wanted:
            continue
        try:
            stream.seek(offset + 1 + 8)
            entries = MessageIndex.read(ReadDataStream(stream)).records
        except (*_DAMAGE, RuntimeError):
            continue
        lost.extend((wanted[channel_id].topic, log_time, LOST) for log_time, _ in entries)
    return lost


def _decoder_for(path: Path, factories, channel, schema):
    for factory in factories:
        decoder = factory.decoder_for(channel.message_encoding, schema)
        if decoder is not None:
            return decoder
    encoding = channel.message_encoding
    raise InputError(path, f"cannot decode: no decoder for message encoding {encoding!r}")


def _describe(error: BaseException) -> str:
    text = str(error).strip().splitlines()[0] if str(error).strip() else ""
    return f"{type(error).__name__}: {text}" if text else type(error).__name__


def read_mcap_experiences(
    files: Sequence[Path],
    name: str,
    profile: TopicProfile = HSR_HANDLE_GRASP,
    salvage: bool = False,
) -> tuple[Experiences, ExtractionReport]:
    """Experiences of one recording: an .mcap file, or the .mcap files of one rosbag2 folder.

    ``name`` prefixes the episode ids (``<name>-<goal index>``); errors name the offending file.
    """
    topics = [
        profile.detections_topic,
        profile.goal_topic,
        profile.outcome_topic,
        profile.annotation_topic,
    ]
    streams = {topic: _Stream() for topic in topics}
    origin: dict[str, Path] = {}
    salvage_notes = []
    for path in files:
        decoded, salvaged = _decoded(path, topics, salvage)
        if salvaged:
            salvage_notes.append(f"{path.name}: {salvaged}")
        for topic, time, message in decoded:
            streams[topic].add(time, message)
            origin.setdefault(topic, path)
    for stream in streams.values():
        stream.sort()
    source = files[0] if len(files) == 1 else files[0].parent

    goals = streams[profile.goal_topic]
    detections = streams[profile.detections_topic]
    outcomes = streams[profile.outcome_topic]
    annotations = streams[profile.annotation_topic]
    if not goals.times:
        raise InputError(source, f"no messages on the goal topic {profile.goal_topic}")

    rows: dict[str, list] = {k: [] for k in ("id", "stamp", "gripper", "box", "success", "rel")}
    skipped = dict.fromkeys(("outcome", "detection", "unknown"), 0)
    damaged = 0
    never = np.iinfo(np.int64).max
    for index, (time, goal) in enumerate(zip(goals.times, goals.messages, strict=True)):
        next_goal = goals.times[index + 1] if index + 1 < len(goals.times) else never
        seen = detections.last_at_or_before(time)
        outcome_at = outcomes.first_in(time, next_goal)
        note_at = annotations.first_in(time, next_goal)
        if any(
            at is not None and stream.messages[at] is LOST
            for stream, at in ((detections, seen), (outcomes, outcome_at), (annotations, note_at))
        ) or goal is LOST:
            damaged += 1
            continue
        try:
            attempt = _attempt(
                profile, origin, goal, time, detections, seen, outcomes, outcome_at,
                annotations, note_at,
            )  # fmt: skip
        except _Skip as skip:
            skipped[skip.reason] += 1
            continue
        gripper, box, success, relations = attempt
        rows["id"].append(f"{name}-{index:05d}")
        rows["stamp"].append(time)
        rows["gripper"].append(gripper)
        rows["box"].append(box)
        rows["success"].append(success)
        rows["rel"].append(relations)

    n = len(rows["id"])
    experiences = Experiences(
        episode_id=np.array(rows["id"], dtype=object),
        stamp=np.array(rows["stamp"], dtype=np.int64).astype("datetime64[ns]"),
        action=np.full(n, profile.action, dtype=object),
        object_type=np.full(n, profile.object_type, dtype=object),
        gripper=np.array(rows["gripper"], dtype=float).reshape(n, 3),
        boxes=np.array(rows["box"], dtype=float).reshape(n, 6),
        success=np.array(rows["success"], dtype=bool),
        labelled=np.ones(n, dtype=bool),
        mode=np.full(n, "", dtype=object),
        failure_relations=tuple(rows["rel"]),
        synthetic=np.zeros(n, dtype=bool),
        source_episode_id=np.full(n, None, dtype=object),
        source=np.full(n, str(source), dtype=object),
    )
    report = ExtractionReport(
        source=str(source),
        goals=len(goals.times),
        skipped_without_outcome=skipped["outcome"],
        skipped_without_detection=skipped["detection"],
        skipped_unknown_outcome=skipped["unknown"],
        skipped_damaged=damaged,
        salvage="; ".join(salvage_notes),
    )
    return concatenate([experiences]), report


class _Skip(Exception):
    """An attempt that cannot be formed; ``reason`` is the counter it goes to."""

    def __init__(self, reason: str) -> None:
        self.reason = reason


def _attempt(
    profile: TopicProfile, origin: dict[str, Path], goal: Any, time: int,
    detections: _Stream, seen: int | None, outcomes: _Stream, outcome_at: int | None,
    annotations: _Stream, note_at: int | None,
) -> tuple[tuple[float, ...], tuple[float, ...], bool, tuple[str, ...] | None]:  # fmt: skip
    """(gripper, box, success, relations) of the attempt of one goal.

    Raises :class:`_Skip` for an attempt without a detection or outcome, and InputError naming
    the file, topic and log time for a message that is wrong (frame, fields, values).
    """
    topic = profile.goal_topic
    at = time
    try:
        _check_frame(origin[topic], topic, goal, profile.frame)
        gripper = _vector(goal, "pose.position")
        if seen is None:
            raise _Skip("detection")
        topic, at = profile.detections_topic, detections.times[seen]
        array = detections.messages[seen]
        _check_frame(origin[topic], topic, array, profile.frame)
        box = _nearest_box(array)
        if box is None:
            raise _Skip("detection")
        if outcome_at is None:
            raise _Skip("outcome")
        topic, at = profile.outcome_topic, outcomes.times[outcome_at]
        outcome = str(_get(outcomes.messages[outcome_at], "data")).strip()
        if outcome not in (profile.success_string, profile.failure_string):
            raise _Skip("unknown")
        relations = None
        if note_at is not None:
            topic, at = profile.annotation_topic, annotations.times[note_at]
            relations = _relations(
                origin[topic], at, _get(annotations.messages[note_at], "data")
            )
    except FieldError as error:
        raise InputError(origin[topic], f"{topic} at log time {at}: {error}") from None
    return gripper, box, outcome == profile.success_string, relations


def _check_frame(path: Path, topic: str, message: Any, frame: str) -> None:
    found = str(_get(message, "header.frame_id"))
    if found != frame:
        raise InputError(
            path, f"frame mismatch on {topic}: {found!r}, but the profile expects {frame!r}"
        )


def _nearest_box(array: Any) -> tuple[float, ...] | None:
    """(min xyz, max xyz) of the detected box whose centre is nearest the robot, or None."""
    best, best_norm = None, np.inf
    for detection in _get(array, "detections"):
        centre = np.array(_vector(detection, "bbox.center.position"))
        size = np.array(_vector(detection, "bbox.size"))
        norm = float(np.linalg.norm(centre))
        if norm < best_norm:
            best, best_norm = (centre, size), norm
    if best is None:
        return None
    centre, size = best
    if np.any(size < 0):
        raise FieldError("a detected box has a negative size")
    return (*(centre - size / 2), *(centre + size / 2))


def _relations(path: Path, time: int, text: Any) -> tuple[str, ...]:
    with contextlib.suppress(TypeError, ValueError):
        value = json.loads(text)
        if isinstance(value, list) and all(isinstance(v, str) for v in value):
            return tuple(value)
    raise InputError(path, f"annotation at log time {time}: not a JSON list of relation names")


def iter_recordings(paths: Sequence[Path]) -> Iterator[tuple[list[Path], str]]:
    """Group MCAP files into recordings, each with a name for its episode ids.

    A rosbag2 folder's files form one recording named after the folder; any other file is one
    recording named after its stem. Where two recordings would share a name (the same file name
    in two daily folders), parent folders are prefixed until the names differ.
    """
    groups: dict[Path, list[Path]] = {}
    for path in paths:
        folder = path.parent
        key = folder if (folder / "metadata.yaml").is_file() else path
        groups.setdefault(key, []).append(path)
    keys = list(groups)
    depth = {key: 1 for key in keys}

    def name(key: Path) -> str:
        parts = key.with_suffix("").parts if key.is_file() else key.parts
        return "/".join(parts[-depth[key] :])

    while True:
        names = [name(key) for key in keys]
        clashes = {n for n in names if names.count(n) > 1}
        grown = False
        for key, n in zip(keys, names, strict=True):
            parts = key.with_suffix("").parts if key.is_file() else key.parts
            if n in clashes and depth[key] < len(parts):
                depth[key] += 1
                grown = True
        if not clashes or not grown:
            break
    for key in keys:
        yield sorted(groups[key]), name(key)


def mcap_topics(path: Path) -> set[str] | None:
    """The topics listed in an MCAP file's summary, or None when it has no readable summary."""
    try:
        with open(path, "rb") as stream:
            summary = make_reader(stream).get_summary()
    except _DAMAGE:
        return None
    if summary is None:
        return None
    return {channel.topic for channel in summary.channels.values()}
