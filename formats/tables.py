"""Result tables that are not experiences or diagnoses (sweeps): Parquet or CSV by ending."""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa

from .atomic import atomic_output

#: Endings a result table may be written with.
TABLE_SUFFIXES = (".parquet", ".csv")


def write_table(target: str | Path, table: pa.Table, like: str | Path | None = None) -> None:
    """Write ``table`` atomically as Parquet, or as CSV when ``target`` (or ``like``, when the
    target is a temporary file) ends in ``.csv``."""
    target = Path(target)
    with atomic_output(target) as temporary:
        if Path(like or target).suffix.lower() == ".csv":
            import pyarrow.csv as csv

            csv.write_csv(table, temporary)
        else:
            import pyarrow.parquet as pq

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
