"""Our own outputs, recognised among logs: by the marker each carries, and those written before
there was one by their columns or topics.

Our outputs say what they are in their metadata (:func:`output_kind`): Parquet key-value
metadata ``execmodel.kind``, and in MCAP a metadata record ``execmodel`` with a ``kind`` key.
Reading a marker is cheap (a Parquet footer, an MCAP summary and one metadata record) and never
raises for what a file holds: a file that cannot be read has no marker, and its reader reports
why.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import BinaryIO

from .errors import InputError
from .files import open_regular
from .log_formats import sniff_format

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

#: The topics of our MCAP results (``formats.mcap_results``): diagnoses, synthetic experiences.
DIAGNOSES_TOPIC = "/execmodel/diagnoses"
EXPERIENCES_TOPIC = "/execmodel/synthetic_experiences"

#: The columns that tell a table of ours written before there was a marker.
_COLUMNS_OF = {
    "diagnoses": {"relations", "support", "falsifying_x"},
    "sweep": {"parameter", "value", "repeat", "correct"},
}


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


def table_columns(path: Path) -> set[str] | None:
    """The column names of a Parquet file, from its footer; None when it cannot be read (its
    reader reports what is wrong with it)."""
    import pyarrow.parquet as pq

    try:
        return set(pq.read_schema(path).names)
    except Exception:  # noqa: BLE001 - unreadable files are reported when read
        return None


def kind_by_columns(columns: set[str] | None) -> str | None:
    """What a table of ours written before outputs carried a marker is, by its columns
    (``diagnoses``, ``sweep``); None for any other table."""
    for kind, needed in _COLUMNS_OF.items():
        if columns is not None and needed <= columns:
            return kind
    return None


def mcap_topics(path: Path) -> set[str] | None:
    """The topics listed in an MCAP file's summary, or None when it has no readable summary."""
    from mcap.reader import make_reader

    try:
        with open_regular(path) as stream:
            summary = make_reader(stream).get_summary()
    except Exception:  # noqa: BLE001 - a damaged summary: its reader reports it
        return None
    if summary is None:
        return None
    return {channel.topic for channel in summary.channels.values()}


def unmarked_diagnoses(path: Path) -> bool:
    """A table or MCAP file of diagnoses written before outputs carried a marker: by its columns
    (those of diagnoses and none of experiences) or topics (:data:`DIAGNOSES_TOPIC`)."""
    try:
        kind = sniff_format(path)
    except InputError:
        return False
    if kind == "parquet":
        columns = table_columns(path)
        return kind_by_columns(columns) == "diagnoses" and "gripper_x" not in columns
    return kind == "mcap" and DIAGNOSES_TOPIC in (mcap_topics(path) or set())


def holds_our_experiences(path: Path) -> bool:
    """An MCAP file of synthetic experiences that ``correct`` wrote (not a robot recording), by
    its topics (:data:`EXPERIENCES_TOPIC`)."""
    return EXPERIENCES_TOPIC in (mcap_topics(path) or set())
