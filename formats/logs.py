"""Reading experiences from any mix of logs: Parquet tables and robot recordings.

Robot recordings are MCAP files, ROS 1 ``.bag`` files and rosbag2 folders (whatever their
storage); each becomes one :class:`~.recording.Recording` read through the topic profile.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from .diagnoses import DiagnosisRecords, read_diagnoses
from .experiences import Experiences, concatenate, read_parquet_experiences
from .inputs import expand_inputs, is_bag_folder, sniff_format
from .profile import HSR_HANDLE_GRASP, TopicProfile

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
    """

    experiences: Experiences
    files: list[Path]
    reports: list[ExtractionReport]
    copies: list[tuple[Path, Path]] = field(default_factory=list)
    passed_over: list[tuple[Path, str]] = field(default_factory=list)

    def __iter__(self):
        """Unpacks as ``experiences, files, reports``."""
        return iter((self.experiences, self.files, self.reports))


def read_logs(
    paths: Iterable[str | Path],
    profile: TopicProfile = HSR_HANDLE_GRASP,
    salvage: bool = False,
    mapper: Callable[[Callable, list], list] | None = None,
) -> LogsRead:
    """All experiences in the given files and folders, the files read, and per-recording reports.

    Parquet tables are read as they are; robot recordings through ``profile`` (a rosbag2
    folder's files together); MCAP files of synthetic experiences that ``correct`` wrote, as
    they are. A file or recording that is a byte-identical copy of one read before is read once.
    Rows keep the order of the files. ``mapper(read_unit, units)`` reads the files (default: one
    after the other, here); it may read them elsewhere, in any order, but returns the results in
    order.
    """
    passed_over: list[tuple[Path, str]] = []
    files = expand_inputs(paths, passed_over)
    kinds = {path: sniff_format(path) for path in files}
    ours = {p for p in files if kinds[p] == "mcap" and _holds_our_experiences(p)}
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
    return LogsRead(concatenate(parts), files, reports, copied, passed_over)


@dataclass(frozen=True)
class _UnitRead:
    """One file, or one rosbag2 folder's files, to read, and how."""

    path: Path
    kind: str  # "ours" (an MCAP file we wrote), "parquet" or "recording"
    recording: Recording | None
    profile: TopicProfile
    salvage: bool


def read_unit(unit: _UnitRead) -> tuple[Experiences, ExtractionReport | None]:
    """The experiences of one unit, and its extraction report if it is a robot recording."""
    if unit.kind == "parquet":
        return read_parquet_experiences(unit.path), None
    if unit.kind == "ours":
        from .mcap_results import read_experiences_mcap

        return read_experiences_mcap(unit.path), None
    from .recording import read_recording_experiences

    return read_recording_experiences(unit.recording, unit.profile, unit.salvage)


def _holds_our_experiences(path: Path) -> bool:
    """An MCAP file of synthetic experiences that ``correct`` wrote (not a robot recording)."""
    from .mcap_reader import mcap_topics
    from .mcap_results import EXPERIENCES_TOPIC

    return EXPERIENCES_TOPIC in (mcap_topics(path) or set())


def _in_order(function, items: list) -> list:
    return [function(item) for item in items]


def _copies(units: list[list[Path]]) -> dict[Path, Path]:
    """First file of each unit that is a byte-identical copy of an earlier unit -> that unit's
    first file. Only units of equal size are hashed."""
    by_size: dict[int, list[list[Path]]] = {}
    for group in units:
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


def content_digest(files: Sequence[Path]) -> str:
    """SHA-256 over the files' bytes, in order (a recording's identity, whatever its path)."""
    digest = hashlib.sha256()
    for path in files:
        with open(path, "rb") as stream:
            for block in iter(lambda s=stream: s.read(1 << 20), b""):
                digest.update(block)
    return digest.hexdigest()


#: The content digest a recording's name gains when another recording of the same name is read
#: with it (``grasps-1a2b3c4d-00001``), just before the goal number.
_CLASH_DIGEST = re.compile(r"-[0-9a-f]{8}(?=-\d+$)")


def name_alone(episode_id: str) -> str:
    """The episode id as its recording names it when read alone: without the content digest of
    a name clash (an id of another form is returned as it is)."""
    return _CLASH_DIGEST.sub("", episode_id)


def group_recordings(
    paths: Sequence[Path], kinds: dict[Path, str]
) -> list[tuple[Recording, list[Path]]]:
    """The recordings the files make, each with its files.

    A rosbag2 folder's files form one recording named after the folder (read by our MCAP reader
    when they are all MCAP, by rosbags otherwise); any other file is one recording named after
    its stem. Names do not depend on how the inputs were typed; where two different recordings
    would share a name (the same file name in two daily folders), each such name gets the first
    8 hex digits of its recording's content hash.
    """
    from .mcap_reader import McapRecording
    from .rosbag_reader import RosbagsRecording

    groups: dict[Path, list[Path]] = {}
    for path in paths:
        key = path.parent if is_bag_folder(path.parent) else path
        groups.setdefault(key, []).append(path)
    names = {key: key.name if key.is_dir() else key.stem for key in groups}
    clashing = {n for n in names.values() if list(names.values()).count(n) > 1}
    out = []
    for key, group in groups.items():
        group = sorted(group)
        name = names[key]
        if name in clashing:
            name = f"{name}-{content_digest(group)[:8]}"
        if all(kinds[p] == "mcap" for p in group):
            recording: Recording = McapRecording(group, name)
        else:
            recording = RosbagsRecording(key, name)
        out.append((recording, group))
    return out


def read_diagnoses_file(path: str | Path) -> DiagnosisRecords:
    """Diagnoses written by ``execmodel diagnose``, as Parquet or MCAP (sniffed from the bytes)."""
    path = Path(path)
    if sniff_format(path) == "mcap":
        from .mcap_results import read_diagnoses_mcap

        return read_diagnoses_mcap(path)
    return read_diagnoses(path)
