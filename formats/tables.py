"""Result tables that are not experiences or diagnoses (sweeps): Parquet or CSV by ending; and
the text forms every table shares (CSV, stamps as RFC 3339 text)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa

from .atomic import atomic_output

#: Endings a result table may be written with.
TABLE_SUFFIXES = (".parquet", ".csv")


def rfc3339(ns: np.ndarray) -> np.ndarray:
    """Nanosecond stamps (int64 since the epoch, UTC) as RFC 3339 text with nine fractional
    digits, ``2026-02-10T14:10:14.012999999Z``: what the column holds, to the nanosecond."""
    return np.char.add(np.datetime_as_string(np.asarray(ns, dtype="datetime64[ns]"), "ns"), "Z")


def timestamp_ns(column):
    """A timestamp array or column (any unit, any zone) as int64 nanoseconds since the epoch."""
    return column.cast(pa.timestamp("ns", tz=column.type.tz)).cast(pa.int64())


def stamps_as_text(table: pa.Table) -> pa.Table:
    """The table with each timestamp column as RFC 3339 strings (nulls stay null), for the
    text outputs (JSON Lines, CSV): Python's datetime holds only microseconds, and a recorded
    header stamp is rarely a whole microsecond."""
    for index, name in enumerate(table.column_names):
        column = table.column(name)
        if not pa.types.is_timestamp(column.type):
            continue
        ns = timestamp_ns(column)
        valid = ns.is_valid().to_numpy(zero_copy_only=False)
        values = ns.fill_null(0).to_numpy()
        text = pa.array(rfc3339(values).tolist(), pa.string(), mask=~valid)
        table = table.set_column(index, name, text)
    return table


def write_csv(target: str | Path, table: pa.Table) -> None:
    """CSV, atomically: list columns joined by ``;`` (CSV has no lists), stamps as RFC 3339."""
    import pyarrow.compute as pc
    import pyarrow.csv as csv

    table = stamps_as_text(table)
    columns = []
    for name in table.column_names:
        column = table.column(name)
        if pa.types.is_list(column.type):
            column = pc.binary_join(pc.cast(column, pa.list_(pa.string())), ";")
        columns.append(column)
    flat = pa.table(columns, names=table.column_names)
    with atomic_output(target) as temporary:
        csv.write_csv(flat, temporary)


def write_table(target: str | Path, table: pa.Table, like: str | Path | None = None) -> None:
    """Write ``table`` atomically as Parquet, or as CSV when ``target`` (or ``like``, when the
    target is a temporary file) ends in ``.csv``."""
    target = Path(target)
    if Path(like or target).suffix.lower() == ".csv":
        write_csv(target, table)
        return
    import pyarrow.parquet as pq

    with atomic_output(target) as temporary:
        pq.write_table(table, temporary)


def sweep_table(rows) -> pa.Table:
    """One row per value and repeat of a sweep (``core.search_tuning.SweepRow``)."""

    def ratio(numerator: int, denominator: int) -> float | None:
        return numerator / denominator if denominator else None

    columns = {
        "parameter": pa.array([r.parameter for r in rows], pa.string()),
        "value": pa.array([r.value for r in rows], pa.float64()),
        "repeat": pa.array([r.repeat for r in rows], pa.int64()),
        "seed": pa.array([r.seed for r in rows], pa.int64()),
        "correct": pa.array([r.counts.correct for r in rows], pa.int64()),
        "false_positives": pa.array([r.counts.false_positives for r in rows], pa.int64()),
        "ground_truth": pa.array([r.counts.ground_truth for r in rows], pa.int64()),
        "recall": pa.array(
            [ratio(r.counts.correct, r.counts.ground_truth) for r in rows], pa.float64()
        ),
        "fp_rate": pa.array(
            [ratio(r.counts.false_positives, r.counts.ground_truth) for r in rows], pa.float64()
        ),
    }
    from .experiences import with_kind

    return with_kind(pa.table(columns), "sweep")
