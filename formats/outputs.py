"""Writing results in the format the target's ending asks for, decided here and only here.

``.parquet`` (the default), ``.mcap`` (JSON messages and 3D scenes, where the result has them),
``.jsonl`` (one JSON object per row), ``.csv`` (lists joined with ``;``), and ``-``: JSON Lines
on stdout, for shell pipelines.
"""

from __future__ import annotations

import contextlib
import json
import math
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa

from .atomic import write_bytes_atomically
from .experiences import Experiences, experiences_to_table, write_parquet
from .tables import stamps_as_text, write_csv

# MCAP writing (mcap, the scenes) is imported where an .mcap target needs it.
if TYPE_CHECKING:
    from .mcap_results import AttemptScene

#: The target that means stdout.
STDOUT = "-"

#: Endings of row results (diagnoses, synthetic experiences, experience tables).
ROW_SUFFIXES = (".parquet", ".mcap", ".jsonl", ".csv")


def output_format(target: str | Path) -> str:
    """``"stdout"``, ``"mcap"``, ``"jsonl"``, ``"csv"`` or ``"parquet"``, from the target."""
    if str(target) == STDOUT:
        return "stdout"
    suffix = Path(target).suffix.lower()
    return {".mcap": "mcap", ".jsonl": "jsonl", ".csv": "csv"}.get(suffix, "parquet")


def is_mcap(target: Path) -> bool:
    return output_format(target) == "mcap"


def write_diagnoses_output(
    target: Path, table: pa.Table, scenes: Sequence[AttemptScene], frame: str = "base_link"
) -> None:
    """The diagnoses table in the target's format (MCAP with its 3D scenes in ``frame``, and
    its Foxglove layout beside it)."""
    if is_mcap(target):
        from .mcap_results import write_diagnoses_mcap
        from .output_markers import DIAGNOSES_TOPIC

        with _with_layout(target, DIAGNOSES_TOPIC, scenes, frame) as temporary:
            write_diagnoses_mcap(temporary, table, scenes)
    else:
        write_rows(target, table)


def write_synthetic_output(
    target: Path, table: pa.Table, scenes: Sequence[AttemptScene], frame: str = "base_link"
) -> None:
    """Synthetic experiences in the target's format (MCAP with its 3D scenes in ``frame``, and
    its Foxglove layout beside it)."""
    if is_mcap(target):
        from .mcap_results import write_experiences_mcap
        from .output_markers import EXPERIENCES_TOPIC

        with _with_layout(target, EXPERIENCES_TOPIC, scenes, frame) as temporary:
            write_experiences_mcap(temporary, table, scenes)
    else:
        write_rows(target, table)


@contextlib.contextmanager
def _with_layout(
    target: Path, table_topic: str, scenes: Sequence[AttemptScene], frame: str
) -> Iterator[Path]:
    """A results MCAP's temporary path, its layout written beside it; both renamed into place
    when the MCAP is written, neither when it is not."""
    from .atomic import atomic_outputs
    from .foxglove_layout import layout_bytes, layout_path, results_layout
    from .mcap_results import SCENE_TOPIC

    boxes = np.array([scene.box for scene in scenes], dtype=float).reshape(-1, 6)
    layout = results_layout(SCENE_TOPIC, table_topic, frame, boxes)
    with atomic_outputs([target, layout_path(target)]) as (mcap, layout_file):
        yield mcap
        layout_file.write_bytes(layout_bytes(layout))


def written_files(target: str | Path) -> list[Path]:
    """The files a row or session output writes: the target, and beside an MCAP file its
    Foxglove layout (none for ``-``)."""
    if str(target) == STDOUT:
        return []
    if is_mcap(target):
        from .foxglove_layout import layout_path

        return [Path(target), layout_path(target)]
    return [Path(target)]


def write_rows(target: str | Path, table: pa.Table) -> None:
    """A table as Parquet, JSON Lines, CSV or JSON Lines on stdout, by the target."""
    kind = output_format(target)
    if kind == "parquet":
        write_parquet(table, target)
    elif kind == "stdout":
        sys.stdout.write("".join(line + "\n" for line in json_lines(table)))
        sys.stdout.flush()
    elif kind == "jsonl":
        write_bytes_atomically(target, "".join(f"{line}\n" for line in json_lines(table)).encode())
    else:
        write_csv(target, table)


def json_lines(table: pa.Table) -> list[str]:
    """One JSON object per row: stamps as RFC 3339 strings to the nanosecond, NaN as null, keys
    in column order."""
    rows = stamps_as_text(table).to_pylist()
    return [json.dumps({k: _plain(v) for k, v in row.items()}) for row in rows]


def _plain(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, list):
        return [_plain(v) for v in value]
    return value


def write_session_output(
    target: Path,
    experiences: Experiences,
    other_boxes: list[np.ndarray] | None = None,
    like: Path | None = None,
    profile=None,
) -> None:
    """A (simulated) session as a Parquet experience table, or as a ROS 2 MCAP recording on
    the topics of ``profile`` (None: ``mcap_session.session_profile``'s, naming ``like``).

    ``like``: the path whose ending decides the format, and that a problem names (when
    ``target`` is a temporary file).
    """
    if is_mcap(like or target):
        from .mcap_session import session_profile, write_session_mcap

        profile = profile or session_profile(like or target, experiences)
        write_session_mcap(target, experiences, other_boxes, profile)
    else:
        write_parquet(experiences_to_table(experiences, kind="simulated"), target)


#: The endings each kind of output may have: the one place that knows them.
ENDINGS = {
    "rows": ROW_SUFFIXES,  # diagnoses, corrections, predictions
    "experiences": (".parquet", ".jsonl", ".csv"),  # extract: no 3D scenes to show
    "session": (".parquet", ".mcap"),  # simulate: a table or a ROS 2 recording
    "proposals": (".parquet",),
    "model": (".json",),
    "figure": (".png",),
    "report": (".html",),  # report.html: the page of a night's results
    "table": (".parquet", ".csv"),  # sweep tables
}


def check_target(target: str | Path, kind: str, inputs: Sequence[Path], force: bool) -> Path:
    """An output of ``kind`` (a key of :data:`ENDINGS`, or an ending such as ``".md"``),
    checked before any work (see :func:`~.inputs.check_output`)."""
    from .files import check_output

    checked = check_output(target, inputs, ENDINGS.get(kind, (kind,)), force=force)
    for beside in written_files(checked)[1:]:  # an MCAP's layout: replaced only with --force
        check_output(beside, inputs, (), force=force)
    return checked


def write_experiences(target: str | Path, experiences: Experiences, kind: str) -> None:
    """Experiences as a table in the target's format, marked as ``kind`` of ours."""
    write_rows(target, experiences_to_table(experiences, kind=kind))


def write_sessions(
    targets: Sequence[Path], experiences: Experiences, others: list[np.ndarray] | None
) -> None:
    """A simulated session into every target (Parquet or MCAP by ending, an MCAP with its
    Foxglove layout beside it), all or none."""
    from .atomic import atomic_outputs
    from .mcap_session import session_profile

    # A session no recording can hold is refused before any file is written.
    profiles = {t: session_profile(t, experiences) for t in targets if is_mcap(t)}
    files = [written for target in targets for written in written_files(target)]
    with atomic_outputs(files) as temporaries:
        temporary_of = dict(zip(files, temporaries, strict=True))
        for target in targets:
            profile = profiles.get(target)
            write_session_output(temporary_of[Path(target)], experiences, others, target, profile)
            if is_mcap(target):
                from .foxglove_layout import layout_bytes, layout_path, session_layout

                # The profile write_session_mcap records the session with.
                layout = session_layout(profile, experiences.boxes)
                temporary_of[layout_path(target)].write_bytes(layout_bytes(layout))
