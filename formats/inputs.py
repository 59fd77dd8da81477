"""LOG... expanded into files: files named directly, and the logs found in named folders, less
our own results (:mod:`.output_markers`), each file once."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from .errors import InputError
from .log_formats import LOG_KINDS_IN_WORDS, is_sidecar, looks_like_log, named_as_log
from .output_markers import output_kind, unmarked_diagnoses

__all__ = ["NOT_LOGS", "NOT_RECORDED", "expand_inputs"]


#: Our outputs that are not experience logs: passed over in folders, refused when named.
NOT_LOGS = {
    "diagnoses": "diagnoses written by execmodel diagnose",
    "sweep": "a sweep table written by execmodel sweep",
    "predictions": "predictions written by execmodel predict",
}
#: Our outputs that are experiences but not recordings of the robot: passed over in folders
#: (name them to use them, as retrain does with corrections).
NOT_RECORDED = {
    "synthetic": "synthetic experiences written by execmodel correct",
    "proposals": "proposed grasps written by execmodel sample",
}


def expand_inputs(
    paths: Iterable[str | Path], passed_over: list[tuple[Path, str]] | None = None
) -> list[Path]:
    """Files named directly, plus the log files found (recursively, sorted) in named folders.

    A rosbag2 folder contributes its storage files (``.db3``, ``.mcap``, or ``.zstd`` when
    compressed per file); they are read together as one recording.

    A file reached twice (named twice, or also inside a named folder) is read once. Inside
    folders, our own results (diagnoses, sweep tables, synthetic experiences, proposals) are
    passed over, so that a folder of daily logs can hold its own results; each is appended to
    ``passed_over`` with what it is. A diagnoses file or sweep table named directly is bad
    input saying what it is.
    """
    found: list[Path] = []
    seen: set[Path] = set()

    def add(path: Path) -> None:
        key = path.resolve()
        if key not in seen:
            seen.add(key)
            found.append(path)

    for raw in paths:
        path = Path(raw)
        if path.is_dir():
            logs = _logs_in_folder(path, passed_over)
            for p in logs:
                add(p)
        elif path.exists():
            what = NOT_LOGS.get(output_kind(path))
            if what is not None:
                raise InputError(path, f"{what}, not experiences: not a log")
            add(path)
        else:
            raise InputError(path, "no such file or folder")
    if not found:
        raise InputError(None, "no input logs given")
    return found


def _logs_in_folder(folder: Path, passed_over: list[tuple[Path, str]] | None) -> list[Path]:
    """The log files in a folder, recursively and sorted, less our own results.

    A file is a log by its bytes (:func:`~.log_formats.looks_like_log`); a file with a log's
    ending is taken whatever its bytes (:func:`~.log_formats.named_as_log`: a ``.zstd`` only in a
    rosbag2 folder), so that a damaged log is an error rather than passed over. Sidecar files
    (:func:`~.log_formats.is_sidecar`: ``metadata.yaml``, SQLite's ``-wal``, ``-shm``,
    ``-journal``) are never logs; any other file is passed over silently. Our results are passed
    over by their marker, or, written before there was one, diagnoses by their columns or
    topics.
    """
    inside = sorted(
        p
        for p in folder.rglob("*")
        if p.is_file() and not is_sidecar(p) and (named_as_log(p) or looks_like_log(p))
    )
    logs = []
    for p in inside:
        ours = output_kind(p) or ("diagnoses" if unmarked_diagnoses(p) else None)
        what = NOT_LOGS.get(ours) or NOT_RECORDED.get(ours)
        if what is None:
            logs.append(p)
        elif passed_over is not None:
            passed_over.append((p, what))
    if not logs:
        raise InputError(folder, f"the folder holds no log ({LOG_KINDS_IN_WORDS})")
    return logs
