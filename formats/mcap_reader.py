"""MCAP recordings: the messages of chosen topics, decoded from the schemas in the file.

Encodings: ROS 2 (``cdr`` / ``ros2msg``, as ``ros2 bag record -s mcap`` writes), ROS 1 (``ros1`` /
``ros1msg``, as ``mcap convert`` writes from a ``.bag``) and JSON (``json`` / ``jsonschema``),
decoded by the mcap library's ROS decoder packages from the schemas embedded in the file. Only
the profile's topics are decoded, through the file's chunk index where it has one, so camera
images on other topics are never decoded and memory stays bounded by the chunk size. What the
messages mean is :mod:`.recording`'s business.
"""

from __future__ import annotations

import contextlib
import json
import os
import struct
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.decoder import DecoderFactory
from mcap.exceptions import DecoderNotFoundError, McapError
from mcap.reader import NonSeekingReader, breakup_chunk, make_reader
from mcap.records import Chunk, Message, MessageIndex, Schema
from mcap.stream_reader import StreamReader
from mcap_ros1.decoder import DecoderFactory as Ros1DecoderFactory
from mcap_ros1.decoder import McapROS1DecodeError
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory
from mcap_ros2.decoder import McapROS2DecodeError

from .errors import InputError
from .files import open_regular
from .log_formats import LOG_FORMAT
from .recording import LOST, Recording, Sink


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
            except RecursionError:
                raise JsonDecodeError("a json message is nested too deeply") from None
            except ValueError as error:  # an integer of more digits than Python converts
                raise JsonDecodeError(f"a json message cannot be read ({error})") from None

        return decode


#: The leading bytes of a zstd frame, as of a zstd-compressed storage file.
_ZSTD_FRAME = LOG_FORMAT["zstd"].magic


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


_DAMAGE = (
    McapError,
    EOFError,
    struct.error,
    ValueError,
    KeyError,
    IndexError,
    OSError,
    zstandard.ZstdError,  # a zstd chunk whose bytes are damaged
    RuntimeError,  # lz4's errors, for an lz4 chunk whose bytes are damaged
    OverflowError,  # a damaged length field
    MemoryError,  # a damaged length or size field that asks for more memory than there is
)
#: Errors of messages that are intact but cannot be decoded (checked before damage).
_UNDECODABLE = (DecoderNotFoundError, McapROS1DecodeError, McapROS2DecodeError, JsonDecodeError)


def _decoded(path: Path, topics: list[str], salvage: bool, sink: Sink) -> str:
    """Deliver the messages of ``topics`` to ``sink``; returns what salvage had to skip.

    Without ``salvage`` messages stream straight to ``sink`` (a damaged file is an error, so a
    partial delivery never counts); with it, they are held until the file has read cleanly, and
    a damaged file is read again chunk by chunk.
    """
    held: list[tuple[str, int, Any]] = []
    with open_regular(path) as stream:
        try:
            reader = make_reader(stream, validate_crcs=True, decoder_factories=_decoders())
            messages = reader.iter_decoded_messages(topics=topics, log_time_order=False)
            for _, channel, message, decoded in messages:
                if salvage:
                    held.append((channel.topic, message.log_time, decoded))
                else:
                    sink(channel.topic, message.log_time, decoded)
            for item in held:
                sink(*item)
            return ""
        except InputError:
            raise
        except _UNDECODABLE as error:
            raise InputError(path, f"cannot decode: {_describe(error)}") from None
        except _DAMAGE as error:
            if not salvage:
                problem = f"truncated or corrupt MCAP ({_describe(error)})"
                raise InputError(path, problem + "; --salvage reads what is intact") from None
        except Exception as error:  # a schema that does not parse, say
            raise InputError(path, f"cannot decode: {_describe(error)}") from None
        return _salvage(stream, path, topics, sink)


def _salvage(stream, path: Path, topics: list[str], sink: Sink) -> str:
    """Deliver what is intact in a damaged file; returns what was skipped.

    With a readable summary, every indexed chunk is read on its own and damaged chunks are
    skipped; without one (a truncated file), records are read in order up to the damage.
    """
    try:
        stream.seek(0)
        summary = make_reader(stream).get_summary()
    except _DAMAGE:
        summary = None
    if summary is None or not summary.chunk_indexes:
        return _salvage_in_order(stream, path, topics, sink)
    wanted = {cid: ch for cid, ch in summary.channels.items() if ch.topic in topics}
    decode = _ChannelDecoders(path, summary)
    skipped = []
    for index in sorted(summary.chunk_indexes, key=lambda i: i.chunk_start_offset):
        if not any(cid in wanted for cid in index.message_index_offsets):
            continue
        try:
            batch = _chunk_messages(stream, index, wanted, decode)
        except InputError:
            raise
        except _UNDECODABLE as error:
            raise InputError(path, f"cannot decode: {_describe(error)}") from None
        except _DAMAGE as error:
            skipped.append(f"byte {index.chunk_start_offset} ({_describe(error)})")
            batch = _lost_messages(stream, index, wanted)
        except Exception as error:  # noqa: BLE001 - as in _decoded
            raise InputError(path, f"cannot decode: {_describe(error)}") from None
        for item in batch:
            sink(*item)
    if not skipped:
        return ""
    return f"skipped {len(skipped)} damaged chunk(s): " + "; ".join(skipped)


def _salvage_in_order(stream, path: Path, topics: list[str], sink: Sink) -> str:
    """A file without a readable summary: its records in order, up to the damage."""
    count = 0
    stream.seek(0)
    try:
        reader = NonSeekingReader(stream, validate_crcs=True, decoder_factories=_decoders())
        for _, channel, message, decoded in reader.iter_decoded_messages(
            topics=topics, log_time_order=False
        ):
            sink(channel.topic, message.log_time, decoded)
            count += 1
    except _UNDECODABLE as error:
        raise InputError(path, f"cannot decode: {_describe(error)}") from None
    except _DAMAGE as error:
        return f"read {count} messages up to the damage ({_describe(error)})"
    except Exception as error:  # noqa: BLE001 - as in _decoded
        raise InputError(path, f"cannot decode: {_describe(error)}") from None
    return ""


class _ChannelDecoders:
    """A decoder per channel of one file, made when the channel's first message is met."""

    def __init__(self, path: Path, summary) -> None:
        self.path, self.summary = path, summary
        self.factories = _decoders()
        self.made: dict[int, Any] = {}

    def __call__(self, channel, data: bytes) -> Any:
        if channel.id not in self.made:
            schema = self.summary.schemas.get(channel.schema_id)
            self.made[channel.id] = _decoder_for(self.path, self.factories, channel, schema)
        return self.made[channel.id](data)


def _chunk_messages(stream, index, wanted, decode: _ChannelDecoders) -> list:
    """``[(topic, log_time, decoded)]`` of the wanted messages of one chunk (raises on damage)."""
    stream.seek(index.chunk_start_offset + 1 + 8)  # past the opcode and record length
    chunk = Chunk.read(ReadDataStream(stream))
    batch = []
    for record in breakup_chunk(chunk, validate_crc=True):
        if isinstance(record, Message) and record.channel_id in wanted:
            channel = wanted[record.channel_id]
            batch.append((channel.topic, record.log_time, decode(channel, record.data)))
    return batch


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
        except _DAMAGE:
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


class McapRecording(Recording):
    """An .mcap file, or the .mcap files of one rosbag2 folder, as one recording."""

    def __init__(self, files: Sequence[Path], name: str) -> None:
        self.files = list(files)
        self.name = name
        self.source = self.files[0] if len(self.files) == 1 else self.files[0].parent
        self._origin: dict[str, Path] = {}

    def read(self, topics: Sequence[str], sink: Sink, salvage: bool) -> str:
        notes = []
        for path in self.files:

            def deliver(topic: str, time: int, message: Any, path: Path = path) -> None:
                self._origin.setdefault(topic, path)
                sink(topic, time, message)

            note = _decoded(path, list(topics), salvage, deliver)
            if note:
                notes.append(f"{path.name}: {note}")
        return "; ".join(notes)

    def file_of(self, topic: str) -> Path:
        return self._origin.get(topic, self.source)

    def start_ns(self) -> int:
        """The earliest start of its files (:func:`mcap_start_ns`); 0 when none has a message."""
        starts = [start for path in self.files if (start := mcap_start_ns(path)) is not None]
        return min(starts, default=0)

    def topic_types(self) -> dict[str, str]:
        types: dict[str, str] = {}
        for path in self.files:
            with contextlib.suppress(InputError, *_DAMAGE), open_regular(path) as stream:
                summary = make_reader(stream).get_summary()
                if summary is None:
                    continue
                for channel in summary.channels.values():
                    types[channel.topic] = topic_type(summary, channel)
        return types


def topic_type(summary, channel) -> str:
    """A channel's message type: its schema's name (``geometry_msgs/msg/PoseStamped``), or its
    message encoding when it has no schema."""
    schema = summary.schemas.get(channel.schema_id)
    return schema.name if schema else channel.message_encoding


def mcap_start_ns(path: Path) -> int | None:
    """The log time of the file's first message, as ``mcap info`` shows its start: the summary's
    statistics (``message_start_time``), else the earliest start of its chunk indexes, else (no
    summary: a file cut short, or written without one) the earliest log time of its records,
    read up to any damage without decompressing a chunk. None: no message."""
    with open_regular(path) as stream:
        try:
            summary = make_reader(stream).get_summary()
        except _DAMAGE:
            summary = None
        if summary is not None:
            statistics = summary.statistics
            if statistics is not None and statistics.message_count:
                return statistics.message_start_time
            chunks = [i.message_start_time for i in summary.chunk_indexes if i.message_end_time]
            if chunks:
                return min(chunks)
            if statistics is not None:
                return None
        stream.seek(0)
        size = os.fstat(stream.fileno()).st_size
        reader = StreamReader(stream, emit_chunks=True, record_size_limit=size)
        earliest = None
        with contextlib.suppress(*_DAMAGE):
            for record in reader.records:
                if isinstance(record, Chunk) and record.message_end_time:  # 0: no message
                    time = record.message_start_time
                elif isinstance(record, Message):
                    time = record.log_time
                else:
                    continue
                earliest = time if earliest is None else min(earliest, time)
        return earliest
