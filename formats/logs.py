"""Reading experiences from any mix of logs: Parquet tables and robot recordings.

Robot recordings are MCAP files, ROS 1 ``.bag`` files and rosbag2 folders (whatever their
storage); each becomes one :class:`~.recording.Recording` read through the topic profile.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

from .diagnoses import DiagnosisRecords, read_diagnoses
from .experiences import Experiences, concatenate, read_parquet_experiences
from .inputs import expand_inputs, is_bag_folder, sniff_format
from .mcap_reader import McapRecording, mcap_topics
from .mcap_results import EXPERIENCES_TOPIC, read_diagnoses_mcap, read_experiences_mcap
from .profile import HSR_HANDLE_GRASP, TopicProfile
from .recording import ExtractionReport, Recording, read_recording_experiences
from .rosbag_reader import RosbagsRecording


def read_logs(
    paths: Iterable[str | Path],
    profile: TopicProfile = HSR_HANDLE_GRASP,
    salvage: bool = False,
) -> tuple[Experiences, list[Path], list[ExtractionReport]]:
    """All experiences in the given files and folders, the files read, and per-recording reports.

    Parquet tables are read as they are; robot recordings through ``profile`` (a rosbag2
    folder's files together); MCAP files of synthetic experiences that ``correct`` wrote, as
    they are. Rows keep the order of the files.
    """
    files = expand_inputs(paths)
    kinds = {path: sniff_format(path) for path in files}
    ours = {
        p for p in files if kinds[p] == "mcap" and EXPERIENCES_TOPIC in (mcap_topics(p) or set())
    }
    recorded = [p for p in files if kinds[p] != "parquet" and p not in ours]
    # Each recording file -> its recording (all files of a rosbag2 folder).
    recording_of: dict[Path, tuple[Recording, list[Path]]] = {}
    for recording, group in group_recordings(recorded, kinds):
        for path in group:
            recording_of[path] = (recording, group)
    parts: list[Experiences] = []
    reports: list[ExtractionReport] = []
    done: set[Path] = set()
    for path in files:
        if path in done:
            continue
        if path in ours:
            parts.append(read_experiences_mcap(path))
            done.add(path)
        elif path not in recording_of:
            parts.append(read_parquet_experiences(path))
            done.add(path)
        else:
            recording, group = recording_of[path]
            experiences, report = read_recording_experiences(recording, profile, salvage)
            parts.append(experiences)
            reports.append(report)
            done.update(group)
    return concatenate(parts), files, reports


def group_recordings(
    paths: Sequence[Path], kinds: dict[Path, str]
) -> list[tuple[Recording, list[Path]]]:
    """The recordings the files make, each with its files.

    A rosbag2 folder's files form one recording named after the folder (read by our MCAP reader
    when they are all MCAP, by rosbags otherwise); any other file is one recording named after
    its stem. Where two recordings would share a name (the same file name in two daily folders),
    parent folders are prefixed until the names differ.
    """
    groups: dict[Path, list[Path]] = {}
    for path in paths:
        key = path.parent if is_bag_folder(path.parent) else path
        groups.setdefault(key, []).append(path)
    names = _unique_names(list(groups))
    out = []
    for key, group in groups.items():
        group = sorted(group)
        if all(kinds[p] == "mcap" for p in group):
            recording: Recording = McapRecording(group, names[key])
        else:
            recording = RosbagsRecording(key, names[key])
        out.append((recording, group))
    return out


def _unique_names(keys: list[Path]) -> dict[Path, str]:
    """Each recording's name: its stem (file) or folder name, with parents where names clash."""
    depth = dict.fromkeys(keys, 1)

    def parts(key: Path) -> tuple[str, ...]:
        return key.with_suffix("").parts if key.is_file() else key.parts

    def name(key: Path) -> str:
        return "/".join(parts(key)[-depth[key] :])

    while True:
        names = [name(key) for key in keys]
        clashes = {n for n in names if names.count(n) > 1}
        grown = False
        for key, n in zip(keys, names, strict=True):
            if n in clashes and depth[key] < len(parts(key)):
                depth[key] += 1
                grown = True
        if not clashes or not grown:
            break
    return {key: name(key) for key in keys}


def read_diagnoses_file(path: str | Path) -> DiagnosisRecords:
    """Diagnoses written by ``execmodel diagnose``, as Parquet or MCAP (sniffed from the bytes)."""
    path = Path(path)
    if sniff_format(path) == "mcap":
        return read_diagnoses_mcap(path)
    return read_diagnoses(path)
