"""Copies of recordings as the ROS tools leave them, and what their containers say, with the
mcap library, rosbags and the stdlib sqlite3 alone (never execmodel).

- :func:`shifted_mcap`: an MCAP recording re-recorded later (every log and publish time moved).
- :func:`mcap_start`: an MCAP file's start, as ``mcap info`` shows it.
- :func:`start_stamp`: a start as episode ids carry it (UTC ``YYYYmmddTHHMMSS``).
- :func:`killed_wal_copy`: a sqlite3 rosbag2 folder as a recorder killed in WAL mode leaves it.
- :func:`write_split_bag`: a ROS 1 session as ``rosbag record --split`` writes it.
- :func:`snapshot`: every file under a path with its bytes' SHA-256 and its mtime.
"""

from __future__ import annotations

import hashlib
import shutil
import sqlite3
import time
from collections.abc import Sequence
from pathlib import Path

import hsr_fixtures as H
from mcap.reader import make_reader
from mcap.writer import Writer as McapWriter
from rosbags.rosbag1 import Writer as Bag1Writer


def start_stamp(ns: int) -> str:
    """UTC ``YYYYmmddTHHMMSS`` of a time in ns."""
    return time.strftime("%Y%m%dT%H%M%S", time.gmtime(ns // 10**9))


def mcap_start(path: Path) -> int:
    """The summary's ``message_start_time`` (what ``mcap info`` shows as the start)."""
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and summary.statistics is not None
    return summary.statistics.message_start_time


def shifted_mcap(source: Path, target: Path, shift_ns: int) -> Path:
    """The recording with every message ``shift_ns`` later (schemas, channels and metadata
    as they are; the messages' bytes unchanged)."""
    with open(source, "rb") as stream, open(target, "wb") as out:
        reader = make_reader(stream)
        header = reader.get_header()
        writer = McapWriter(out)
        writer.start(profile=header.profile, library=header.library)
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if schema is not None and schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(
                    schema.name, schema.encoding, schema.data
                )
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(
                    channel.topic,
                    channel.message_encoding,
                    schemas.get(channel.schema_id, 0),
                    dict(channel.metadata),
                )
            writer.add_message(
                channels[channel.id],
                log_time=message.log_time + shift_ns,
                data=message.data,
                publish_time=message.publish_time + shift_ns,
                sequence=message.sequence,
            )
        for metadata in reader.iter_metadata():
            writer.add_metadata(metadata.name, dict(metadata.metadata))
        writer.finish()
    return target


def snapshot(path: Path) -> dict[str, tuple[str, int]]:
    """Relative name -> (SHA-256 of the bytes, mtime in ns) of every file under ``path`` (or of
    ``path`` itself): what reading must leave as it was."""
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    root = path.parent if path.is_file() else path
    return {
        str(p.relative_to(root)): (hashlib.sha256(p.read_bytes()).hexdigest(), p.stat().st_mtime_ns)
        for p in files
    }


def killed_wal_copy(
    folder: Path, targets: Sequence[Path], cut_ns: int, shm: bool = True
) -> list[Path]:
    """Copies of a sqlite3 rosbag2 folder as a recorder killed in WAL mode leaves it: the
    messages logged at or after ``cut_ns`` only in ``<db>-wal`` (committed, never checkpointed
    into the database), ``-shm`` beside it if ``shm``.

    Made with the stdlib sqlite3 on a staging copy: the later messages are taken out of the
    database, the database switched to WAL mode with automatic checkpoints off, the messages
    inserted again in one transaction, and the files copied while that connection is still
    open, which is the state a SIGKILL leaves on disk. ``folder`` itself is not changed.
    """
    staging = folder.parent / f".{folder.name}-wal-staging"
    shutil.copytree(folder, staging)
    (db,) = staging.glob("*.db3")
    with sqlite3.connect(db) as connection:
        later = connection.execute(
            "SELECT id, topic_id, timestamp, data FROM messages WHERE timestamp >= ? ORDER BY id",
            (cut_ns,),
        ).fetchall()
        connection.execute("DELETE FROM messages WHERE timestamp >= ?", (cut_ns,))
    connection.execute("VACUUM")
    connection.close()
    assert later, "nothing after the cut"
    live = sqlite3.connect(db, isolation_level=None)
    assert live.execute("PRAGMA journal_mode=WAL").fetchone() == ("wal",)
    live.execute("PRAGMA wal_autocheckpoint=0")
    live.execute("BEGIN")
    live.executemany(
        "INSERT INTO messages (id, topic_id, timestamp, data) VALUES (?, ?, ?, ?)", later
    )
    live.execute("COMMIT")
    wal = db.with_name(db.name + "-wal")
    assert wal.stat().st_size > 0
    for target in targets:
        target.mkdir(parents=True)
        for entry in staging.iterdir():
            if entry.name.endswith("-shm") and not shm:
                continue
            shutil.copy2(entry, target / entry.name)
    live.close()
    shutil.rmtree(staging)
    return list(targets)


def immutable_count(db: Path) -> int:
    """Messages a reader that ignores the write-ahead log sees (SQLite ``immutable``), read
    from a copy so that nothing beside ``db`` is touched."""
    copy = db.parent.parent / f".{db.name}.immutable-copy"
    shutil.copyfile(db, copy)
    try:
        connection = sqlite3.connect(f"file:{copy}?immutable=1", uri=True)
        (count,) = connection.execute("SELECT count(*) FROM messages").fetchone()
        connection.close()
    finally:
        copy.unlink()
    return count


def write_split_bag(
    folder: Path, name: str, cuts: Sequence[int], session: H.Session = H.SESSION
) -> list[Path]:
    """The session as ``rosbag record --split`` writes it: ``NAME_0.bag``, ``NAME_1.bag``, ...
    (rosbags ``rosbag1.Writer``), each a complete bag of the messages logged between two cuts,
    each with the connections of its own messages; /tf_static's one latched message is in the
    first file only, as rosbag leaves it."""
    builder = H.Builder(1)
    everything = H.messages(session)
    bounds = [-1, *cuts, 2**63]
    paths = []
    for k in range(len(bounds) - 1):
        part = [m for m in everything if bounds[k] <= m.log_time < bounds[k + 1]]
        assert part, f"part {k} is empty"
        path = folder / f"{name}_{k}.bag"
        with Bag1Writer(path) as writer:
            connections = {}
            for msg in part:
                key = (msg.topic, msg.callerid)
                if key not in connections:
                    typename = H.typename_of(msg)
                    text, md5 = builder.definition(typename)
                    connections[key] = writer.add_connection(
                        msg.topic,
                        typename,
                        msgdef=text,
                        md5sum=md5,
                        callerid=msg.callerid,
                        latching=1 if msg.latched else None,
                    )
                writer.write(connections[key], msg.log_time, builder.serialize(msg))
        paths.append(path)
    return paths
