"""Reading experiences from any mix of logs: Parquet tables and MCAP recordings."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from .diagnoses import DiagnosisRecords, read_diagnoses
from .experiences import Experiences, concatenate, read_parquet_experiences
from .inputs import expand_inputs, sniff_format
from .mcap_reader import ExtractionReport, iter_recordings, mcap_topics, read_mcap_experiences
from .mcap_results import EXPERIENCES_TOPIC, read_diagnoses_mcap, read_experiences_mcap
from .profile import HSR_HANDLE_GRASP, TopicProfile


def read_logs(
    paths: Iterable[str | Path],
    profile: TopicProfile = HSR_HANDLE_GRASP,
    salvage: bool = False,
) -> tuple[Experiences, list[Path], list[ExtractionReport]]:
    """All experiences in the given files and folders, the files read, and per-recording reports.

    Parquet tables are read as they are; MCAP recordings through ``profile`` (a rosbag2 folder's
    files together); MCAP files of synthetic experiences that ``correct`` wrote, as they are.
    Rows keep the order of the files.
    """
    files = expand_inputs(paths)
    parts: list[Experiences] = []
    reports: list[ExtractionReport] = []
    mcaps = [p for p in files if sniff_format(p) == "mcap"]
    ours = {p for p in mcaps if EXPERIENCES_TOPIC in (mcap_topics(p) or set())}
    recordings = [p for p in mcaps if p not in ours]
    # Each recording file -> its recording (all files of a rosbag2 folder) and name.
    recording_of = {p: (g, n) for g, n in iter_recordings(recordings) for p in g}
    done: set[Path] = set()
    for path in files:
        if path in done:
            continue
        if path in ours:
            parts.append(read_experiences_mcap(path))
            done.add(path)
            continue
        if path not in recordings:
            parts.append(read_parquet_experiences(path))
            done.add(path)
            continue
        group, name = recording_of[path]
        experiences, report = read_mcap_experiences(group, name, profile, salvage)
        parts.append(experiences)
        reports.append(report)
        done.update(group)
    return concatenate(parts), files, reports


def read_diagnoses_file(path: str | Path) -> DiagnosisRecords:
    """Diagnoses written by ``execmodel diagnose``, as Parquet or MCAP (sniffed from the bytes)."""
    path = Path(path)
    if sniff_format(path) == "mcap":
        return read_diagnoses_mcap(path)
    return read_diagnoses(path)
