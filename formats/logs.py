"""Reading experiences from any mix of logs: Parquet tables and robot recordings.

Robot recordings are MCAP files, ROS 1 bags (one file, or the files of a split bag) and rosbag2
folders (whatever their storage); each becomes one :class:`~.recording.Recording` read through
the topic profile (:func:`group_recordings`).
"""

from __future__ import annotations

import hashlib
import re
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from execmodel.core.experiences import concatenate_rows, stream_keys

from .diagnoses import DiagnosisRecords, read_diagnoses
from .errors import InputError
from .experiences import Experiences, concatenate, read_parquet_experiences
from .inputs import expand_inputs
from .log_formats import LOG_FORMAT, is_bag_folder, sniff_format
from .output_markers import holds_our_experiences
from .profile import HSR_HANDLE_GRASP, TopicProfile, profile_for_topics
from .tables import rfc3339

# The readers of MCAP files and robot recordings (mcap, rosbags, the TF buffer's scipy) are
# imported where a file needs them: a command on Parquet tables does not pay for them.
if TYPE_CHECKING:
    from .recording import ExtractionReport, Recording


@dataclass(frozen=True)
class LogsRead:
    """What :func:`read_logs` read.

    Attributes
    ----------
    experiences : Experiences
        All rows, in the order of the files.
    files : list of Path
        Every file named or found, including those read once for their copies.
    reports : list of ExtractionReport
        One per robot recording.
    copies : list of (Path, Path)
        A file left out, and the byte-identical file read in its place.
    repeats : list of (Path, Path, int)
        A file, an earlier file that holds some of its attempts with the same values (a session
        as a Parquet table and as its recording), and how many: read once, from the earlier.
    """

    experiences: Experiences
    files: list[Path]
    reports: list[ExtractionReport]
    copies: list[tuple[Path, Path]] = field(default_factory=list)
    passed_over: list[tuple[Path, str]] = field(default_factory=list)
    repeats: list[tuple[Path, Path, int]] = field(default_factory=list)

    @property
    def skipped(self) -> dict[str, int]:
        """Attempts skipped per reason, summed over the recordings (every ``--json`` summary
        has them)."""
        from .recording import skipped_attempts

        return skipped_attempts(self.reports)

    def of_action(self, action: str) -> LogsRead:
        """The same logs with the rows of ``action`` alone, and the reports of the recordings
        of ``action`` (what they skipped is theirs)."""
        from dataclasses import replace

        from execmodel.core.workflows import of_action

        reports = [r for r in self.reports if r.action == action]
        return replace(self, experiences=of_action(self.experiences, action).rows, reports=reports)

    def __iter__(self):
        """Unpacks as ``experiences, files, reports``."""
        return iter((self.experiences, self.files, self.reports))


def read_logs(
    paths: Iterable[str | Path],
    profile: TopicProfile | None = None,
    salvage: bool = False,
    mapper: Callable[[Callable, list], list] | None = None,
) -> LogsRead:
    """All experiences in the given files and folders, the files read, and per-recording reports.

    Parquet tables are read as they are; robot recordings through ``profile`` (a rosbag2
    folder's files together), or, when it is None (no ``--profile``), each through the built-in
    profile whose goal topic it holds (``profile.profile_for_topics``; the default
    ``hsr-handle-grasp`` when it holds none); MCAP files of synthetic experiences that
    ``correct`` wrote, as they are. A file or recording that is a byte-identical copy of one
    read before is read once.
    Rows keep the order of the files. ``mapper(read_unit, units)`` reads the files (default: one
    after the other, here); it may read them elsewhere, in any order, but returns the results in
    order.
    """
    passed_over: list[tuple[Path, str]] = []
    files = expand_inputs(paths, passed_over)
    kinds = {path: sniff_format(path) for path in files}
    ours = {p for p in files if kinds[p] == "mcap" and holds_our_experiences(p)}
    recorded = [p for p in files if kinds[p] != "parquet" and p not in ours]
    # Each recording file -> its recording (all files of a rosbag2 folder).
    recording_of: dict[Path, tuple[Recording, list[Path]]] = {}
    for recording, group in group_recordings(recorded, kinds):
        for path in group:
            recording_of[path] = (recording, group)
    units = []  # (files read together, how to read them)
    seen: set[Path] = set()
    for path in files:
        if path in seen:
            continue
        group = recording_of[path][1] if path in recording_of else [path]
        seen.update(group)
        units.append(group)
    copies = _copies(units)
    reads = []
    for group in units:
        path = group[0]
        if path in copies:
            continue
        kind = "ours" if path in ours else "parquet" if path not in recording_of else "recording"
        recording = recording_of[path][0] if kind == "recording" else None
        reads.append(_UnitRead(path, kind, recording, profile, salvage))
    done = (mapper or _in_order)(read_unit, reads)
    parts = [experiences for experiences, _ in done]
    reports = [report for _, report in done if report is not None]
    copied = [(path, copies[path]) for path in copies]
    experiences, repeats = _read_once(concatenate_rows(parts)) if len(parts) > 1 else (None, [])
    if experiences is not None:
        parts = [experiences]
    return LogsRead(_concatenated(parts), files, reports, copied, passed_over, repeats)


#: Two readings of one attempt agree to this (metres, radians, seconds): a recording's numbers
#: pass through transforms, a table's are stored as they are.
SAME_VALUE_TOLERANCE = 1e-9


def _read_once(merged: Experiences) -> tuple[Experiences, list[tuple[Path, Path, int]]]:
    """The rows without the attempts already read from an earlier file (the same stream key:
    stamp and episode id, its recording's start left out), and per file how many were left out
    and where they were read. The same attempt with other values is an error naming both files.
    Repeats within one file are left as they are (their episode ids say whether they clash)."""
    keys = np.asarray(stream_keys(merged), dtype=object)
    _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    earlier = first[inverse]
    repeat = (earlier != np.arange(len(keys))) & (merged.source[earlier] != merged.source)
    if not repeat.any():
        return merged, []
    rows, before = np.flatnonzero(repeat), earlier[repeat]
    differs = ~_same_values(merged, rows, before)
    if differs.any():
        row, other = int(rows[differs][0]), int(before[differs][0])
        stamp = rfc3339(int(merged.stamp[row].astype("datetime64[ns]").astype("int64")))
        raise InputError(
            merged.source[row],
            f"attempt {merged.episode_id[row]!r} at {stamp} is also in {merged.source[other]} "
            "with other values",
        )
    pairs = Counter(zip(merged.source[rows].tolist(), merged.source[before].tolist(), strict=True))
    repeats = [(Path(a), Path(b), n) for (a, b), n in pairs.items()]
    return merged.take(~repeat), repeats


def _same_values(merged: Experiences, rows: np.ndarray, before: np.ndarray) -> np.ndarray:
    """``(len(rows),)`` bool: row ``rows[i]`` holds what row ``before[i]`` holds."""

    def close(values: np.ndarray) -> np.ndarray:
        near = np.isclose(
            values[rows], values[before], rtol=0.0, atol=SAME_VALUE_TOLERANCE, equal_nan=True
        )
        return near.reshape(len(rows), -1).all(axis=1)

    same = close(merged.gripper) & close(merged.boxes)
    for column in merged.extra.values():
        same &= close(np.asarray(column, dtype=float))
    same &= merged.action[rows] == merged.action[before]
    same &= merged.labelled[rows] == merged.labelled[before]
    labelled = merged.labelled[rows]
    same &= ~labelled | (merged.success[rows] == merged.success[before])
    return same


def _concatenated(parts: list[Experiences]) -> Experiences:
    """The parts' rows in order; an episode id in two files is an error naming both."""
    try:
        return concatenate(parts)
    except InputError as error:
        if not error.problem.startswith("duplicate episode_id"):
            raise
        ids = np.concatenate([part.episode_id for part in parts])
        sources = np.concatenate([part.source for part in parts])
        _, first = np.unique(ids, return_index=True)
        seen = np.zeros(len(ids), dtype=bool)
        seen[first] = True
        again = int(np.flatnonzero(~seen)[0])
        before = int(np.flatnonzero(ids == ids[again])[0])
        if sources[before] == sources[again]:
            raise
        raise InputError(
            sources[again], f"duplicate episode_id {ids[again]!r}, also in {sources[before]}"
        ) from None


@dataclass(frozen=True)
class _UnitRead:
    """One file, or one rosbag2 folder's files, to read, and how."""

    path: Path
    kind: str  # "ours" (an MCAP file we wrote), "parquet" or "recording"
    recording: Recording | None
    profile: TopicProfile | None
    salvage: bool


def read_unit(unit: _UnitRead) -> tuple[Experiences, ExtractionReport | None]:
    """The experiences of one unit, and its extraction report if it is a robot recording."""
    if unit.kind == "parquet":
        return read_parquet_experiences(unit.path), None
    if unit.kind == "ours":
        from .mcap_results import read_experiences_mcap

        return read_experiences_mcap(unit.path), None
    from .recording import read_recording_experiences

    with unit.recording as recording:  # closed after: a staged copy of a WAL bag is removed
        profile = unit.profile
        if profile is None:
            profile = profile_for_topics(recording.topic_types()) or HSR_HANDLE_GRASP
        return read_recording_experiences(recording, profile, unit.salvage)


def _in_order(function, items: list) -> list:
    return [function(item) for item in items]


def _copies(units: list[list[Path]]) -> dict[Path, Path]:
    """First file of each unit that is a byte-identical copy of an earlier unit -> that unit's
    first file. Only units of equal size are hashed. A sqlite3 file's write-ahead log
    (``-wal``, which holds messages of a bag whose recorder was killed) counts with it."""
    by_size: dict[int, list[list[Path]]] = {}
    for group in units:
        group = [*group, *_write_ahead_logs(group)]
        by_size.setdefault(sum(p.stat().st_size for p in group), []).append(group)
    copies: dict[Path, Path] = {}
    for same in by_size.values():
        if len(same) < 2:
            continue
        first_of: dict[str, Path] = {}
        for group in same:
            digest = content_digest(group)
            if digest in first_of:
                copies[group[0]] = first_of[digest]
            else:
                first_of[digest] = group[0]
    return copies


def _write_ahead_logs(files: Sequence[Path]) -> list[Path]:
    found = (path.with_name(path.name + "-wal") for path in files)
    return [wal for wal in found if wal.is_file()]


def content_digest(files: Sequence[Path]) -> str:
    """SHA-256 over the files' bytes, in order (a recording's identity, whatever its path)."""
    digest = hashlib.sha256()
    for path in files:
        with open(path, "rb") as stream:
            for block in iter(lambda s=stream: s.read(1 << 20), b""):
                digest.update(block)
    return digest.hexdigest()


#: What :func:`name_alone` strips just before the goal number: the start of the recording
#: (``grasps-20260210T140014-00001``), or the content digest older versions gave a recording
#: whose name another recording read with it shared (``grasps-1a2b3c4d-00001``).
_NAME_ADDITIONS = re.compile(r"-(?:\d{8}T\d{6}|[0-9a-f]{8})(?=-\d+$)")

#: A file of a ROS 1 bag that ``rosbag record --split`` wrote: ``NAME_<n>`` (before its ending).
_SPLIT_PART = re.compile(r"^(?P<name>.+)_(?P<number>\d+)$")


def name_alone(episode_id: str) -> str:
    """The key of an episode for its random stream: the id without the recording's start
    (``grasps-20260210T140014-00001`` -> ``grasps-00001``), as ids were before they carried it,
    and without the content digest of a name clash that older versions added; an id of another
    form is returned as it is. Diagnoses therefore draw the same numbers whatever version wrote
    the ids."""
    return _NAME_ADDITIONS.sub("", episode_id)


def split_part(path: Path) -> tuple[str, int] | None:
    """``(NAME, n)`` for a file named ``NAME_<n>`` (any ending), as ``rosbag record --split``
    names the files of one recording; None otherwise."""
    found = _SPLIT_PART.match(Path(path).stem)
    return None if found is None else (found["name"], int(found["number"]))


@dataclass(frozen=True)
class RecordingFiles:
    """The files of one recording, as :func:`recording_files` groups them.

    Attributes
    ----------
    name : str
        The recording's name, the start of its episode ids.
    source : Path
        What is read: the rosbag2 folder, the first file of a split ROS 1 bag, or the file.
    files : list of Path
        Its files, in reading order.
    split : bool
        The files of a ROS 1 bag that ``rosbag record --split`` wrote.
    """

    name: str
    source: Path
    files: list[Path]
    split: bool


def recording_files(paths: Sequence[Path], kind_of: Callable[[Path], str]) -> list[RecordingFiles]:
    """The recordings the files make, each with its files (in reading order), in the order of
    their first files in ``paths``. ``kind_of(path)`` is a file's format (its ``kind`` in
    :data:`~.log_formats.LOG_FORMATS`), asked only of a file named as a part of a split bag.

    - A rosbag2 folder's files form one recording named after the folder.
    - ROS 1 bags named ``NAME_<n>`` in one folder (``rosbag record --split``: ``NAME_0.bag``,
      ``NAME_1.bag``, ...) form one recording named NAME, read in the order of ``n`` as a
      number (``_10`` after ``_9``); a lone ``NAME_0.bag`` is the recording NAME too, so that
      its name does not depend on what else is read.
    - Any other file is one recording named after its stem.

    Names do not depend on how the inputs were typed or on what else is read; two recordings
    of one name are told apart by their start in their episode ids
    (:meth:`~.recording.Recording.episode_prefix`).
    """
    groups: dict[tuple[Path, str], list[Path]] = {}
    names: dict[tuple[Path, str], str] = {}
    for path in paths:
        if is_bag_folder(path.parent):
            key = (path.parent, "")
            names[key] = path.parent.name
        elif (part := split_part(path)) is not None and kind_of(path) == "rosbag1":
            key = (path.parent.resolve(), part[0])
            names[key] = part[0]
        else:
            key = (path, "")
            names[key] = path.stem
        groups.setdefault(key, []).append(path)
    out = []
    for (where, split_name), group in groups.items():
        if split_name:
            group = sorted(group, key=lambda p: split_part(p)[1])  # type: ignore[index]
            out.append(RecordingFiles(split_name, group[0], group, True))
        else:
            out.append(RecordingFiles(names[where, split_name], where, sorted(group), False))
    return out


def group_recordings(
    paths: Sequence[Path], kinds: dict[Path, str]
) -> list[tuple[Recording, list[Path]]]:
    """The recordings the files make (:func:`recording_files`), each with its files (in reading
    order). A recording is read by the reader :data:`~.log_formats.LOG_FORMATS` names for its
    files' format when they share one (MCAP files, a rosbag2 folder of MCAP storage: our MCAP
    reader), by rosbags otherwise (a rosbag2 folder of other or mixed storage)."""
    from .mcap_reader import McapRecording
    from .rosbag_reader import RosbagsRecording

    out = []
    for found in recording_files(paths, kinds.__getitem__):
        readers = {LOG_FORMAT[kinds[path]].reader for path in found.files}
        recording: Recording
        if readers == {"mcap_reader"}:
            recording = McapRecording(found.files, found.name)
        elif found.split:
            recording = RosbagsRecording(found.source, found.name, found.files)
        else:
            recording = RosbagsRecording(found.source, found.name)
        out.append((recording, found.files))
    return out


def read_diagnoses_file(path: str | Path, library=None) -> DiagnosisRecords:
    """Diagnoses written by ``execmodel diagnose``, as Parquet or MCAP (sniffed from the bytes),
    with the columns of ``library``'s parameters (None: of the library their x_f columns name,
    ``diagnoses.library_of_points``)."""
    path = Path(path)
    if path.suffix.lower() in (".jsonl", ".csv"):  # written for people and pipelines
        raise InputError(
            path,
            f"diagnoses are read from Parquet or MCAP (diagnose -o D.parquet or D.mcap), "
            f"not from {path.suffix.lower()}",
        )
    if sniff_format(path) == "mcap":
        from .mcap_results import read_diagnoses_mcap

        return read_diagnoses_mcap(path, library)
    return read_diagnoses(path, library)


def read_handles(path: Path, profile: TopicProfile | None = None) -> Experiences:
    """Detected handles to propose grasps for (``sample --handles``): a Parquet table with the
    box columns (experiences or detections alone), or any log, whose attempts give their
    detected boxes and modes."""
    from .experiences import read_handle_table

    if sniff_format(path) == "parquet":
        import pyarrow.parquet as pq

        try:
            detections_alone = "gripper_x" not in pq.read_schema(path).names
        except (OSError, ValueError):  # not a readable table: the reader says so
            detections_alone = False
        if detections_alone:
            return read_handle_table(path)
    return read_logs([path], profile).experiences
